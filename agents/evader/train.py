"""Learning an evasive target: PPO on the target agent, against robots that run a fixed policy.

:class:`TargetVecEnv` is an SB3 ``VecEnv`` over :class:`~enclose_env.core.EncloseCore` with an
evasive target (``EnvConfig.target`` = ``evader`` or ``evader-gap``): slot b is env b's target, the
learner; its observation is ``core.evader.obs`` (the robots relative to the target, see
docs/evader.md), its reward ``core.evader.reward`` (minus the cameras that detect it), its action
(2,) in [-1, 1] the target's command (Assumption 1 enforced by the core). The robots of every env are
driven by one fixed policy with ``reset(core, env_mask)`` and ``predict`` (an online expert, e.g.
``baselines.expert.make_expert("constant-scale")``), started on its plan's poses. The step is array
code over the B envs: one ``predict`` of the robots' policy and one core step per vector step.

Training (:func:`train_evader`) warm-starts from the target's own scripted law: the law's actions
on the states it visits are cloned into the PPO policy (:func:`agents.sb3.imitation.bc_train`), and PPO
then fine-tunes on the target's reward. From scratch, PPO's early, uncorrelated actions are smoothed
away by the target's response time, no camera loses the target, the reward stays at -N and nothing
is learned (measured: 200 k steps from scratch gave a target every expert kept in view 100 % of the
time). The robots do not learn here: the
target is trained as a best response to the expert, and no alternating rounds are run (the robots'
side is an analytic planner, which does not adapt to the target).
SB3 conventions as in :mod:`enclose_env.envs.vec_env`: ``seed(s)`` gives env b the seed s + b at the next
reset, auto-reset with ``terminal_observation`` and ``TimeLimit.truncated``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from enclose_env.config import EnvConfig
from enclose_env.core import OBS_CLIP, EncloseCore

#: PPO settings of the short evader training (small: minutes of CPU); a low learning rate, since it
#: fine-tunes a policy cloned from the scripted law
PPO_DEFAULTS: dict[str, Any] = {
    "n_steps": 256, "batch_size": 512, "n_epochs": 5, "learning_rate": 1e-4, "gamma": 0.99, "gae_lambda": 0.95,
    "ent_coef": 0.0, "clip_range": 0.2, "policy_kwargs": {"net_arch": [128, 128]},
}
#: the warm start: steps of the scripted law recorded per env, epochs of behaviour cloning, and the
#: log standard deviation PPO's Gaussian starts from after cloning
WARM_START: dict[str, Any] = {"steps": 2000, "epochs": 40, "log_std": -1.5}


def start_on_plan_envs(core: EncloseCore, policy: Any, env_mask: np.ndarray) -> None:
    """Move the robots of the envs in ``env_mask`` onto ``policy``'s plan poses at t = 0 plus the
    seeded start perturbation the reset drew (as ``enclose simulate --start-on-plan`` does), when the
    policy has plans; otherwise they stay where the reset put them. Call right after the reset."""
    from enclose_env.rollout import reset_perturbation

    plans = getattr(policy, "plans", None)
    if not plans:
        return
    poses = core.robots.copy()
    shift = reset_perturbation(core)
    for b in np.flatnonzero(env_mask):
        poses[b] = plans[b].references(core.target_motion(int(b)), np.array([0.0])).pose[0] + shift[b]
    core.set_poses(poses, env_mask=env_mask)


class TargetVecEnv(VecEnv):
    """B envs whose targets learn while their robots run ``robots`` (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - SB3's VecEnv convention

    def __init__(self, config: EnvConfig, n_envs: int, robots: Any):
        self.core = EncloseCore(config, int(n_envs))
        if self.core.evader is None:
            raise ValueError(f"target = {config.target!r} is not an evasive target; use 'evader' or 'evader-gap'")
        self.robots = robots
        self.render_mode = None
        obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.core.evader.obs_dim,), dtype=np.float32)
        super().__init__(self.core.B, obs_space, spaces.Box(-1.0, 1.0, (2,), dtype=np.float32))
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self._robot_obs: np.ndarray | None = None
        self.env_time = 0.0

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % np.iinfo(np.uint32).max)
        self._pending_seed = int(seed)
        return [int(seed) + b for b in range(self.num_envs)]

    def _restart(self, mask: np.ndarray | None) -> None:
        core = self.core
        full = np.ones(core.B, dtype=bool) if mask is None else mask
        obs, _ = core.reset(seeds=self._pending_seed if mask is None else None, env_mask=mask)
        self.robots.reset(core, mask)
        start_on_plan_envs(core, self.robots, full)
        self._robot_obs = core._observe(mask_reset=full)[0] if getattr(self.robots, "plans", None) else obs

    def reset(self):
        t0 = time.perf_counter()
        self._restart(None)
        self._pending_seed = None
        self._reset_seeds()
        self._reset_options()
        self.env_time += time.perf_counter() - t0
        return self.core.evader.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        arr = np.asarray(actions, dtype=np.float64)
        if arr.shape != (self.num_envs, 2):
            raise ValueError(f"actions have shape {arr.shape}; expected ({self.num_envs}, 2)")
        self._actions = arr

    def step_wait(self):
        t0 = time.perf_counter()
        core = self.core
        ra, _ = self.robots.predict(self._robot_obs.reshape(core.B * core.N, -1), deterministic=True)
        robot_obs, _, term, trunc, _ = core.step(np.asarray(ra, dtype=np.float64).reshape(core.B, core.N, 2), self._actions)
        self._robot_obs = robot_obs
        obs = core.evader.obs.copy()
        rew = core.evader.reward.astype(np.float32)
        done = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            for b in np.flatnonzero(done).tolist():
                infos[b] = {"terminal_observation": obs[b].copy(), "TimeLimit.truncated": bool(trunc[b] and not term[b])}
            self._restart(done)
            obs[done] = core.evader.obs[done]
        self.env_time += time.perf_counter() - t0
        return obs, rew, done, infos

    # ------------------------------------------------------------------ SB3 plumbing
    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))


def scripted_demonstrations(env: TargetVecEnv, steps: int):
    """The scripted law's actions on the states it visits: ``steps`` vector steps of every env from a
    reset (:class:`agents.sb3.imitation.Demonstrations`, no returns)."""
    from agents.sb3.imitation import Demonstrations

    obs = env.reset()
    seen, acts = [], []
    for _ in range(steps):
        a = env.core.evader.scripted(env.core)
        seen.append(obs)
        acts.append(a.astype(np.float32))
        env.step_async(a)
        obs, *_ = env.step_wait()
    n = steps * env.num_envs
    return Demonstrations(np.concatenate(seen), np.concatenate(acts), np.full(n, np.nan))


def train_evader(
    config: EnvConfig,
    robots: Any,
    out: str | Path,
    *,
    timesteps: int = 200_000,
    n_envs: int = 16,
    seed: int = 0,
    progress: bool | None = None,
    ppo: dict[str, Any] | None = None,
    warm_start: bool = True,
    warm_start_steps: int = WARM_START["steps"],
) -> dict[str, Any]:
    """Train the target agent with PPO against ``robots`` for ``timesteps`` target steps; write
    ``out/evader.safetensors`` (our pickle-free format, ``"agent": "target"``) and
    ``out/evader_training.json`` (the learning curve: mean reward per step of each rollout, the warm
    start, and the wall and env times). ``warm_start``: clone the scripted law first (see the module
    docstring), from ``warm_start_steps`` steps of each env. Returns that record."""
    import json

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from enclose_env.util.atomic import write_text_atomic
    from enclose_env.evader import target_observation_fields

    from agents.sb3.callbacks import TqdmCallback
    from agents.sb3.imitation import bc_train
    from agents.models.format import save_policy, target_observation_layout
    from agents.sb3.train import quiet_logger

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = TargetVecEnv(config, n_envs, robots)
    kw = {**PPO_DEFAULTS, **(ppo or {})}
    model = PPO("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **kw)
    model.set_logger(quiet_logger())  # the curve goes to evader_training.json; no SB3-* folder in the temp dir
    t0 = time.perf_counter()
    bc = None
    if warm_start:
        env.seed(seed)
        demos = scripted_demonstrations(env, int(warm_start_steps))
        res = bc_train(model.policy, demos, epochs=WARM_START["epochs"], log_std=WARM_START["log_std"],
                       value_pretrain=False, seed=seed)
        bc = {"samples": len(demos), "epochs": WARM_START["epochs"], "final_loss": float(res.train_loss[-1])}
    curve: list[tuple[int, float]] = []

    class Curve(BaseCallback):
        """The env's own rewards, averaged per rollout (the buffer's are bootstrapped at time limits)."""

        total, count = 0.0, 0

        def _on_rollout_end(self) -> None:
            curve.append((int(self.model.num_timesteps), self.total / max(self.count, 1)))
            self.total, self.count = 0.0, 0

        def _on_step(self) -> bool:
            r = np.asarray(self.locals["rewards"])
            self.total += float(r.sum())
            self.count += r.size
            return True

    model.learn(int(timesteps), callback=[Curve(), TqdmCallback(int(timesteps), disable=progress is False)])
    wall = time.perf_counter() - t0
    layout = target_observation_layout(env.observation_space.shape[0])
    assert layout["fields"] == list(target_observation_fields(config.n_robots))
    path = save_policy(model, out / "evader.safetensors", include_optimizer=False,
                       extra={"agent": "target", "observation": layout})
    record = {
        "timesteps": int(model.num_timesteps), "n_envs": int(n_envs), "seed": int(seed), "ppo": kw,
        "robots": getattr(robots, "strategy", type(robots).__name__), "target": config.target,
        "horizon": config.horizon,
        "wall_s": wall, "env_s": env.env_time, "curve": curve, "model": path.name, "warm_start": bc,
    }
    write_text_atomic(out / "evader_training.json", json.dumps(record, indent=1))
    return record
