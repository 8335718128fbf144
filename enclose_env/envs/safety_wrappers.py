"""The FOV safety filter (:mod:`enclose_env.safety`) as wrappers on the faces, so learners can train
through it (shielded RL): the learner proposes, the filter corrects, the robots execute the corrected
action, and the learner's own proposal is what its algorithm stores.

* :class:`SafetyFilterVecEnv` (SB3 ``VecEnvWrapper``) on an :class:`~enclose_env.envs.vec_env.EncloseVecEnv`
  (innermost: the filter reads the raw observations, so wrap it before ``VecNormalize``). The flags
  go into the info dicts of the slots where they are True (``infos[k].get("filter_active", False)``:
  most steps change no action, and SB3's per-slot dicts would cost more than the step), and as
  (B, N) arrays into :attr:`SafetyFilterVecEnv.last_info`.
* :class:`SafetyFilterParallelEnv` (PettingZoo ``BaseParallelWrapper``) on an
  :class:`~enclose_env.envs.parallel_env.EncloseParallelEnv`: every robot's info dict carries
  ``filter_active`` and ``filter_infeasible``.
* :class:`SafetyFilterGymEnv` (Gymnasium ``Wrapper``) on the ``Enclose-v0`` env: ``info`` carries
  the two flags as (N,) arrays.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3.common.vec_env import VecEnvWrapper

from enclose_env.core import real_array
from enclose_env.envs.gym_env import EncloseGymEnv
from enclose_env.envs.parallel_env import EncloseParallelEnv
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.safety import DEFAULT_MARGIN, DEFAULT_RATE, FilterResult, FovSafetyFilter

def _require(env: Any, cls: type, what: str) -> None:
    if not isinstance(env, cls):
        raise TypeError(f"the safety filter wraps {what} directly (it reads the raw observations), "
                        f"got {type(env).__name__}")


class SafetyFilterVecEnv(VecEnvWrapper):
    """An :class:`EncloseVecEnv` whose actions pass through a :class:`FovSafetyFilter` (module docstring)."""

    def __init__(self, venv: EncloseVecEnv, rate: float = DEFAULT_RATE, margin: float = DEFAULT_MARGIN):
        _require(venv, EncloseVecEnv, "an EncloseVecEnv")
        super().__init__(venv)
        self.safety_filter = FovSafetyFilter(venv.cfg, rate, margin)
        self._obs: np.ndarray | None = None
        #: the latest FilterResult (rows as the VecEnv's slots)
        self.last_filter: FilterResult | None = None
        self.last_info: dict[str, np.ndarray] = {}

    @property
    def core(self):
        return self.venv.core

    def reset(self):
        self.safety_filter.reset()
        self._obs = self.venv.reset()
        self.last_info = dict(self.venv.last_info)
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = self.venv._check_actions(actions)
        self.last_filter = self.safety_filter.filter(self._obs, a)
        self.venv.step_async(self.last_filter.actions)

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        self._obs = obs
        res = self.last_filter
        done_env = np.asarray(dones, dtype=bool).reshape(self.venv.n_envs, self.venv.n_robots)[:, 0]
        if done_env.any():
            self.safety_filter.reset(done_env)  # those envs restarted
        flagged = res.active | res.infeasible
        for k in np.flatnonzero(flagged).tolist():
            infos[k] = {**infos[k], "filter_active": bool(res.active[k]), "filter_infeasible": bool(res.infeasible[k])}
        shape = (self.venv.n_envs, self.venv.n_robots)
        self.last_info = {**self.venv.last_info, "filter_active": res.active.reshape(shape),
                          "filter_infeasible": res.infeasible.reshape(shape)}
        return obs, rew, dones, infos


class SafetyFilterParallelEnv(BaseParallelWrapper):
    """An :class:`EncloseParallelEnv` whose robots' actions pass through a :class:`FovSafetyFilter`."""

    def __init__(self, env: EncloseParallelEnv, rate: float = DEFAULT_RATE, margin: float = DEFAULT_MARGIN):
        _require(env, EncloseParallelEnv, "an EncloseParallelEnv")
        super().__init__(env)
        self.safety_filter = FovSafetyFilter(env.config, rate, margin)
        self._obs: dict[str, np.ndarray] | None = None
        self.last_filter: FilterResult | None = None

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        self.safety_filter.reset()
        obs, infos = self.env.reset(seed=seed, options=options)
        self._obs = obs
        for ag in self.env.robot_agents:
            infos[ag] = {**infos[ag], "filter_active": False, "filter_infeasible": False}
        return obs, infos

    def step(self, actions):
        if self._obs is None or not self.env.agents:
            return self.env.step(actions)  # the env's own error: reset first
        robots = self.env.robot_agents
        missing = [ag for ag in robots if ag not in actions]
        if missing:
            return self.env.step(actions)  # the env's own error names them
        a = self.env._action_array([actions[ag] for ag in robots])
        o = np.stack([self._obs[ag] for ag in robots])
        res = self.last_filter = self.safety_filter.filter(o, a)
        filtered = dict(actions)
        for i, ag in enumerate(robots):
            filtered[ag] = res.actions[i].astype(np.float32)
        obs, rew, term, trunc, infos = self.env.step(filtered)
        self._obs = obs
        for i, ag in enumerate(robots):
            if ag in infos:
                infos[ag] = {**infos[ag], "filter_active": bool(res.active[i]), "filter_infeasible": bool(res.infeasible[i])}
        return obs, rew, term, trunc, infos


class SafetyFilterGymEnv(gymnasium.Wrapper):
    """The Gymnasium ``Enclose-v0`` env (flat (N * 2,) action) with its actions filtered."""

    def __init__(self, env: gymnasium.Env, rate: float = DEFAULT_RATE, margin: float = DEFAULT_MARGIN):
        _require(env.unwrapped, EncloseGymEnv, "the Enclose-v0 env")
        super().__init__(env)
        base = env.unwrapped
        self.safety_filter = FovSafetyFilter(base.config, rate, margin)
        self._n = base.core.N
        self._obs: np.ndarray | None = None
        self.last_filter: FilterResult | None = None

    def reset(self, **kwargs):
        self.safety_filter.reset()
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, {**info, "filter_active": np.zeros(self._n, bool), "filter_infeasible": np.zeros(self._n, bool)}

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = real_array(action, "action")
        if a.shape != self.action_space.shape:
            return self.env.step(action)  # the env's own error
        res = self.last_filter = self.safety_filter.filter(self._obs.reshape(self._n, -1), a.reshape(self._n, 2))
        obs, reward, term, trunc, info = self.env.step(res.actions.reshape(-1).astype(np.float32))
        self._obs = obs
        return obs, reward, term, trunc, {**info, "filter_active": res.active.copy(), "filter_infeasible": res.infeasible.copy()}
