"""Types of a training YAML, checked when it is read: one ValueError naming the key, the value and
what it must be, instead of an AttributeError or TypeError deep inside SB3 or torch.

The ``env`` section is an :class:`enclose_env.config.EnvConfig` (checked by its own, annotation-driven
type checks); the rest is checked here.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

from enclose_env.config import EnvConfig

#: sections that are mappings of settings (or empty)
SECTIONS = ("env", "policy_kwargs", "algo_kwargs", "bc", "dagger", "finetune", "validation")
#: settings that count something: integers >= 1, wherever they appear
COUNTS = ("n_envs", "n_steps", "batch_size", "n_epochs", "epochs", "steps", "heldout_steps", "iterations",
          "checkpoint_freq", "freq", "buffer_size", "learning_starts",
          "bc_batch_size")  # (bc_steps, critic_warmup_rollouts may be 0: off)
#: (ent_coef, train_freq and target_entropy also take SB3's strings and pairs, so they are left to SB3)
#: settings that are real numbers, wherever they appear
REALS = ("learning_rate", "gamma", "gae_lambda", "clip_range", "vf_coef", "max_grad_norm",
         "target_kl", "tau", "log_std_init", "log_std", "decay", "expert_probability0", "bc_learning_rate",
         "bc_decay", "reward_scale")


def _is_count(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 1


def _is_real(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _layers(where: str, value: Any) -> None:
    if not (isinstance(value, list) and all(_is_count(n) for n in value)):
        raise ValueError(f"{where} must be a list of layer widths (integers >= 1), got {value!r}")


def validate_training_config(cfg: Any, source: str = "the training config") -> None:
    """ValueError (one line: key, value, expected type, and ``source``) unless ``cfg`` has the types a
    training YAML allows; the env section is built as an EnvConfig, so its checks apply too."""
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{source} must be a mapping of settings (key: value), got {cfg!r}")
    for name in SECTIONS:
        val = cfg.get(name)
        if val is not None and not isinstance(val, Mapping):
            raise ValueError(f"{name} in {source} must be a mapping of settings (key: value), got {val!r}")
    algo = cfg.get("algo")
    if algo is not None and not isinstance(algo, str):
        raise ValueError(f"algo in {source} must be a string (ppo or sac), got {algo!r}")
    for name in ("policy",):
        if cfg.get(name) is not None and not isinstance(cfg[name], str):
            raise ValueError(f"{name} in {source} must be a string, got {cfg[name]!r}")
    if "time_masked" in cfg and not isinstance(cfg["time_masked"], bool):
        raise ValueError(f"time_masked in {source} must be true or false, got {cfg['time_masked']!r}")
    scopes: list[tuple[str, Mapping]] = [("", cfg)]
    scopes += [(f"{s}.", cfg[s]) for s in SECTIONS if s != "env" and isinstance(cfg.get(s), Mapping)]
    for prefix, section in scopes:
        for key, val in section.items():
            if key in COUNTS and not _is_count(val):
                raise ValueError(f"{prefix}{key} in {source} must be an integer >= 1, got {val!r}")
            if key in REALS and not _is_real(val):
                raise ValueError(f"{prefix}{key} in {source} must be a finite real number, got {val!r}")
    pk = cfg.get("policy_kwargs") or {}
    if "net_arch" in pk:
        arch = pk["net_arch"]
        if isinstance(arch, Mapping):
            for k, v in arch.items():
                _layers(f"policy_kwargs.net_arch.{k} in {source}", v)
        else:
            _layers(f"policy_kwargs.net_arch in {source}", arch)
    if "activation_fn" in pk and not isinstance(pk["activation_fn"], str):
        raise ValueError(f"policy_kwargs.activation_fn in {source} must be a string, got {pk['activation_fn']!r}")
    try:
        EnvConfig.from_dict(cfg.get("env") or {})
    except ValueError as exc:
        raise ValueError(f"env in {source}: {exc}") from None
    except TypeError as exc:  # e.g. a reward section that is not a mapping
        raise ValueError(f"env in {source}: {exc}") from None
