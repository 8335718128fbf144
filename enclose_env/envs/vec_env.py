"""A Stable-Baselines3 ``VecEnv`` with parameter sharing on the batched core.

``EncloseVecEnv(cfg, n_envs=B)`` runs ``EncloseCore(cfg, B)`` and exposes its B envs x N robots as
``num_envs = B * N`` agent slots of ONE robot each (row = b * N + i, env-major, the layout of
:mod:`baselines.policies`), so one SB3 policy is shared by every robot. ``observation_space`` and
``action_space`` are one robot's: ``Box(-10, 10, (core.obs_dim,))`` (``core.obs_fields``: 26 + 2 preview_steps) and
``Box(-1, 1, (2,))`` (v / max_speed, omega / max_turn_rate).

SB3 conventions, as ``DummyVecEnv`` has them:

* ``seed(s)`` stores the seed; the next ``reset()`` gives env b the seed ``s + b`` (all N slots of an
  env share it, since they share one world). ``PPO(..., seed=s)`` therefore reproduces bit for bit.
* auto-reset: when env b terminates or truncates, its N slots return ``done = True``,
  ``infos[k]["terminal_observation"]`` (that robot's last observation) and
  ``infos[k]["TimeLimit.truncated"]``; the returned observation is already the reset one. Only the
  finished envs are reset (``core.reset(env_mask=...)``), each continuing its own generator.
* the step is array code over (B, N): the only per-slot work is the list of info dicts SB3 requires,
  which is built cheaply (see :meth:`EncloseVecEnv.step_wait`).

An optional ``expert`` (any object with ``reset(core, env_mask)`` and ``predict(obs)``, e.g.
``baselines.expert.make_expert("constant-scale")``) is kept in sync with the core's resets and
its actions on the current observations are exposed as :attr:`EncloseVecEnv.expert_actions` (B * N, 2)
for behaviour cloning and DAgger.

Why this lives in the simulation layer: it is a face of the core, like the PettingZoo and Gymnasium
envs, and needs nothing above ``enclose_env`` (only SB3's ``VecEnv`` base, a core dependency), so
``enclose_env.envs.enclose_v0.vec_env`` can offer it without an upward import. ``agents`` (training,
imitation) uses it from here.

Example::

    from stable_baselines3 import PPO
    from enclose_env.envs import enclose_v0
    env = enclose_v0.vec_env(n_envs=8, target="random", horizon=400)
    model = PPO("MlpPolicy", env, seed=0, n_steps=64).learn(2_000)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from enclose_env.config import EnvConfig
from enclose_env.core import OBS_CLIP, EncloseCore
from enclose_env.rollout import reset_finished

_EMPTY: dict[str, Any] = {}


class EncloseVecEnv(VecEnv):
    """B envs x N robots as B * N parameter-sharing SB3 slots (see the module docstring).

    Args:
        config: the env configuration (default ``EnvConfig()``); ``overrides`` replace fields of it.
        n_envs: B, the number of independent worlds (>= 1).
        expert: optional analytic policy whose actions on the current observations are kept in
            :attr:`expert_actions`.
        render_mode: None or ``"rgb_array"`` (an image of env 0).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}  # noqa: RUF012 - SB3's VecEnv convention

    def __init__(
        self,
        config: EnvConfig | None = None,
        n_envs: int = 1,
        expert: Any | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        cfg = config if config is not None else EnvConfig()
        if overrides:
            cfg = cfg.replace(**overrides)
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs = {n_envs!r} must be an integer in [1, inf)")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r} is not one of [None, 'rgb_array']")
        self.cfg = cfg
        self.core = EncloseCore(cfg, int(n_envs))
        self.n_envs, self.n_robots = self.core.B, self.core.N
        self.render_mode = render_mode
        self.expert = expert
        obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.core.obs_dim,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        super().__init__(self.n_envs * self.n_robots, obs_space, act_space)
        self.metadata = {"render_modes": ["rgb_array"]}
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self._infos: list[dict[str, Any]] = [_EMPTY] * self.num_envs
        self._dirty = np.zeros(0, dtype=np.int64)  # slots whose info dict is not the shared empty one
        self._started = False
        #: the core's info dict of the last step or reset (dict of (B, N) arrays)
        self.last_info: dict[str, np.ndarray] = {}
        #: expert actions (B * N, 2) on the current observations (only with an expert)
        self.expert_actions: np.ndarray | None = None
        #: wall seconds spent inside step_wait / reset (the env's share of training time)
        self.env_time = 0.0
        self.env_steps = 0

    # ------------------------------------------------------------------ seeding and reset
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next reset: env b gets ``seed + b``. Returns one seed per slot."""
        if seed is None:
            # fresh OS entropy, never the global numpy generator
            seed = int(np.random.SeedSequence().entropy % np.iinfo(np.uint32).max)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed = {seed!r} must be an integer in [0, inf) or None")
        self._pending_seed = int(seed)
        return [int(seed) + k // self.n_robots for k in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        """Reset every env (with the seeds of the last :meth:`seed` call, once) -> obs (B * N, core.obs_dim)."""
        t0 = time.perf_counter()
        obs, info = self.core.reset(seeds=self._pending_seed)
        self._pending_seed = None
        self._reset_seeds()
        self._reset_options()
        self._clear_infos()
        self.last_info = info
        self._started = True
        flat = obs.reshape(self.num_envs, self.core.obs_dim)
        if self.expert is not None:
            self.expert.reset(self.core)
            self.expert_actions = self._expert_predict(flat)
        self.env_time += time.perf_counter() - t0
        return flat

    # ------------------------------------------------------------------ stepping
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._check_actions(actions)

    def _check_actions(self, actions: Any) -> np.ndarray:
        """Real numbers of shape exactly (num_envs, 2): a flat (2 * num_envs,) array would reshape
        silently into the wrong rows, and complex or text entries have no meaning as commands."""
        want = f"a real float array of shape ({self.num_envs}, 2): (v, omega) in [-1, 1] per agent slot"
        try:
            arr = np.asarray(actions)
        except (TypeError, ValueError):  # ragged nested lists
            raise ValueError(f"actions of type {type(actions).__name__} are not an array; expected {want}") from None
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions have dtype {arr.dtype}; expected {want}")
        if arr.shape != (self.num_envs, 2):
            raise ValueError(f"actions have shape {arr.shape}; expected {want}")
        return arr

    def step_wait(self) -> VecEnvStepReturn:
        """One step of every env, auto-resetting the finished ones (SB3 convention)."""
        t0 = time.perf_counter()
        if not self._started:
            raise RuntimeError("call reset() before step()")
        B, N = self.n_envs, self.n_robots
        a = np.asarray(self._actions, dtype=np.float64).reshape(B, N, 2)
        obs, rew, term, trunc, info = self.core.step(a)
        self.last_info = info
        done_env = term | trunc  # (B,)
        dones = np.repeat(done_env, N)  # (B * N,)
        self._clear_infos()
        flat = obs.reshape(self.num_envs, self.core.obs_dim)
        if done_env.any():
            # Only finished envs get dicts with keys; fresh dicts (never mutated afterwards), so an
            # info a caller keeps stays valid.
            slots = np.flatnonzero(dones)
            term_obs = flat[slots].copy()
            trunc_slot = np.repeat(trunc, N)[slots]
            for j, k in enumerate(slots.tolist()):
                self._infos[k] = {"terminal_observation": term_obs[j], "TimeLimit.truncated": bool(trunc_slot[j])}
            self._dirty = slots
            # the finished envs restart; the info is that of the state the returned obs describes
            obs, self.last_info = reset_finished(self.core, done_env, obs, info, self.expert)
            flat = obs.reshape(self.num_envs, self.core.obs_dim)
        if self.expert is not None:
            self.expert_actions = self._expert_predict(flat)
        self.env_steps += 1
        self.env_time += time.perf_counter() - t0
        return flat, rew.reshape(-1).astype(np.float32), dones, list(self._infos)

    def _clear_infos(self) -> None:
        for k in self._dirty.tolist():  # only the slots that finished last step
            self._infos[k] = _EMPTY
        self._dirty = np.zeros(0, dtype=np.int64)

    def _expert_predict(self, flat_obs: np.ndarray) -> np.ndarray:
        act, _ = self.expert.predict(flat_obs, deterministic=True)
        return np.asarray(act, dtype=np.float32).reshape(self.num_envs, 2)

    # ------------------------------------------------------------------ SB3 plumbing
    def close(self) -> None:
        self._started = False

    def _target(self, name: str):
        """Attributes live on the VecEnv itself or on the shared core (one object for every slot)."""
        if name in self.__dict__ or hasattr(type(self), name):
            return self
        return self.core

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the VecEnv (or, failing that, of the core), once per requested slot."""
        idx = list(self._get_indices(indices))
        obj = self._target(attr_name)
        value = getattr(obj, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute; all slots share one world, so it is set once for all of them."""
        setattr(self._target(attr_name), attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a method of the VecEnv or the core once and return its result for each slot."""
        idx = list(self._get_indices(indices))
        result = getattr(self._target(method_name), method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    # ------------------------------------------------------------------ rendering
    def get_images(self) -> Sequence[np.ndarray | None]:
        img = self.render_rgb(0)
        return [img if k < self.n_robots else None for k in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """An RGB image (H, W, 3) uint8 of env 0 (``render_mode="rgb_array"``)."""
        mode = mode or self.render_mode
        if mode != "rgb_array":
            raise ValueError(f"render mode = {mode!r} is not supported; use 'rgb_array'")
        return self.render_rgb(0)

    def render_rgb(self, env: int = 0) -> np.ndarray:
        """Render env ``env`` with :class:`enclose_env.viz.rendering.Renderer` (a small matplotlib frame
        if that module is missing)."""
        if not 0 <= env < self.n_envs:
            raise ValueError(f"env = {env!r} is outside the allowed range [0, {self.n_envs - 1}]")
        try:
            from enclose_env.viz.rendering import Renderer
        except ImportError:
            return _matplotlib_frame(self.core, env)
        renderer = Renderer(self.core, env_index=env)
        try:
            renderer.reset()
            return np.asarray(renderer.rgb_array())
        finally:
            renderer.close()


def _matplotlib_frame(core: EncloseCore, env: int) -> np.ndarray:
    """Target, robots and FOV wedges of one env as an RGB array (Agg backend, no window)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 4), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    tgt = core.target_state()[env]
    rob = core.robots[env]
    ax.plot(tgt[0], tgt[1], "k*", ms=10)
    ray = 1.2 * float(np.max(core.radii))
    for i in range(core.N):
        x, y, phi = rob[i]
        axis, beta = phi + core.camera[i], core.fov_half_angles[i]
        for s in (-1, 1):
            ax.plot([x, x + ray * np.cos(axis + s * beta)], [y, y + ray * np.sin(axis + s * beta)], "c-", lw=0.6)
        ax.plot(x, y, "o", color=f"C{i}")
        ax.arrow(x, y, 0.8 * np.cos(phi), 0.8 * np.sin(phi), head_width=0.3, color=f"C{i}")
    lim = 1.6 * float(np.max(core.radii))
    ax.set_xlim(tgt[0] - lim, tgt[0] + lim)
    ax.set_ylim(tgt[1] - lim, tgt[1] + lim)
    ax.set_aspect("equal")
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img
