"""PettingZoo face of the core: :class:`EncloseParallelEnv` is :class:`~enclose_env.core.EncloseCore`
with B = 1, plus dictionaries keyed by agent name.

The MDP contract is the class docstring (the README's table is generated from the same fields).
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS, OBS_CLIP, EncloseCore, observation_table, real_array
from enclose_env.envs.common import resolve_config, resolve_expert

#: info entries returned per agent (python scalars), all from the core's info arrays
INFO_FIELDS = INFO_KEYS
#: the name of the agent that steers an evasive target (``EnvConfig.target_agent``)
TARGET_AGENT = "target"


def _agent_infos(agents: list[str], cols: list[list]) -> dict[str, dict[str, Any]]:
    """One info dict per agent from one list per INFO_FIELDS field. A dict display with the keys
    written out builds in half the time of ``dict(zip(INFO_FIELDS, row))`` (about 2 us of a 20 us
    ParallelEnv step); the assert below keeps the keys and INFO_FIELDS the same."""
    return {ag: {"bearing": c0, "in_fov": c1, "fov_margin": c2, "d": c3, "theta": c4, "scale_error": c5,
                 "angle_error": c6, "slot_distance": c7, "collision": c8, "target_visible": c9, "unseen_reason": c10}
            for ag, c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10 in zip(agents, *cols)}


assert tuple(_agent_infos(["a"], [[k] for k in INFO_FIELDS])["a"].values()) == INFO_FIELDS


class EncloseParallelEnv(ParallelEnv):
    """N unicycle robots with fixed limited-FOV cameras enclose and track a moving target.

    ## Description

    The task of López-Nicolás, Aranda and Mezouar (IEEE T-RO), Section II: a target moves as a
    unicycle (eq. 1) along a known C1 velocity profile (default: the paper's ellipse, 200 s). Robot
    ``robot_i`` (the paper's robot i + 1) is a unicycle (eq. 2) whose camera axis is fixed at
    wrap(theta_0i + pi) from its heading, with half field of view beta. The robots must keep their
    formation slots (d_0i, theta_0i) around the target (eq. 3-6; theta_0i = pi (2 (i + 1) / N - 1) by
    default) AND keep the target inside every camera's FOV, |beta_ti| <= beta (eq. 14). A rigid
    formation does not: with d_0 = 5 m some robots lose the target near t = 50 s and t = 150 s
    (Fig. 3-4); adapting d(t) and theta_i(t) is the paper's planner. Every agent acts at once
    (parallel API); the env is the batched core with B = 1.

    ## Action Space

    ``Box(-1, 1, (2,), float32)`` per agent: (v_i / max_speed, omega_i / max_turn_rate). Values
    outside [-1, 1] are clipped (documented, same result as clipped input); NaN or inf raise
    ``ValueError``. Integrated exactly over dt as an arc (eq. 2 with constant commands).

    ## Observation Space

    ``Box(-10, 10, (26 + 2 K,), float32)`` per agent (K = ``preview_steps``, default 0: 26), in the
    robot's own frame, what a robot can know: its camera, a range estimate, the target's told or
    estimated velocity, its own slot. Every entry is clipped to [-OBS_CLIP, OBS_CLIP] = [-10, 10];
    the typical range is in the third column.

{OBS_TABLE}

    Sensing (``sensing``). ``'camera'`` (default): the camera-masked fields are measured only while
    the target is in the robot's usable FOV (the test of ``info['in_fov']``, the target's size
    included) and, with ``camera_range`` set, within that range; otherwise they hold the robot's last
    measurement unchanged, ``target_visible`` = 0 and ``target_age`` counts the seconds since it was
    taken (/ 10 s, clipped at 10). A robot that has never measured the target reads the unknown value:
    those fields 0 except ``target_cos_heading`` = 1, ``target_age`` = 10, ``target_shared`` = 0.
    With ``communication='share'`` a robot that does not see the target gets the team's
    measurement while any teammate sees it (the mean target position and heading of the seeing
    robots, in its own frame), with ``target_shared`` = 1. ``'full'``: every robot measures the
    target at every step (the paper's and our earlier assumption; for ablation).
    The velocity fields follow ``velocity_source``: ``'exact'`` told (never masked), ``'estimated'``
    each robot's own Kalman estimate from its camera measurements, predicted through dropouts.
    Noise and latency (Section IV-E) apply to the measurements before the camera model; with
    latency the detection is delayed with its measurement. Preview fields (``preview_steps`` = K > 0):
    the target's (v_t, omega_t), told, at ``config.preview_offsets`` steps ahead = j 10 s / K for
    j = 1..K (the information an offline plan uses).

    ## Rewards

    Per robot and step, with weights ``config.reward`` (defaults in brackets)::

        r_i = - w_fov        [1.0]  * 1[|beta_ti| > beta_usable]
              - w_fov_excess [1.0]  * min((|beta_ti| - beta_usable)^+ / beta_usable, 10)
              - w_formation  [1.5]  * min(|p_i - slot_i| / d_0i, 10)
              - w_control    [0.01] * |a_i|^2          (a_i the normalised action)
              - w_collision  [10.0] * 1[collision_i]

    beta_usable = beta - asin(R / d_i) with a target of radius R (Section IV-F), else beta.
    Collision (Section IV-F): d_i < R_r + R_t or another robot closer than 2 R_r, with the default
    safety radii R_r = R_t = 0.5 m. Rewards are python floats; 0 is the best possible.

    ## Starting State

    Every robot on its slot's reference pose at t = 0 (the paper's assumption: position on the
    rigid formation, heading along its reference velocity, eq. 9-11), then perturbed by seeded
    Gaussian noise of std ``init_position_noise`` (m, each axis) and ``init_heading_noise`` (rad).
    A random target (``target='random'``) is drawn from the same seed.

    ## Episode End

    - Truncation: after ``horizon`` steps (default 2000 steps of dt = 0.1 s = the paper's 200 s).
    - Termination: a collision (robot-robot distance < 2 R_r or robot-target distance < R_r + R_t)
      when ``terminate_on_collision=True``.

    Both end the episode for every agent at once; the agents are then removed (``env.agents == []``)
    as PettingZoo asks, and ``reset`` must be called.

    ## Info

    Per agent, python scalars: ``bearing`` (rad), ``in_fov`` (bool), ``fov_margin`` (rad), ``d`` (m),
    ``theta`` (rad, achieved polar angle in the target frame), ``scale_error`` d_i - d_0i (m),
    ``angle_error`` wrap(theta_i - theta_0i) (rad), ``slot_distance`` (m), ``collision`` (bool),
    ``target_visible`` (bool: the robot's camera measured the target, the latency included),
    ``unseen_reason`` (int: 0 visible, 1 outside the FOV, 2 occluded, 3 beyond ``camera_range``; this
    step's detection, before any latency);
    with ``expert=...`` also ``expert_action`` (2,) float32: what that policy would command in the
    state just observed (for imitation learning).

    ## The target agent

    With ``target_agent=True`` (and an evasive ``target``: ``'evader'`` or ``'evader-gap'``) the env
    has one more agent, ``target``, after the robots: its action (2,) in [-1, 1] steers the target
    (speed and curvature, Assumption 1 enforced by construction), its observation is the robots
    relative to itself (``enclose_env.evader.target_observation_fields``), its reward minus the
    number of cameras that detect it this step. See docs/evader.md.

    ## Arguments

    ``EncloseParallelEnv(config=None, render_mode=None, expert=None, **overrides)``: ``config`` an
    :class:`~enclose_env.config.EnvConfig` or a dict of its fields; ``overrides`` any EnvConfig field
    (``n_robots=4, fov_half_angle=0.4, target='circle', ...``); ``render_mode`` ``None``,
    ``'rgb_array'`` (``render()`` returns (640, 640, 3) uint8) or ``'human'``; ``expert`` an object
    with ``predict`` (e.g. ``baselines.expert.make_expert('variable-angles')``) whose actions go into
    ``info['expert_action']``.

    ## Example

    >>> from enclose_env.envs.parallel_env import EncloseParallelEnv
    >>> env = EncloseParallelEnv(horizon=50)
    >>> obs, infos = env.reset(seed=0)
    >>> while env.agents:
    ...     actions = {a: env.action_space(a).sample() for a in env.agents}
    ...     obs, rewards, terminations, truncations, infos = env.step(actions)
    >>> env.close()
    """

    __doc__ = __doc__.replace("{OBS_TABLE}", "\n".join("    " + row for row in observation_table().split("\n")))

    metadata = {
        "name": "enclose_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,  # real time at the default dt = 0.1 s (instances set 1 / dt)
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        expert=None,
        **overrides: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r} is not one of {[None, *self.metadata['render_modes']]}")
        self.config = resolve_config(config, overrides)
        self.core = EncloseCore(self.config, batch_size=1)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.config.dt}
        self.render_mode = render_mode
        self.robot_agents = [f"robot_{i}" for i in range(self.config.n_robots)]
        #: with ``target_agent=True`` the agent that steers the evasive target (enclose_env.evader)
        self.target_agent = TARGET_AGENT if self.config.target_agent else None
        self.possible_agents = self.robot_agents + ([TARGET_AGENT] if self.target_agent else [])
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.robot_agents)}
        dim = self.core.obs_dim  # OBS_DIM + 2 preview_steps
        self.observation_spaces = {
            a: gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), np.float32) for a in self.robot_agents
        }
        if self.target_agent:
            self.observation_spaces[TARGET_AGENT] = gymnasium.spaces.Box(
                -OBS_CLIP, OBS_CLIP, (self.core.evader.obs_dim,), np.float32)
        self.action_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents}
        self.state_space = gymnasium.spaces.Box(
            -OBS_CLIP, OBS_CLIP, (self.config.n_robots * dim,), np.float32
        )
        self.expert = resolve_expert(expert)
        self._obs = np.zeros((1, self.config.n_robots, dim), dtype=np.float32)
        self._renderer = None
        if render_mode is not None:
            from enclose_env.viz.rendering import Renderer  # matplotlib itself loads at the first frame

            self._renderer = Renderer(self.core)

    # ------------------------------------------------------------------ spaces (cached: same object)
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Box(-OBS_CLIP, OBS_CLIP, (core.obs_dim,), float32); the same object on every call."""
        if agent not in self.observation_spaces:
            raise ValueError(f"agent = {agent!r} is not one of {self.possible_agents}")
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """Box(-1, 1, (2,), float32); the same object on every call."""
        if agent not in self.action_spaces:
            raise ValueError(f"agent = {agent!r} is not one of {self.possible_agents}")
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; ``seed`` (int) makes it reproducible bit for bit. ``options`` is unused
        (accepted for the API). Returns (observations, infos) keyed by agent."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed = {seed!r} must be None or an integer in [0, inf)")
        obs, info = self.core.reset(seeds=None if seed is None else [int(seed)])
        self._obs = obs
        self.agents = list(self.possible_agents)
        self._live = frozenset(self.agents)  # step's quick check that the actions name every live agent
        if self.expert is not None and callable(getattr(self.expert, "reset", None)):
            self.expert.reset(self.core)
        if self._renderer is not None:
            self._renderer.reset()
        infos = self._infos(info, obs)
        if self.render_mode == "human":
            self.render()
        return self._obs_dict(obs), infos

    def step(self, actions: Mapping[str, Any]):
        """Step every live agent at once. ``actions`` must hold one (2,) action per live agent."""
        if not self.agents:
            raise RuntimeError("the episode is over (env.agents is empty); call reset() before step()")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict agent -> (2,) array, got {type(actions).__name__}")
        agents = self.agents  # every agent is live until the team's episode ends
        if actions.keys() != self._live and (len(actions) != len(agents) or any(ag not in actions for ag in agents)):
            unknown = sorted(set(actions) - set(agents))
            if unknown:
                raise ValueError(f"actions for unknown or finished agent(s) {unknown}; live agents: {agents}")
            missing = [ag for ag in agents if ag not in actions]
            raise ValueError(f"actions lack the live agent(s) {missing}; every live agent must act")
        a = self._action_array([actions[ag] for ag in agents])  # (N [+ 1], 2) in agent order, the target last
        ta = a[None, -1] if self.target_agent else None
        obs, rewards, terminated, truncated, info = self.core.step(a[None, : self.core.N], ta)
        self._obs = obs
        if self._renderer is not None:
            self._renderer.record()
        rew = dict(zip(self.robot_agents, rewards[0].tolist()))
        if self.target_agent:
            rew[TARGET_AGENT] = float(self.core.evader.reward[0])
        done_t, done_tr = bool(terminated[0]), bool(truncated[0])
        term = dict.fromkeys(agents, done_t)
        trunc = dict.fromkeys(agents, done_tr)
        infos = self._infos(info, obs)
        obs_d = self._obs_dict(obs)
        if done_t or done_tr:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs_d, rew, term, trunc, infos

    def _action_array(self, rows: list) -> np.ndarray:
        """The agents' actions as one (rows, 2) float64 array, or a one-line ValueError naming the
        agent whose action is not a (2,) array of real numbers. One numpy call when every row is
        numeric of shape (2,) (what a policy gives: a fifth of the per-row checks' cost at N = 5);
        anything else takes the per-row checks, which name the culprit."""
        try:
            a = np.array(rows)
        except (ValueError, TypeError):
            a = None
        if a is not None and a.dtype.kind in "fiub" and a.shape == (len(rows), 2):
            return a.astype(float, copy=False)
        checked = []
        for ag, row in zip(self.agents, rows):
            row = real_array(row, f"actions[{ag!r}]")  # strings, None, complex: one-line ValueError
            if row.shape != (2,):
                raise ValueError(f"actions[{ag!r}] must have shape (2,), got {row.shape}")
            checked.append(row)
        return np.stack(checked)

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        out = dict(zip(self.agents, obs[0]))  # row views of a fresh array
        if self.target_agent and self.agents:
            out[TARGET_AGENT] = self.core.evader.obs[0].copy()
        return out

    def _infos(self, info: Mapping[str, np.ndarray], obs: np.ndarray) -> dict[str, dict[str, Any]]:
        # python floats / bools / ints for every robot at once, from the kernel's blocks (4 tolist calls)
        cols = self.core.info_lists(0) if info is self.core.last_info else [info[k].tolist()[0] for k in INFO_FIELDS]
        out = _agent_infos(self.agents, cols)
        if self.target_agent and self.agents:
            tgt = self.core.target_state()[0]
            out[TARGET_AGENT] = {"detected_by": int(-self.core.evader.reward[0]), "x": float(tgt[0]),
                                 "y": float(tgt[1]), "phi": float(tgt[2]), "v": float(tgt[3]), "omega": float(tgt[4])}
        if self.expert is not None:
            expert, _ = self.expert.predict(obs.reshape(self.core.N, -1), deterministic=True)
            expert = np.asarray(expert, dtype=np.float32).reshape(self.core.N, 2)
            for i, ag in enumerate(self.agents[: self.core.N]):
                out[ag]["expert_action"] = expert[i].copy()
        return out

    def state(self) -> np.ndarray:
        """Global state for centralised critics: every robot's observation, concatenated
        (N * core.obs_dim,) float32, robot-major; within ``state_space``."""
        return self._obs[0].reshape(-1).copy()

    def render(self):
        """``rgb_array``: the frame (H, W, 3) uint8; ``human``: draw in a window (headless: off screen);
        no render mode: warn and return None (Gymnasium's convention)."""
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


def parallel_env(**kwargs: Any) -> EncloseParallelEnv:
    """The parallel env (PettingZoo's module-level constructor convention)."""
    return EncloseParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC face: ``pettingzoo.utils.parallel_to_aec`` of :func:`parallel_env`."""
    from pettingzoo.utils import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))
