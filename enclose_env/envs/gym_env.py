"""Gymnasium face of the core: one centralised agent commanding every robot (id ``Enclose-v0``).

The MDP is that of :class:`enclose_env.envs.parallel_env.EncloseParallelEnv` (see its docstring for the
observation table, the reward terms and the episode end) with the robots' spaces concatenated.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import gymnasium
import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import OBS_CLIP, EncloseCore, real_array
from enclose_env.core import INFO_KEYS as INFO_FIELDS
from enclose_env.envs.common import register_envs, resolve_config, resolve_expert

REWARD_REDUCTIONS = ("sum", "mean")


class EncloseGymEnv(gymnasium.Env):
    """Centralised multi-robot target enclosing under camera FOV limits.

    ## Description

    The PettingZoo env's task (``EncloseParallelEnv``: N unicycle robots with fixed limited-FOV
    cameras keep a formation around a moving target and the target inside every image; paper
    Section II, eq. 1-6 and 14) with one controller for the whole team.

    ## Action Space

    ``Box(-1, 1, (2 N,), float32)``: robot-major (v_0, omega_0, v_1, omega_1, ...), each normalised
    by (max_speed, max_turn_rate). Values outside [-1, 1] are clipped; NaN or inf raise ValueError.

    ## Observation Space

    ``Box(-10, 10, (D N,), float32)``: the N robots' local observations (``core.obs_fields``,
    D = 26 + 2 ``preview_steps`` each, table in ``EncloseParallelEnv``) concatenated, robot-major.

    ## Rewards

    ``reward_reduction='sum'`` (default): the sum over robots of the per-robot rewards
    ``r_i = -w_fov 1[out of FOV] - w_fov_excess excess_i - w_formation slot_dist_i / d_0i
    - w_control |a_i|^2 - w_collision 1[collision_i]``; ``'mean'``: their mean (a scale-free
    return across N). The per-robot rewards are in ``info['rewards']``.

    ## Starting State, Episode End

    As ``EncloseParallelEnv``: robots on their reference poses plus seeded noise; truncated at
    ``horizon`` steps (Gymnasium's TimeLimit is not needed: ``max_episode_steps=None`` at
    registration, the horizon is in the config); terminated on collision if
    ``terminate_on_collision``.

    ## Info

    Per-robot arrays (N,): ``bearing``, ``in_fov``, ``fov_margin``, ``d``, ``theta``, ``scale_error``,
    ``angle_error``, ``slot_distance``, ``collision``, ``target_visible``, ``rewards``; ``expert_action`` (2 N,) float32
    when built with ``expert=``.

    ## Arguments

    ``gymnasium.make("Enclose-v0", config=None, render_mode=None, reward_reduction="sum",
    expert=None, **overrides)``, overrides being EnvConfig fields.

    ## Example

    >>> import gymnasium, enclose_env
    >>> env = gymnasium.make("Enclose-v0", horizon=20)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (130,)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        reward_reduction: str = "sum",
        expert=None,
        **overrides: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r} is not one of {[None, *self.metadata['render_modes']]}")
        if reward_reduction not in REWARD_REDUCTIONS:
            raise ValueError(f"reward_reduction = {reward_reduction!r} is not one of {list(REWARD_REDUCTIONS)}")
        self.config = resolve_config(config, overrides)
        self.core = EncloseCore(self.config, batch_size=1)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.config.dt}
        self.render_mode = render_mode
        self.reward_reduction = reward_reduction
        n = self.config.n_robots
        self.observation_space = gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (n * self.core.obs_dim,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        self.expert = resolve_expert(expert)
        self._core_seeded = False
        self._done = True
        self._renderer = None
        if render_mode is not None:
            from enclose_env.viz.rendering import Renderer  # matplotlib itself loads at the first frame

            self._renderer = Renderer(self.core)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode. ``seed`` seeds ``self.np_random`` (Gymnasium) and the core with the same
        int, so ``reset(seed=s)`` reproduces the PettingZoo env and ``EncloseCore`` seeded with s.
        Without a seed the core keeps its generator; on a first unseeded reset it is seeded with an
        int drawn from ``self.np_random``."""
        super().reset(seed=seed)
        if seed is not None:
            core_seeds = [int(seed)]
        elif not self._core_seeded:
            core_seeds = [int(self.np_random.integers(0, 2**63 - 1))]
        else:
            core_seeds = None
        self._core_seeded = True
        obs, info = self.core.reset(seeds=core_seeds)
        self._done = False
        if self.expert is not None and callable(getattr(self.expert, "reset", None)):
            self.expert.reset(self.core)
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return obs.reshape(-1), self._info(info, obs, None)

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over; call reset() before step()")
        a = real_array(action, "action")  # strings, None, complex: one-line ValueError, as the core
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, rewards, terminated, truncated, info = self.core.step(a.reshape(1, self.core.N, 2))
        self._done = bool(terminated[0] or truncated[0])
        if self._renderer is not None:
            self._renderer.record()
        r = rewards[0]
        reward = float(np.sum(r) if self.reward_reduction == "sum" else np.mean(r))
        if self.render_mode == "human":
            self.render()
        return obs.reshape(-1), reward, bool(terminated[0]), bool(truncated[0]), self._info(info, obs, r)

    def _info(self, info, obs, rewards) -> dict[str, np.ndarray]:
        out = {k: np.array(info[k][0]) for k in INFO_FIELDS}
        out["rewards"] = np.zeros(self.core.N) if rewards is None else np.array(rewards, dtype=float)
        if self.expert is not None:
            act, _ = self.expert.predict(obs.reshape(self.core.N, -1), deterministic=True)
            out["expert_action"] = np.asarray(act, dtype=np.float32).reshape(-1)
        return out

    def render(self):
        """``rgb_array``: (640, 640, 3) uint8; ``human``: a window (headless: off screen only)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.render_mode == "rgb_array":
            return self._renderer.rgb_array()
        self._renderer.show()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()


register_envs()
