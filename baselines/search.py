"""Searching for a lost target, from the observation alone (camera sensing).

Without a measurement the expert tracks its dead-reckoned estimate of the target
(:meth:`baselines.experts.estimate.TargetEstimate.dead_reckon`): exact while nothing unseen happens to the robot,
but a push, a slip or a collision turns the robot without a command, and the estimate then says the
target is where it no longer is. Tracking a wrong estimate can keep the camera pointed away for the
rest of the episode. So a robot that holds no fresh measurement *searches* when

* its estimate puts the target inside its usable FOV (by at least ``margin`` plus three standard
  deviations of the bearing noise) and it has still not seen the target for ``patience`` s: the
  camera contradicts the estimate; or
* it has not seen the target for ``timeout`` s, whatever the estimate says.

The search turns the robot on the spot at the full turn rate: first toward the estimate's side of the
camera axis (the sign of its estimated bearing), for at most ``sweep`` rad, then the other way until
it has the target again, which a full turn guarantees unless the target is occluded or beyond
``camera_range``.

Found again, the robot is usually far from its reference, and the tracking law's heading correction
would turn the camera away at once. So the robot then *recovers*: it follows the tracking law with
its turn rate limited so that the bearing predicted for the next step, beta - omega dt, stays at
least ``guard`` inside the usable half-angle (a one-step barrier on the camera). Recovery ends once
the limit has not been needed for ``settle`` s: tracking alone then keeps the target in view. Losing
the target again starts over. Nothing changes for a robot that never lost the target.

What it uses: ``target_visible``, ``target_age``, ``bearing`` and ``fov_margin`` (fresh ones while
recovering), its own ``last_omega`` (the angle it has turned), its camera angle and the FOV (design
constants), and the dead-reckoned target position.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.core import OBS_FIELDS, TARGET_AGE_SCALE, EncloseCore
from enclose_env.sensing import usable_half_angle

_COL = {name: k for k, name in enumerate(OBS_FIELDS)}
#: phases of a robot's search (column 0 of the state)
TRACK, SWEEP, RETURN, RECOVER = 0.0, 1.0, 2.0, 3.0


class TargetSearch:
    """Per-robot search state and law (see the module docstring); one instance per expert.

    ``sweep`` (rad): the first leg's largest turn; ``patience`` (s): how long a contradicted estimate
    is trusted; ``timeout`` (s): how long any estimate is; ``margin`` (rad): how far inside the usable
    FOV the estimate must be to contradict the camera; ``guard`` (rad): the recovering robot's
    bearing limit inside the usable half-angle; ``settle`` (s): how long that limit must be idle."""

    def __init__(self, sweep: float = math.radians(90), patience: float = 0.3, timeout: float = 3.0,
                 margin: float = math.radians(2), guard: float = math.radians(5), settle: float = 2.0):
        values = {"sweep": sweep, "patience": patience, "timeout": timeout, "margin": margin, "guard": guard,
                  "settle": settle}
        for name, val in values.items():
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} = {val!r} is outside the allowed range [0, inf)")
        self.sweep, self.patience, self.timeout = float(sweep), float(patience), float(timeout)
        self.margin, self.guard, self.settle = float(margin), float(guard), float(settle)
        self._k: np.ndarray | None = None  # (B,) the step of the last call
        self._state: np.ndarray | None = None  # (B, N, 3) before the last call: phase, direction, clock
        self._out: np.ndarray | None = None  # (B, N, 3) after it

    def reset(self, core: EncloseCore, mask: np.ndarray | None = None) -> None:
        """Allocate the state for ``core``'s (B, N) and restart the envs of ``mask`` (B,) bool (all by
        default): their robots track, with no search under way."""
        shape = (core.B, core.N, 3)
        if self._state is None or self._state.shape != shape:
            self._state = np.zeros(shape)
            self._out = np.zeros(shape)
            self._k = np.full(core.B, -10, dtype=np.int64)
        self._k[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = -10  # no previous step

    def phase(self) -> np.ndarray | None:
        """(B, N) phase of each robot after the last call (TRACK, SWEEP, RETURN, RECOVER), None before."""
        return None if self._out is None else self._out[..., 0]

    def searching(self) -> np.ndarray | None:
        """(B, N) bool: the robots turning to find the target at the last call (None before the first)."""
        ph = self.phase()
        return None if ph is None else (ph == SWEEP) | (ph == RETURN)

    def commands(self, core: EncloseCore, obs: np.ndarray, k: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                 cmd: np.ndarray) -> np.ndarray:
        """The commands (B, N, 2) SI: ``cmd`` (the tracking law's), with the search's turn for the
        searching robots and the limited turn rate for the recovering ones. ``obs`` (B, N, OBS_DIM),
        ``k`` (B,) each env's step, ``fx``, ``fy`` (B, N) the dead-reckoned target position in each
        robot's frame (m)."""
        cfg, dt = core.cfg, core.dt
        if self._state is None or self._state.shape != (core.B, core.N, 3):
            self.reset(core)
        same = (k == self._k)[:, None, None]  # predict() again on the same step: the same answer
        follow = (k == self._k + 1)[:, None, None]  # the next step carries the state on; else (a reset) restart
        prev = np.where(same, self._state, np.where(follow, self._out, 0.0))
        self._state = prev
        phase, direction, clock = prev[..., 0], prev[..., 1], prev[..., 2]
        turning = (phase == SWEEP) | (phase == RETURN)
        # clock: the angle turned while searching (from the turn the env applied, last_omega), the
        # time the limit has been idle while recovering
        w_applied = obs[..., _COL["last_omega"]] * core.speed_scale[:, 1]  # each robot's own limit
        # (a second call on the same step starts from the same state with the same observation, so it
        # repeats these increments exactly)
        clock = np.where(turning, clock + direction * w_applied * dt, np.where(phase == RECOVER, clock + dt, clock))
        unseen = obs[..., _COL["target_age"]] * TARGET_AGE_SCALE - cfg.latency_steps * dt  # s without a fresh one
        fresh = (obs[..., _COL["target_visible"]] > 0.5) | (unseen <= 1e-6)
        # the estimate's bearing in the image and the usable half-angle at its range
        cc, cs = np.cos(core.camera), np.sin(core.camera)
        beta = np.arctan2(cc * fy - cs * fx, cc * fx + cs * fy)
        usable = usable_half_angle(cfg.fov_half_angle, cfg.target_radius, np.hypot(fx, fy))
        # inside by more than the margin and three bearing-noise deviations: not a noisy estimate at the edge
        contradicted = np.abs(beta) <= usable - (self.margin + 3.0 * cfg.bearing_noise_std)
        lost = ~fresh & ((phase == TRACK) | (phase == RECOVER))
        start = lost & ((contradicted & (unseen >= self.patience - 1e-9)) | (unseen >= self.timeout - 1e-9))
        phase = np.where(lost & ~start, TRACK, phase)  # a recovering robot that lost it tracks, then searches
        phase = np.where(start, SWEEP, phase)
        direction = np.where(start, np.where(beta < 0, -1.0, 1.0), direction)
        clock = np.where(start, 0.0, clock)
        back = (phase == SWEEP) & (clock >= self.sweep)  # the first leg found nothing: the other way, all round
        phase = np.where(back, RETURN, phase)
        direction = np.where(back, -direction, direction)
        clock = np.where(back, 0.0, clock)
        found = fresh & ((phase == SWEEP) | (phase == RETURN))
        phase = np.where(found, RECOVER, phase)
        clock = np.where(found, 0.0, clock)
        out = cmd
        rec = (phase == RECOVER) & fresh
        if rec.any():
            b_meas = obs[..., _COL["bearing"]] * math.pi
            u_meas = obs[..., _COL["fov_margin"]] * cfg.fov_half_angle + np.abs(b_meas)
            lim = np.maximum(u_meas - self.guard, 0.0)
            w = np.clip(cmd[..., 1], (b_meas - lim) / dt, (b_meas + lim) / dt)  # |beta - w dt| <= lim
            limited = rec & (w != cmd[..., 1])
            clock = np.where(limited, 0.0, clock)
            out = cmd.copy()
            out[..., 1] = np.where(rec, w, cmd[..., 1])
        phase = np.where((phase == RECOVER) & (clock >= self.settle - 1e-9), TRACK, phase)
        turning = (phase == SWEEP) | (phase == RETURN)
        if turning.any():
            out = out.copy() if out is cmd else out
            out[..., 0] = np.where(turning, 0.0, out[..., 0])
            out[..., 1] = np.where(turning, direction * core.speed_scale[:, 1], out[..., 1])
        self._out = np.stack([phase, direction, clock], axis=-1)
        self._k = k.copy()
        return out
