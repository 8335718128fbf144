"""Episode metrics from recorded per-step arrays (pure, batched, policy-agnostic).

An episode of a batch of B envs x N robots is recorded as time series with a leading time axis:
sample k = 0 is the state right after reset and sample k >= 1 the state after the k-th step
(t_k = k dt), so a 2000-step episode has 2001 samples of every ``info`` array and 2000 actions.
Time-in-FOV counts every sample, the reset one included (the paper's Fig. 4 plots beta_ti from t = 0).

:class:`EpisodeRecorder` accumulates what :meth:`enclose_env.core.EncloseCore.step` returns;
:func:`summarize` turns the arrays into one JSON-able dict per env. Any policy can be evaluated this way
(the ``enclose simulate`` command and the evaluation of trained agents both use it).

Definitions (per robot i, over the valid samples of one env):

- ``time_in_fov``: percentage of samples with |beta_ti| <= usable half-angle (paper eq. 14 satisfied);
- ``min_fov_margin_deg``: min over samples of (beta_usable - |beta_ti|), degrees (< 0: violated);
- ``scale_error``: |d_i - d_0i| (m) and relative ``/ d_0i``; ``angle_error``: |wrap(theta_i - theta_0i)|
  (deg), the achieved polar coordinates in the target frame against the desired ones (eq. 3-6);
- ``control_effort``: mean over steps of |a|^2 with a the *normalised* command in [-1, 1]^2
  (the quantity the reward's control term penalises);
- ``smoothness``: mean over consecutive commands of |a_k - a_{k-1}| / dt (normalised units per s;
  the first command is compared with nothing, so T commands give T - 1 differences);
- ``peak_v`` (m/s) and ``peak_omega_deg`` (deg/s): max |commanded velocity| after clipping and scaling
  to the robot's limits (what the unicycle of eq. 2 executed);
- ``collision_steps``: samples in collision (robot) or with any robot in collision (env);
  ``collision_events``: number of collision onsets (rising edges of the flag);
- with a safety-filtered policy (:mod:`enclose_env.safety`): ``filter_active_percent``, the share of
  robot-steps whose action the filter changed, and ``filter_infeasible_steps``, the steps at which
  some robot had no action that keeps its target.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from enclose_env.core import INFO_KEYS  # the info keys the recorder keeps (every one (B, N) per sample)


class EpisodeRecorder:
    """Accumulate one episode of a batch: info arrays (B, N), actions (B, N, 2) and robot poses (B, N, 3).

    Call :meth:`record_reset` once with the reset info (and poses), then :meth:`record_step` after
    every step. ``active`` (B,) marks the envs whose sample is part of their episode (an env whose
    episode ended earlier in a batch passes False); by default every env is active. :meth:`arrays`
    stacks everything along a leading time axis.
    """

    def __init__(self, batch_size: int, n_robots: int, dt: float):
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        if isinstance(n_robots, bool) or not isinstance(n_robots, (int, np.integer)) or n_robots < 1:
            raise ValueError(f"n_robots must be an integer >= 1, got {n_robots!r}")
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} is outside the allowed range (0, inf)")
        self.B, self.N, self.dt = int(batch_size), int(n_robots), float(dt)
        self._info: dict[str, list[np.ndarray]] = {k: [] for k in INFO_KEYS}
        self._poses: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._valid: list[np.ndarray] = []
        self._action_valid: list[np.ndarray] = []

    def _check(self, name: str, arr: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(arr)
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
        return arr

    def _append_info(self, info: Mapping[str, Any], poses, active) -> None:
        for k in INFO_KEYS:
            if k not in info:
                raise ValueError(f"info lacks the key {k!r}; expected keys {list(INFO_KEYS)}")
            self._info[k].append(self._check(f"info[{k!r}]", info[k], (self.B, self.N)).copy())
        if poses is not None:
            self._poses.append(self._check("poses", poses, (self.B, self.N, 3)).astype(float).copy())
        act = np.ones(self.B, dtype=bool) if active is None else self._check("active", active, (self.B,))
        self._valid.append(act.astype(bool).copy())

    def record_reset(self, info: Mapping[str, Any], poses=None, active=None) -> None:
        """The sample at t = 0 (info from ``core.reset``; ``poses`` = ``core.robots``)."""
        if self._valid:
            raise RuntimeError("record_reset must be the first call of an episode; make a new recorder")
        self._append_info(info, poses, active)

    def record_step(self, actions, info: Mapping[str, Any], poses=None, active=None) -> None:
        """One step: the normalised ``actions`` (B, N, 2) sent and the ``info`` that came back."""
        if not self._valid:
            raise RuntimeError("call record_reset before record_step")
        a = self._check("actions", np.asarray(actions, dtype=float), (self.B, self.N, 2))
        self._actions.append(np.clip(a, -1.0, 1.0))  # the core clips; record what was executed
        self._append_info(info, poses, active)
        self._action_valid.append(self._valid[-1].copy())

    @property
    def n_samples(self) -> int:
        return len(self._valid)

    def arrays(self) -> dict[str, np.ndarray]:
        """Stacked arrays: every info key (T, B, N), ``valid`` (T, B), ``actions`` (T - 1, B, N, 2),
        ``action_valid`` (T - 1, B), ``poses`` (T, B, N, 3) when recorded, ``times`` (T,)."""
        if not self._valid:
            raise RuntimeError("nothing recorded yet")
        out = {k: np.stack(v) for k, v in self._info.items()}
        out["valid"] = np.stack(self._valid)
        if self._actions:
            out["actions"] = np.stack(self._actions)
            out["action_valid"] = np.stack(self._action_valid)
        else:
            out["actions"] = np.zeros((0, self.B, self.N, 2))
            out["action_valid"] = np.zeros((0, self.B), dtype=bool)
        if self._poses and len(self._poses) == len(self._valid):
            out["poses"] = np.stack(self._poses)
        out["times"] = self.dt * np.arange(len(self._valid))
        return out

    def summarize(self, radii, speed_scale, **kwargs) -> list[dict[str, Any]]:
        """:func:`summarize` on what was recorded."""
        return summarize(self.arrays(), dt=self.dt, radii=radii, speed_scale=speed_scale, **kwargs)


def violation_intervals(in_fov: np.ndarray, times: np.ndarray, valid: np.ndarray | None = None) -> list[tuple[float, float]]:
    """Maximal time intervals [t_start, t_end] of consecutive samples with the target outside the FOV.

    ``in_fov`` (T,) bool, ``times`` (T,); invalid samples count as in-FOV (they are not part of the
    episode). Returns a list of (first violating sample time, last violating sample time).
    """
    bad = ~np.asarray(in_fov, dtype=bool)
    if valid is not None:
        bad &= np.asarray(valid, dtype=bool)
    if not bad.any():
        return []
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    t = np.asarray(times, dtype=float)
    return [(float(t[s]), float(t[e])) for s, e in zip(starts, ends)]


def format_intervals(intervals: Sequence[tuple[float, float]], digits: int = 1) -> str:
    """Compact text: ``38.2-61.9, 139.1-160.8`` (seconds), ``-`` when there is none."""
    if not intervals:
        return "-"
    return ", ".join(f"{a:.{digits}f}-{b:.{digits}f}" for a, b in intervals)


def _masked(x: np.ndarray, m: np.ndarray, fn, empty: float = 0.0) -> np.ndarray:
    """fn over axis 0 of x (T, N) where m (T,) is True; ``empty`` when no sample is valid."""
    if not m.any():
        return np.full(x.shape[1:], empty, dtype=float)
    return fn(x[m], axis=0).astype(float)


class NonFiniteError(ValueError):
    """An episode's records hold NaN or inf: its metrics are refused rather than printed as finite numbers."""


def _finite(v: float, name: str = "a metric") -> float:
    # outputs never carry NaN/inf (JSON, tables) and never hide one behind a finite number
    x = float(v)
    if not math.isfinite(x):
        raise NonFiniteError(f"{name} is {x!r}: the episode's records are not finite")
    return x


def check_finite_records(arrays: Mapping[str, np.ndarray], valid: np.ndarray | None = None,
                         keys: Sequence[str] = ("fov_margin", "scale_error", "angle_error", "actions", "times")) -> None:
    """NonFiniteError (a ValueError: exit 2 at the CLI) naming the record, the first sample (step,
    env, robot) and its value when any recorded value of ``keys`` (at a valid sample) is NaN or inf."""
    for key in keys:
        if key not in arrays:
            continue
        x = np.asarray(arrays[key], dtype=float)
        bad = ~np.isfinite(x)
        if valid is not None and key != "times" and x.ndim >= 2 and x.shape[:2] == valid.shape:
            bad &= valid.reshape(valid.shape + (1,) * (x.ndim - 2))
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise NonFiniteError(
                f"the episode's {key} at index {idx} (step, env, robot) is {float(x[idx])!r}: the run left the "
                "finite range, so no summary of it is given; use smaller speeds, noise or steps"
            )


def summarize(
    arrays: Mapping[str, np.ndarray],
    *,
    dt: float,
    radii,
    speed_scale,
    theta0=None,
) -> list[dict[str, Any]]:
    """Episode metrics, one dict per env (see the module docstring for every definition).

    ``arrays``: at least ``in_fov``, ``fov_margin``, ``scale_error``, ``angle_error``, ``collision``
    (T, B, N) and ``actions`` (T - 1, B, N, 2) normalised; optional ``valid`` (T, B) and
    ``action_valid`` (T - 1, B) masks, ``times`` (T,). ``radii`` d_0i (N,), ``speed_scale``
    (max_speed, max_turn_rate), or (N, 2) per robot; ``theta0`` (N,) rad is echoed in degrees when given.
    Per-robot entries are lists of N floats; overall entries are floats; everything is JSON-able.
    """
    if not (math.isfinite(float(dt)) and dt > 0):
        raise ValueError(f"dt = {dt!r} is outside the allowed range (0, inf)")
    in_fov = np.asarray(arrays["in_fov"], dtype=bool)
    if in_fov.ndim != 3:
        raise ValueError(f"arrays['in_fov'] must be (T, B, N), got shape {in_fov.shape}")
    T, B, N = in_fov.shape
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (N,))
    scale = np.asarray(speed_scale, dtype=float)
    if scale.shape not in ((2,), (N, 2)):
        raise ValueError(f"speed_scale must be (max_speed, max_turn_rate) or one such row per robot (N, 2), "
                         f"got shape {scale.shape}")
    margin = np.asarray(arrays["fov_margin"], dtype=float)
    serr = np.abs(np.asarray(arrays["scale_error"], dtype=float))
    aerr = np.abs(np.asarray(arrays["angle_error"], dtype=float))
    coll = np.asarray(arrays["collision"], dtype=bool)
    valid = np.asarray(arrays.get("valid", np.ones((T, B), dtype=bool)), dtype=bool)
    actions = np.asarray(arrays.get("actions", np.zeros((0, B, N, 2))), dtype=float)
    if actions.ndim != 4 or actions.shape[1:] != (B, N, 2):
        raise ValueError(f"arrays['actions'] must be (T - 1, {B}, {N}, 2), got shape {actions.shape}")
    avalid = np.asarray(arrays.get("action_valid", np.ones(actions.shape[:2], dtype=bool)), dtype=bool)
    times = np.asarray(arrays.get("times", dt * np.arange(T)), dtype=float)
    check_finite_records({"fov_margin": margin, "scale_error": serr, "angle_error": aerr, "times": times,
                          "actions": actions}, valid)
    a = np.clip(actions, -1.0, 1.0)
    vel = np.abs(a) * scale  # (S, B, N, 2) executed |v|, |omega|
    effort = np.sum(a * a, axis=-1)  # (S, B, N)
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=-1) / dt if a.shape[0] > 1 else np.zeros((0, B, N))
    out = []
    for b in range(B):
        m = valid[:, b]
        am = avalid[:, b]
        jm = am[1:] & am[:-1] if am.size > 1 else np.zeros(0, dtype=bool)
        tif = _masked(in_fov[:, b].astype(float), m, np.mean, 1.0) * 100.0
        all_in = float(np.mean(in_fov[m, b].all(axis=1))) * 100.0 if m.any() else 100.0
        minm = np.degrees(_masked(margin[:, b], m, np.min))
        s_mean, s_max = _masked(serr[:, b], m, np.mean), _masked(serr[:, b], m, np.max)
        a_mean, a_max = np.degrees(_masked(aerr[:, b], m, np.mean)), np.degrees(_masked(aerr[:, b], m, np.max))
        eff = _masked(effort[:, b], am, np.mean)
        smooth = _masked(jerk[:, b], jm, np.mean)
        pv = _masked(vel[:, b, :, 0], am, np.max)
        pw = np.degrees(_masked(vel[:, b, :, 1], am, np.max))
        cb = coll[:, b] & m[:, None]  # (T, N)
        onsets = int(np.sum(cb[1:] & ~cb[:-1])) + int(np.sum(cb[0])) if T else 0
        env_onsets = cb.any(axis=1)
        env_events = int(np.sum(env_onsets[1:] & ~env_onsets[:-1]) + env_onsets[0]) if T else 0
        intervals = [violation_intervals(in_fov[:, b, i], times, m) for i in range(N)]
        d: dict[str, Any] = {
            "n_samples": int(m.sum()),
            "n_steps": int(am.sum()),
            "duration": float(int(am.sum()) * dt),
            "time_in_fov": [_finite(x) for x in tif],
            "time_in_fov_mean": _finite(np.mean(tif)),
            "time_all_in_fov": _finite(all_in),
            "min_fov_margin_deg": [_finite(x) for x in minm],
            "min_fov_margin_deg_overall": _finite(np.min(minm)),
            "scale_error_mean": [_finite(x) for x in s_mean],
            "scale_error_max": [_finite(x) for x in s_max],
            "scale_error_mean_overall": _finite(np.mean(s_mean)),
            "scale_error_max_overall": _finite(np.max(s_max)),
            "scale_error_rel_mean_overall": _finite(np.mean(s_mean / radii)),
            "scale_error_rel_max_overall": _finite(np.max(s_max / radii)),
            "angle_error_mean_deg": [_finite(x) for x in a_mean],
            "angle_error_max_deg": [_finite(x) for x in a_max],
            "angle_error_mean_deg_overall": _finite(np.mean(a_mean)),
            "angle_error_max_deg_overall": _finite(np.max(a_max)),
            "control_effort": [_finite(x) for x in eff],
            "control_effort_overall": _finite(np.mean(eff)),
            "smoothness": [_finite(x) for x in smooth],
            "smoothness_overall": _finite(np.mean(smooth)),
            "peak_v": [_finite(x) for x in pv],
            "peak_v_overall": _finite(np.max(pv)),
            "peak_omega_deg": [_finite(x) for x in pw],
            "peak_omega_deg_overall": _finite(np.max(pw)),
            "collision_steps": [int(x) for x in cb.sum(axis=0)],
            "collision_steps_overall": int(cb.any(axis=1).sum()),
            "collision_events": env_events,
            "collision_events_per_robot": onsets,
            "fov_violation_intervals": [[list(iv) for iv in ivs] for ivs in intervals],
        }
        if "filter_active" in arrays:  # a safety-filtered policy: how often the filter changed its action
            fa = np.asarray(arrays["filter_active"], dtype=bool)[:, b]
            fi = np.asarray(arrays["filter_infeasible"], dtype=bool)[:, b]
            d["filter_active_percent"] = _finite(_masked(fa.mean(axis=1).astype(float), am, np.mean) * 100.0)
            d["filter_infeasible_steps"] = int((fi & am[:, None]).any(axis=1).sum())
        if theta0 is not None:
            d["theta0_deg"] = [float(x) for x in np.degrees(np.asarray(theta0, dtype=float))]
        out.append(d)
    return out
