"""Residual learning on the online expert, the FOV safety filter in training, and a mixture of
training conditions: the VecEnv stack a training config asks for, and the policy a residual model is.

Residual policy learning (Silver et al. 2018; Johannink et al. 2019): the executed action is the
expert's plus a learned, bounded correction,

    a = clip(a_expert(o) + scale * r(o), -1, 1),   r(o) in [-1, 1]^2,

so a zero residual is exactly the expert, and PPO learns only what the expert gets wrong (its
latency, its noise, its rigid fallback on infeasible plans). The expert runs inside every training
env, batched (:attr:`enclose_env.envs.vec_env.EncloseVecEnv.expert_actions`).

The stack :func:`build_training_env` makes from a training config (keys of ``agents/hyperparams/ppo.yml``):

1. one :class:`~enclose_env.envs.vec_env.EncloseVecEnv` per ``mixture`` group (each a share of
   ``n_envs`` with its own env overrides: noise, latency, curvature), concatenated by
   :class:`MixtureVecEnv` (one group: the env itself);
2. ``safety_filter`` (``{rate, margin_deg}``): each group's env wrapped in
   :class:`~enclose_env.envs.safety_wrappers.SafetyFilterVecEnv` (shielded RL);
3. ``residual`` (``{expert, scale}``): :class:`ResidualVecEnv` on top, which turns the learner's action
   into the executed one.

A model trained so records these settings in its file; :func:`wrap_loaded_policy` makes it the policy
it was trained as (expert plus residual, through the filter) when it is loaded.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from enclose_env.config import EnvConfig
from enclose_env.envs.safety_wrappers import SafetyFilterVecEnv
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.safety import DEFAULT_MARGIN, DEFAULT_RATE, SafetyFilteredPolicy

#: the residual's default bound, in normalised action units (a third of the range)
DEFAULT_SCALE = 0.3


# ---------------------------------------------------------------------------------------- settings
def residual_settings(cfg: dict[str, Any]) -> dict[str, Any] | None:
    """The config's ``residual`` section, checked: ``{"expert": "expert:<strategy>", "scale": s}``
    with s in (0, 2]; None without one."""
    r = cfg.get("residual")
    if r is None:
        return None
    if not isinstance(r, dict) or set(r) - {"expert", "scale"}:
        raise ValueError(f"residual = {r!r} must be a mapping with keys 'expert' and 'scale'")
    expert = r.get("expert", "expert:constant-scale")
    if not isinstance(expert, str) or not expert.startswith("expert:"):
        raise ValueError(f"residual.expert = {expert!r} must name an expert, 'expert:<strategy>'")
    scale = r.get("scale", DEFAULT_SCALE)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < float(scale) <= 2.0:
        raise ValueError(f"residual.scale = {scale!r} is outside the allowed range (0, 2]")
    return {"expert": expert, "scale": float(scale)}


def filter_settings(cfg: dict[str, Any]) -> dict[str, float] | None:
    """The config's ``safety_filter`` section (``true`` or ``{rate, margin_deg}``), checked, as
    ``{"rate": 1/s, "margin": rad}``; None when absent or false."""
    f = cfg.get("safety_filter")
    if f is None or f is False:
        return None
    if f is True:
        f = {}
    if not isinstance(f, dict) or set(f) - {"rate", "margin_deg"}:
        raise ValueError(f"safety_filter = {f!r} must be true or a mapping with keys 'rate' and 'margin_deg'")
    out = {"rate": float(f.get("rate", DEFAULT_RATE)), "margin": math.radians(float(f.get("margin_deg", math.degrees(DEFAULT_MARGIN))))}
    from enclose_env.safety import FovSafetyFilter

    FovSafetyFilter(EnvConfig(), **out)  # the ranges, checked now
    return out


def mixture_groups(cfg: dict[str, Any], env_cfg: EnvConfig, n_envs: int) -> list[tuple[EnvConfig, int]]:
    """The config's ``mixture`` (a list of ``{share, env}``) as (EnvConfig, number of envs) per group:
    shares normalised, envs split by largest remainder, each group at least one env when there are
    enough envs (with fewer envs than groups, groups get one env each in share order, ties in list
    order, and the rest none: they are left out). Without a mixture: one group, the config's env."""
    groups = cfg.get("mixture")
    if not groups:
        return [(env_cfg, n_envs)]
    if not isinstance(groups, list) or not all(isinstance(g, dict) and set(g) <= {"share", "env"} for g in groups):
        raise ValueError("mixture must be a list of mappings with keys 'share' and 'env'")
    shares = []
    for k, g in enumerate(groups):
        s = g.get("share", 1.0)
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0.0 < float(s) <= 1e6:
            raise ValueError(f"mixture[{k}].share = {s!r} is outside the allowed range (0, 1e6]")
        shares.append(float(s))
    w = np.asarray(shares) / sum(shares)
    if n_envs < len(groups):
        counts = np.zeros(len(groups), dtype=int)
        counts[np.argsort(-w, kind="stable")[:n_envs]] = 1
    else:
        extra = n_envs - len(groups)  # one env each, the rest by share
        raw = w * extra
        counts = np.floor(raw).astype(int) + 1
        for k in np.argsort(-(raw - np.floor(raw)), kind="stable")[: extra - int(np.floor(raw).sum())]:
            counts[k] += 1
    out = []
    for k, g in enumerate(groups):
        if counts[k] == 0:
            continue
        over = g.get("env") or {}
        if not isinstance(over, dict):
            raise ValueError(f"mixture[{k}].env = {over!r} must be a mapping of EnvConfig fields")
        out.append((EnvConfig.from_dict({**env_cfg.to_dict(), **over}), int(counts[k])))
    return out


# ---------------------------------------------------------------------------------------- VecEnvs
class MixtureVecEnv(VecEnv):
    """Several VecEnvs of one team (same observation and action spaces) as one: their slots one
    after the other. ``seed(s)`` gives env b of the whole (counted over the groups) the seed s + b,
    as one EncloseVecEnv would; ``expert_actions``, ``env_time`` and ``last_info`` are the groups'
    joined (``last_info`` keyed by group index)."""

    def __init__(self, envs: Sequence[VecEnv]):
        envs = list(envs)
        if not envs:
            raise ValueError("a mixture needs at least one env")
        first = envs[0]
        for e in envs[1:]:
            if e.observation_space != first.observation_space or e.action_space != first.action_space:
                raise ValueError("every group of a mixture must have the same observation and action spaces "
                                 "(same n_robots and preview_steps)")
        self.envs = envs
        self.n_robots = first.n_robots
        self.n_envs = sum(e.n_envs for e in envs)
        self._bounds = np.cumsum([0] + [e.num_envs for e in envs])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self.cfg = first.cfg

    @property
    def expert(self):
        return self.envs[0].expert

    @property
    def expert_actions(self) -> np.ndarray | None:
        parts = [e.expert_actions for e in self.envs]
        return None if any(p is None for p in parts) else np.concatenate(parts)

    @property
    def env_time(self) -> float:
        return float(sum(e.env_time for e in self.envs))

    @env_time.setter
    def env_time(self, value: float) -> None:
        for e in self.envs:
            e.env_time = value / len(self.envs)

    @property
    def env_steps(self) -> int:
        return int(self.envs[0].env_steps)

    @env_steps.setter
    def env_steps(self, value: int) -> None:
        for e in self.envs:
            e.env_steps = value

    def seed(self, seed: int | None = None):
        out, offset = [], 0
        for e in self.envs:
            out += e.seed(None if seed is None else int(seed) + offset)
            offset += e.n_envs
        return out

    def reset(self):
        return np.concatenate([e.reset() for e in self.envs])

    def step_async(self, actions: np.ndarray) -> None:
        a = _check(actions, self.num_envs)
        for k, e in enumerate(self.envs):
            e.step_async(a[self._bounds[k]:self._bounds[k + 1]])

    def step_wait(self):
        parts = [e.step_wait() for e in self.envs]
        obs = np.concatenate([p[0] for p in parts])
        rew = np.concatenate([p[1] for p in parts])
        dones = np.concatenate([p[2] for p in parts])
        infos = [i for p in parts for i in p[3]]
        return obs, rew, dones, infos

    def close(self) -> None:
        for e in self.envs:
            e.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.envs[0], attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        for e in self.envs:
            setattr(e, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.envs[0], method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    @property
    def last_info(self) -> dict[int, dict[str, np.ndarray]]:
        return {k: e.last_info for k, e in enumerate(self.envs)}


def _check(actions: Any, rows: int) -> np.ndarray:
    arr = np.asarray(actions)
    if arr.dtype.kind not in "fiu" or arr.shape != (rows, 2):
        raise ValueError(f"actions have shape {arr.shape} and dtype {arr.dtype}; expected a real float array of "
                         f"shape ({rows}, 2): (v, omega) in [-1, 1] per agent slot")
    return arr


class _Timed:
    """What training reads from the wrapped EncloseVecEnv, passed through a wrapper: the env's share of
    the time (plus the wrapper's own ``_own_time``) and the vector steps, both resettable."""

    _own_time = 0.0

    @property
    def env_time(self) -> float:
        return self.venv.env_time + self._own_time

    @env_time.setter
    def env_time(self, value: float) -> None:
        self.venv.env_time, self._own_time = value, 0.0

    @property
    def env_steps(self) -> int:
        return self.venv.env_steps

    @env_steps.setter
    def env_steps(self, value: int) -> None:
        self.venv.env_steps = value


class ResidualVecEnv(_Timed, VecEnvWrapper):
    """The learner's action is a residual r in [-1, 1]^2; the env executes
    clip(expert_actions + scale * r, -1, 1) (module docstring). The wrapped VecEnv must carry the
    expert (``expert_actions``)."""

    def __init__(self, venv: VecEnv, scale: float = DEFAULT_SCALE):
        if getattr(venv, "expert_actions", None) is None and getattr(venv, "expert", None) is None:
            raise ValueError("a residual env needs the expert inside its envs (EncloseVecEnv(..., expert=...))")
        super().__init__(venv)
        self.scale = float(scale)
        self.n_envs, self.n_robots = venv.n_envs, venv.n_robots
        self.cfg = venv.cfg

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        r = _check(actions, self.num_envs)
        expert = self.venv.expert_actions
        self.venv.step_async(np.clip(expert + self.scale * np.clip(r, -1.0, 1.0), -1.0, 1.0).astype(np.float32))

    def step_wait(self):
        return self.venv.step_wait()


def build_training_env(cfg: dict[str, Any], env_cfg: EnvConfig, n_envs: int, expert: Any | None = None,
                       residual: bool = True) -> VecEnv:
    """The VecEnv stack of the module docstring. ``expert``: a policy for the envs' ``expert_actions``
    (one copy per group); a ``residual`` config brings its own expert when none is given.
    ``residual=False`` leaves the residual wrapper out (the warm start's demonstrations)."""
    res = residual_settings(cfg) if residual else None
    if res is not None and expert is None:
        from baselines.policy_spec import make_analytic_policy

        expert = make_analytic_policy(res["expert"], default_fallback="rigid")
    filt = filter_settings(cfg)
    groups = mixture_groups(cfg, env_cfg, n_envs)
    envs = []
    for k, (gcfg, n) in enumerate(groups):
        ex = expert if k == 0 or expert is None else copy.deepcopy(expert)
        e: VecEnv = EncloseVecEnv(gcfg, n_envs=n, expert=ex)
        if filt is not None:
            e = _FilteredGroup(e, filt["rate"], filt["margin"])
        envs.append(e)
    venv = envs[0] if len(envs) == 1 else MixtureVecEnv(envs)
    if res is not None:
        venv = ResidualVecEnv(venv, res["scale"])
    return venv


class _FilteredGroup(_Timed, SafetyFilterVecEnv):
    """A SafetyFilterVecEnv that passes on what training reads from an EncloseVecEnv (the expert, the
    env's share of the time, with the filter's own time counted in it)."""

    def __init__(self, venv: EncloseVecEnv, rate: float, margin: float):
        super().__init__(venv, rate, margin)
        self.n_envs, self.n_robots, self.cfg = venv.n_envs, venv.n_robots, venv.cfg

    @property
    def expert(self):
        return self.venv.expert

    @property
    def expert_actions(self):
        return self.venv.expert_actions

    def step_async(self, actions):
        import time

        t0 = time.perf_counter()
        super().step_async(actions)
        self._own_time += time.perf_counter() - t0


# ---------------------------------------------------------------------------------------- policies
class ResidualPolicy:
    """A residual model as a policy: clip(expert(o) + scale * model(o), -1, 1). ``reset(core,
    env_mask)`` resets the expert (it plans for the core's targets)."""

    def __init__(self, expert: Any, model: Any, scale: float):
        self.expert, self.model, self.scale = expert, model, float(scale)
        self.name = f"residual({getattr(expert, 'name', 'expert')})"

    def reset(self, core=None, env_mask=None) -> None:
        self.expert.reset(core, env_mask)
        if callable(getattr(self.model, "reset", None)):
            self.model.reset(core, env_mask)

    @property
    def fallbacks(self) -> int:
        return int(getattr(self.expert, "fallbacks", 0))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        a_e, _ = self.expert.predict(observation, deterministic=True)
        r, _ = self.model.predict(observation, deterministic=deterministic)
        a = np.asarray(a_e, dtype=np.float64) + self.scale * np.clip(np.asarray(r, dtype=np.float64), -1.0, 1.0)
        return np.clip(a, -1.0, 1.0).astype(np.float32), None


def wrap_loaded_policy(policy: Any, training_config: dict[str, Any] | None) -> Any:
    """The policy a model was trained as: expert plus residual when its config has ``residual``, through
    the safety filter when it has ``safety_filter``; else ``policy`` itself."""
    cfg = training_config or {}
    res = residual_settings(cfg)
    if res is not None:
        from baselines.policy_spec import make_analytic_policy

        policy = ResidualPolicy(make_analytic_policy(res["expert"], default_fallback="rigid"), policy, res["scale"])
    filt = filter_settings(cfg)
    if filt is not None:
        policy = SafetyFilteredPolicy(policy, rate=filt["rate"], margin=filt["margin"])
    return policy


def zero_action_head(model: Any) -> None:
    """Set the actor's output layer to zero (weights and bias): the residual starts at exactly zero,
    so the first policy is the expert."""
    import torch

    head = model.policy.action_net
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
