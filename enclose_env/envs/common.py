"""What the env faces share and that needs neither PettingZoo nor SB3: a config from keyword
arguments, the expert object check, and the Gymnasium registration of ``Enclose-v0``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from enclose_env.config import EnvConfig

#: the Gymnasium id of the centralised env (:class:`enclose_env.envs.gym_env.EncloseGymEnv`)
ENV_ID = "Enclose-v0"


def resolve_config(config: EnvConfig | Mapping[str, Any] | None, overrides: Mapping[str, Any]) -> EnvConfig:
    """An EnvConfig from a config, a plain mapping (unknown keys raise) or None, then ``overrides``
    (EnvConfig field names; unknown ones raise with the list of known ones)."""
    if config is None:
        cfg = EnvConfig()
    elif isinstance(config, EnvConfig):
        cfg = config
    elif isinstance(config, Mapping):
        cfg = EnvConfig.from_dict(config)
    else:
        raise ValueError(f"config must be an EnvConfig, a dict or None, got {type(config).__name__}")
    if overrides:
        data = dict(overrides)
        if isinstance(data.get("reward"), Mapping):
            data["reward"] = EnvConfig.from_dict({"reward": data["reward"]}).reward
        cfg = cfg.replace(**data)
    return cfg


def resolve_expert(expert):
    """Check that ``expert`` is None or a policy object with ``predict()`` (names are resolved to
    objects by the CLI layer, :func:`enclose_cli.policies.make_policy`)."""
    if expert is None:
        return None
    if not callable(getattr(expert, "predict", None)):
        raise ValueError(
            f"expert must be a policy object with predict() (e.g. baselines.expert.make_expert('variable-angles')), "
            f"got {type(expert).__name__}"
        )
    return expert


def register_envs() -> None:
    """Register ``Enclose-v0`` with Gymnasium (idempotent; done when ``enclose_env`` is imported).
    Gymnasium 1.x has no plugin entry points, so ``gymnasium.make("Enclose-v0")`` needs
    ``import enclose_env`` first; ``gymnasium.make("enclose_env:Enclose-v0")`` imports it itself."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="enclose_env.envs.gym_env:EncloseGymEnv", max_episode_steps=None)
