"""The one rollout loop: any ``predict()`` policy on an :class:`~enclose_env.core.EncloseCore`.

Every episode the project runs (``enclose simulate``, the experts' closed-loop runs, the evaluation of
trained agents, Fig. 3) goes through :func:`rollout`, so metrics, episode files and figures all see the
same samples. The loop:

1. ``core.reset(seeds=seeds)``, then ``policy.reset(core, None)`` when the policy has a ``reset``;
2. ``start(core, policy)`` when given: a hook that may move the robots (e.g. onto the policy's own plan
   at t = 0) and returns the fresh ``(observations, info)``, or None to keep the reset's;
3. up to ``steps`` times (default: the horizon): ``policy.predict`` on the (B * N, OBS_DIM)
   observations, ``core.step``, record. An env that ends (terminated or truncated) while others still
   run is reset (its generator continues), ``policy.reset(core, env_mask)`` is called for it, and its
   later samples are recorded as not ``valid`` (:func:`reset_finished`, the auto-reset that the
   vectorised envs use too: the other envs keep the observation of their step). The loop stops when
   every env has ended once.

Recording is :class:`~enclose_env.metrics.EpisodeRecorder` (sample 0 is the state after reset, sample
k the state after step k), plus the target's state and the rewards.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enclose_env.util import budget
from enclose_env.core import EncloseCore
from enclose_env.metrics import EpisodeRecorder, summarize
from enclose_env.safety import SafetyFilteredPolicy

#: ``start(core, policy) -> (observations, info) | None``, called after the reset
StartHook = Callable[[EncloseCore, Any], "tuple[np.ndarray, dict[str, np.ndarray]] | None"]
#: ``callback(k, core, info, done)`` after step k (1-based) was recorded; ``done`` (B,) bool
StepCallback = Callable[[int, EncloseCore, dict[str, np.ndarray], np.ndarray], None]


@dataclass
class Rollout:
    """What :func:`rollout` recorded, with a leading time axis of T + 1 samples (T steps).

    ``arrays``: every ``core.INFO_KEYS`` entry (T + 1, B, N), ``valid`` (T + 1, B), ``poses``
    (T + 1, B, N, 3) robot x, y, phi, ``actions`` (T, B, N, 2) normalised and clipped as executed,
    ``action_valid`` (T, B), with a :class:`~enclose_env.safety.SafetyFilteredPolicy` also
    ``filter_active`` and ``filter_infeasible`` (T, B, N) bool, ``target`` (T + 1, B, 7) in ``core.TABLE_COLUMNS`` order, ``reward``
    (T, B, N) and ``times`` (T + 1,) s. ``returns`` (B,): the sum over steps of the robots' mean
    reward. ``wall_time_s``: time spent in ``predict`` and ``step`` only (recording and callbacks
    excluded).
    """

    core: EncloseCore
    arrays: dict[str, np.ndarray]
    returns: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    wall_time_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return int(self.arrays["actions"].shape[0])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    def summarize(self) -> list[dict[str, Any]]:
        """:func:`enclose_env.metrics.summarize` per env (time in FOV, formation errors, commands)."""
        core = self.core
        return summarize(self.arrays, dt=core.dt, radii=core.radii, speed_scale=core.speed_scale, theta0=core.theta0)


def reset_perturbation(core: EncloseCore) -> np.ndarray:
    """The seeded start perturbation (B, N, 3) of the current poses from the rigid formation's
    reference poses at t = 0 (what ``core.reset`` drew with ``init_position_noise`` and
    ``init_heading_noise``; heading part wrapped). Call right after the reset."""
    return core.start_perturbation.copy()  # computed once, by the reset that drew it


def reset_finished(core: EncloseCore, done: np.ndarray, obs: np.ndarray, info: dict[str, np.ndarray] | None = None,
                   policy: Any = None) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """Auto-reset: reset the envs of ``done`` (B,) bool (those that terminated or truncated this step)
    and return the batch's ``(observations, info)`` for the next step: the finished envs' rows from
    their reset, every other env's rows as the step gave them (``obs`` (B, N, D) and ``info`` are not
    modified; copies come back). ``policy.reset(core, done)`` follows when ``policy`` has a ``reset``.
    Nothing happens, and the inputs come back as they are, when no env is done."""
    done = np.asarray(done, dtype=bool)
    if not done.any():
        return obs, info
    reset_obs, reset_info = core.reset(env_mask=done)
    out = obs.copy()
    out[done] = reset_obs[done]
    merged = None
    if info is not None:
        merged = {k: np.where(done.reshape((-1,) + (1,) * (np.ndim(v) - 1)), reset_info[k], v) for k, v in info.items()}
    if policy is not None and callable(getattr(policy, "reset", None)):
        policy.reset(core, done)
    return out, merged


def _bar(progress: bool | None, total: int, desc: str):
    from enclose_env.util.progress import progress_bar

    return progress_bar(total, desc, "step", enabled=progress)


def rollout(
    core: EncloseCore,
    policy: Any,
    seeds: Sequence[int | None] | int | None = None,
    *,
    steps: int | None = None,
    start: StartHook | None = None,
    callback: StepCallback | None = None,
    progress: bool | None = False,
    desc: str = "rollout",
    target_policy: Any = None,
) -> Rollout:
    """Run ``policy`` on every env of ``core`` (see the module docstring for the loop).

    ``seeds`` goes to ``core.reset`` (an int gives env b the seed + b). ``progress``: progress over
    the steps (:func:`enclose_env.util.progress.progress_bar`; None: only on a terminal). ``target_policy``: with an evasive target, a ``predict()``
    policy on the target's observations (B, ``core.evader.obs_dim``) whose actions (B, 2) steer it
    (None: the target's scripted law)."""
    if target_policy is not None and core.evader is None:
        raise ValueError(f"target_policy needs an evasive target; target = {core.cfg.target!r} follows its path")
    n_max = core.horizon if steps is None else int(steps)
    if n_max < 0:
        raise ValueError(f"steps = {steps!r} is outside the allowed range [0, inf)")
    B, N = core.B, core.N
    obs, info = core.reset(seeds=seeds)
    has_reset = callable(getattr(policy, "reset", None))
    if has_reset:
        policy.reset(core, None)
    if start is not None:
        fresh = start(core, policy)
        if fresh is not None:
            obs, info = fresh
    rec = EpisodeRecorder(B, N, core.dt)
    rec.record_reset(info, core.robots)
    targets = [core.target_state().copy()]
    rewards: list[np.ndarray] = []
    ret = np.zeros(B)
    active = np.ones(B, dtype=bool)
    terminated = np.zeros(B, dtype=bool)
    truncated = np.zeros(B, dtype=bool)
    wall = 0.0
    filtered = isinstance(policy, SafetyFilteredPolicy)  # record the filter's flags per step
    flags: list[np.ndarray] = []
    with _bar(progress, n_max, desc) as bar:
        for k in range(1, n_max + 1):
            t0 = time.perf_counter()
            act, _ = policy.predict(obs.reshape(B * N, -1), deterministic=True)
            a = np.asarray(act, dtype=np.float64).reshape(B, N, 2)
            ta = None
            if target_policy is not None:
                ta = np.asarray(target_policy.predict(core.evader.obs, deterministic=True)[0], dtype=np.float64)
            obs, rew, term, trunc, info = core.step(a, ta)
            wall += time.perf_counter() - t0
            rec.record_step(a, info, core.robots, active=active)
            if filtered:
                flags.append(np.stack([policy.last.active.reshape(B, N), policy.last.infeasible.reshape(B, N)]))
            targets.append(core.target_state().copy())
            rewards.append(rew.copy())
            ret += np.where(active, rew.mean(axis=1), 0.0)
            ended = active & (term | trunc)
            terminated |= ended & term
            truncated |= ended & trunc & ~term
            active = active & ~ended
            if callback is not None:
                callback(k, core, info, ~active)
            bar.update(1)
            if not active.any():
                break
            # envs that ended now, for the first time or again after a restart: the rest of the
            # batch runs on, so restart them, unrecorded
            obs, info = reset_finished(core, term | trunc, obs, info, policy if has_reset else None)
    arrays = rec.arrays()
    arrays["target"] = np.stack(targets)
    arrays["reward"] = np.stack(rewards) if rewards else np.zeros((0, B, N))
    if filtered:
        fl = np.stack(flags) if flags else np.zeros((0, 2, B, N), dtype=bool)
        arrays["filter_active"], arrays["filter_infeasible"] = fl[:, 0], fl[:, 1]
    return Rollout(core, arrays, ret, terminated, truncated, wall)


def run_episode(
    cfg,
    policy: Any,
    seed: int,
    *,
    start: StartHook | None = None,
    video: str | None = None,
    video_fps: float = 20.0,
    video_speed: float = 10.0,
    progress: bool | None = None,
    target_policy: Any = None,
) -> tuple[dict[str, Any], Rollout]:
    """One episode of ``policy`` on a B = 1 core for ``cfg`` (an EnvConfig) with ``seed``, optionally
    rendered to ``video`` (.mp4 or .gif; ``video_speed`` simulated seconds per video second);
    ``target_policy`` steers an evasive target (:func:`rollout`).

    Returns the metrics dict of :func:`~enclose_env.metrics.summarize` plus ``wall_time_s`` (the loop,
    policy included, rendering excluded), ``steps_per_s``, ``terminated`` and ``video`` (the path
    written, or None), and the :class:`Rollout` itself (for :func:`enclose_env.io.episode.save_episode`)."""
    budget.check_rollout(cfg, 1)  # the core and every step's records, before allocating them
    core = EncloseCore(cfg, batch_size=1, budget_checked=True)
    renderer, frames, callback = None, [], None
    render_time = [0.0]
    if video is not None:
        from enclose_env.viz.rendering import Renderer

        every = max(1, int(round(video_speed / (video_fps * core.dt))))  # steps per video frame

        def callback(k, core_, info, done):
            t1 = time.perf_counter()
            renderer.record()
            if k % every == 0 or done[0]:
                frames.append(renderer.rgb_array())
            render_time[0] += time.perf_counter() - t1

        def start_and_render(core_, pol):
            fresh = start(core_, pol) if start is not None else None
            renderer.reset()  # after the start hook: the first frame shows where the robots begin
            frames.append(renderer.rgb_array())
            return fresh

        renderer = Renderer(core)
    res = rollout(core, policy, [seed], start=start_and_render if renderer is not None else start,
                  callback=callback, progress=progress, desc="simulate", target_policy=target_policy)
    summary = res.summarize()[0]
    summary["wall_time_s"] = res.wall_time_s
    summary["steps_per_s"] = summary["n_steps"] / res.wall_time_s if res.wall_time_s > 0 else 0.0
    summary["terminated"] = bool(res.terminated[0])
    summary["video"] = None
    if renderer is not None:
        from enclose_env.viz.rendering import write_video

        written = write_video(frames, video, fps=video_fps)
        summary["video"] = str(written)
        summary["video_frames"] = len(frames)
        summary["render_time_s"] = render_time[0]
        renderer.close()
    return summary, res
