"""What an expert knows of the target, per robot, from its own observations: the target's pose in the
robot's frame and its velocities, kept across steps.

* :class:`CommandRing`: the commands the robot applied over the last L + 1 steps (L the latency),
  which the latency compensation replays;
* :class:`TargetEstimate`: reads the target from the observation and carries it forward: the
  velocities (gated by the target's a-priori ranges and held through a camera dropout when they are
  estimated), their rates (backward differences), the pose dead-reckoned where the measurement is
  stale and smoothed against noise, and, with a latency, moved to the present
  (:mod:`baselines.prediction`).

Every array is allocated by ``reset(core)`` and each env's state is restarted by ``reset(core, mask)``
(a reset env has no previous step, no held velocities and no applied command), so the estimate of one
episode never leaks into the next.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.core import OBS_FIELDS, TARGET_AGE_SCALE, EncloseCore
from enclose_env.dynamics import unicycle_step
from enclose_env.geometry import wrap_angle
from enclose_env.references import V_EPS
from enclose_env.target import TARGETS

from baselines.prediction import compensate

COL = {name: k for k, name in enumerate(OBS_FIELDS)}
#: the step stored for "none yet" (never equal to a step, nor one less than a step)
NO_STEP = -10
#: the step of an empty ring slot
EMPTY_SLOT = -(2**62)


def curvature_bound(core: EncloseCore, env: int = 0) -> tuple[float, float] | None:
    """The a-priori signed curvature range (kappa_min, kappa_max) an online strategy is given for env
    ``env`` when the target is random: +-``cfg.random_kappa_max`` (such targets may turn either way).
    None for a designed path (scenario or CSV): its online plan is made from the path's own signed
    range [min kappa_t, max kappa_t], measured by the planner exactly as ``enclose plan`` measures it
    (knots and the interpolation between them). A target that turns one way only therefore keeps
    its one-sided range: a symmetric [-max |kappa|, max |kappa|] would ask the constant angles of
    strategy C to cover turns the target never makes, and can call a feasible plan infeasible."""
    source = TARGETS[core.cfg.target]
    if source.seeded or source.reactive:  # random, or evasive (its curvature is bounded by construction)
        k = float(core.cfg.random_kappa_max)
        return -k, k
    return None


def observed_target(obs: np.ndarray, core: EncloseCore):
    """The target as the observations (B, N, OBS_DIM) give it, SI units, (B, N) each: position in the
    robot's frame (fx, fy), relative heading rel = phi_t - phi, and v_t, omega_t, vdot_t, omegadot_t
    (each relative to the robot's own limits in the observation)."""
    sc = core.cfg.observation_scale
    fx, fy = obs[..., COL["target_fx"]] * sc, obs[..., COL["target_fy"]] * sc
    rel = np.arctan2(obs[..., COL["target_sin_heading"]], obs[..., COL["target_cos_heading"]])
    vmax, wmax = core.speed_scale[:, 0], core.speed_scale[:, 1]  # (N,): the observation is per robot
    return (fx, fy, rel, obs[..., COL["target_v"]] * vmax, obs[..., COL["target_omega"]] * wmax,
            obs[..., COL["target_vdot"]] * vmax, obs[..., COL["target_omegadot"]] * wmax)


class CommandRing:
    """The commands (v, omega) SI each robot applied at the last L + 1 steps, per env: a ring over
    steps (slot = step mod (L + 1)) with the step each slot holds."""

    def __init__(self, B: int, N: int, latency: int):
        self.latency = int(latency)
        self.cmd = np.zeros((B, self.latency + 1, N, 2))  # (B, L + 1, N, 2)
        self.step = np.full((B, self.latency + 1), EMPTY_SLOT, dtype=np.int64)  # (B, L + 1)

    def reset(self, mask: np.ndarray) -> None:
        """The envs of ``mask`` (B,) have applied no command yet."""
        self.step[mask] = EMPTY_SLOT

    def remember(self, steps: np.ndarray, cmd: np.ndarray) -> None:
        """Store the commands (B, N, 2) applied at ``steps`` (B,) (negative steps are skipped)."""
        size = self.latency + 1
        ok = steps >= 0
        b, slot = np.flatnonzero(ok), steps[ok] % size
        self.cmd[b, slot] = cmd[ok]
        self.step[b, slot] = steps[ok]

    def at(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commands (v, omega) (B, N) applied at ``steps`` (B,), and (B,) whether the step is >= 0
        (zeros where it is negative or the ring does not hold it)."""
        moved = steps >= 0
        b = np.arange(steps.shape[0])
        slot = np.where(moved, steps, 0) % (self.latency + 1)
        held = moved & (self.step[b, slot] == steps)
        cmd = np.where(held[:, None, None], self.cmd[b, slot], 0.0)
        return cmd[..., 0], cmd[..., 1], moved

    def window(self, k: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commands of the steps k - d .. k - 1 (row j: step k - d + j, L rows, (L, B, N, 2)) and
        (L, B) whether row j is in the window and held."""
        j = np.arange(self.latency)[:, None]
        steps_w = k[None, :] - d[None, :] + j  # (L, B)
        slot = steps_w % (self.latency + 1)
        b = np.arange(k.shape[0])[None, :]
        active = (j < d[None, :]) & (self.step[b, slot] == steps_w)
        return self.cmd[b, slot], active


class TargetEstimate:
    """Each robot's estimate of the target (module docstring). ``smoothing`` (0, 1]: the gain of a
    fresh noisy measurement against the estimate propagated from the previous step (used with
    measurement noise and no latency; 1 takes every measurement as it is). ``compensate_delay``: with
    a latency, move each measurement to the present (else track it as if it were current)."""

    #: relative widening of the a-priori ranges of the target's motion (see :meth:`_set_bounds`)
    BOUND_SLACK = 0.1

    def __init__(self, smoothing: float = 0.1, compensate_delay: bool = True):
        if not (math.isfinite(smoothing) and 0 < smoothing <= 1):
            raise ValueError(f"smoothing = {smoothing!r} is outside the allowed range (0, 1]")
        self.smoothing = float(smoothing)
        self.compensate_delay = bool(compensate_delay)
        self.core: EncloseCore | None = None

    # ------------------------------------------------------------------ state
    def reset(self, core: EncloseCore, mask: np.ndarray | None = None) -> None:
        """Allocate the state for ``core`` (a new core, or all envs) and restart the envs of ``mask``
        (B,) bool (all by default): no previous step, nothing held, no command applied."""
        B, N = core.B, core.N
        mask = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if self.core is not core:
            self.core = core
            cfg = core.cfg
            #: the compensated latency L (0: none, or compensation off)
            self.latency = cfg.latency_steps if self.compensate_delay else 0
            noisy = cfg.bearing_noise_std > 0 or cfg.range_noise_std > 0
            #: the gain of a fresh measurement (1: taken as it is)
            self.gain = self.smoothing if noisy and cfg.latency_steps == 0 else 1.0
            self.pose = np.zeros((B, N, 5))  # fx, fy, rel of the last estimate and the v_t, omega_t it moved with
            self.pose_step = np.full(B, NO_STEP, dtype=np.int64)
            self.blind = np.zeros((4, B, N))  # v_t, omega_t, vdot_t, omegadot_t held through a dropout
            self.blind_set = np.zeros(B, dtype=bool)
            self.rate_step = np.full((2, B), NO_STEP, dtype=np.int64)  # the last and the previous step seen
            self.rate_value = np.zeros((2, 2, B, N))  # their (vdot_t, omegadot_t)
            #: rows (B, 5): kappa_min, kappa_max, v_max, vdot_max, omegadot_max (estimated velocities)
            self.bounds = np.zeros((B, 5))
            self.ring = CommandRing(B, N, self.latency) if self.latency > 0 else None
            mask = np.ones(B, dtype=bool)
        self.pose_step[mask] = NO_STEP
        self.blind_set[mask] = False
        self.rate_step[:, mask] = NO_STEP
        if self.ring is not None:
            self.ring.reset(mask)
        if core.cfg.velocity_source == "estimated":
            self._set_bounds(mask)

    def _set_bounds(self, mask: np.ndarray) -> None:
        """The a-priori ranges of the target's motion in the envs of ``mask``, for estimated
        velocities: the curvature range the plans assume (Assumption 1: +-``random_kappa_max`` for
        random targets, the path's own signed range [min kappa_t, max kappa_t] otherwise), and
        max v_t, max |vdot_t|, max |omegadot_t| of the target's profile, each widened by
        ``BOUND_SLACK`` (for an evasive target only the curvature bound, since its future is not
        known)."""
        core = self.core
        if TARGETS[core.cfg.target].reactive:  # an evasive target's future is unknown: its curvature bound only
            lo, hi = curvature_bound(core, 0)
            pad = self.BOUND_SLACK * max(abs(lo), abs(hi), 1e-3)
            self.bounds[mask] = (lo - pad, hi + pad, np.inf, np.inf, np.inf)
            return
        for b in np.flatnonzero(mask):
            tm = core.target_motion(int(b))
            v = np.asarray(tm.v, dtype=float)
            kap = np.where(v > V_EPS, np.asarray(tm.omega, dtype=float) / np.where(v > V_EPS, v, 1.0), 0.0)
            bound = curvature_bound(core, int(b))
            lo, hi = (float(kap.min()), float(kap.max())) if bound is None else bound
            pad = self.BOUND_SLACK * max(abs(lo), abs(hi), 1e-3)
            self.bounds[b] = (lo - pad, hi + pad, (1 + self.BOUND_SLACK) * float(np.max(np.abs(v))),
                              (1 + self.BOUND_SLACK) * float(np.max(np.abs(tm.vdot))) + 1e-3,
                              (1 + self.BOUND_SLACK) * float(np.max(np.abs(tm.omegadot))) + 1e-3)

    # ------------------------------------------------------------------ the estimate
    def update(self, obs: np.ndarray, k: np.ndarray):
        """The target at each env's step ``k`` (B,) from observations (B, N, OBS_DIM): (fx, fy, rel,
        v_t, omega_t, vdot_t, omegadot_t, vddot_t, omegaddot_t), (B, N) each, in the robot's present
        frame. Calling it twice on the same step gives the same answer."""
        core, cfg = self.core, self.core.cfg
        fx, fy, rel, vt, wt, vdt, wdt = observed_target(obs, core)
        if cfg.velocity_source == "estimated":
            vt, wt, vdt, wdt = self.gate(vt, wt, vdt, wdt)
            if cfg.sensing == "camera":
                vt, wt, vdt, wdt = self._hold_blind(obs, vt, wt, vdt, wdt)
        fx, fy, rel = self.dead_reckon(obs, k, fx, fy, rel, vt, wt)
        vdd, wdd = self._second_derivatives(k, vdt, wdt)
        if self.latency > 0:
            last = obs[..., [COL["last_v"], COL["last_omega"]]] * core.speed_scale  # applied at k - 1
            fx, fy, rel, vt, wt, vdt, wdt = self.compensate(k, last, fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd)
        return fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd

    def gate(self, vt, wt, vdt, wdt):
        """Estimated velocities held inside the a-priori ranges of :meth:`_set_bounds`: a filter that
        has not settled yet (it starts from zero velocities) or that predicts blind through a dropout
        can report a turn rate the target cannot have, and the feed-forward follows it straight out
        of view (with camera sensing the robot then never measures again). omega_t is held in
        [kappa_min v_t, kappa_max v_t]; where it had to be moved, omegadot_t is not trusted either and
        is set to 0."""
        bd = self.bounds[:, None, :]  # (B, 1, 5)
        vt = np.clip(vt, 0.0, bd[..., 2])
        lo, hi = np.minimum(bd[..., 0] * vt, bd[..., 1] * vt), np.maximum(bd[..., 0] * vt, bd[..., 1] * vt)
        w_c = np.clip(wt, lo, hi)
        wdt = np.where(w_c != wt, 0.0, np.clip(wdt, -bd[..., 4], bd[..., 4]))
        return vt, w_c, np.clip(vdt, -bd[..., 3], bd[..., 3]), wdt

    def _hold_blind(self, obs, vt, wt, vdt, wdt):
        """Estimated velocities through a camera dropout: the estimate of the last step the robot saw
        the target, held (rates zero), instead of the filter's blind prediction, which extrapolates
        a lagging turn-rate estimate (the dropouts start where the target turns hardest). Before an
        env's first call after its reset, what it holds is the current estimate."""
        seen = obs[..., COL["target_visible"]] > 0.5
        now = np.stack([vt, wt, vdt, wdt])
        first = ~self.blind_set
        if first.any():
            self.blind[:, first] = now[:, first]
            self.blind_set[:] = True
        held = self.blind
        cur = np.stack([vt, wt, np.zeros_like(vdt), np.zeros_like(wdt)])
        out = np.where(seen[None], now, held)
        out[2:] = np.where(seen[None], out[2:], 0.0)
        self.blind = np.where(seen[None], cur, held)
        return out[0], out[1], out[2], out[3]

    def _second_derivatives(self, k: np.ndarray, vdt: np.ndarray, wdt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backward differences of the observed vdot_t, omegadot_t over the last step (B, N) each;
        zero where the previous step was not seen. The feed-forward needs omegadot_t at t + dt/2:
        near a slow reference (small |p'|) omega_ri is about 50 times more sensitive to it than to
        omega_t, so holding it at its value at t makes an open-loop run drift (a closed loop absorbs
        it either way). Calling it twice on the same step reuses the same difference."""
        cur = np.stack([vdt, wdt])  # (2, B, N)
        k_last, k_prev = self.rate_step
        d_last, d_prev = self.rate_value
        new = k != k_last
        k_prev[new], d_prev[:, new] = k_last[new], d_last[:, new]
        k_last[new], d_last[:, new] = k[new], cur[:, new]
        ok = (k_prev == k - 1)[None, :, None]
        d2 = np.where(ok, (cur - d_prev) / self.core.dt, 0.0)
        return d2[0], d2[1]

    def dead_reckon(self, obs, k, fx, fy, rel, vt, wt):
        """The target's position and heading in each robot's frame, (B, N) each. With camera sensing
        a robot that does not see the target holds its last measurement, which goes stale as both
        move; so where the observation is not fresh (neither ``target_visible`` nor a measurement
        taken this step), carry the previous step's estimate forward: the target along its arc with
        the observed (v_t, omega_t), the robot along its own command of that step, both exact arcs
        over dt (eq. 1-2). With ``sensing='full'`` every observation is fresh. A fresh noisy
        measurement corrects the propagated estimate by the smoothing gain.

        With a compensated latency L the estimate stands for the measurement's frame, step k - L
        (:meth:`compensate` replays the commands k - L .. k - 1 on top of it), so one step forward
        replays the command of step k - 1 - L from the ring, not the last one; before step L + 1 the
        measurement's step stays 0 and nothing moves."""
        core, cfg, dt = self.core, self.core.cfg, self.core.dt
        age = obs[..., COL["target_age"]] * TARGET_AGE_SCALE
        fresh = (obs[..., COL["target_visible"]] > 0.5) | (age <= cfg.latency_steps * dt + 1e-6)
        st = self.pose
        same = (k == self.pose_step)[:, None]  # update() again on the same step: same answer
        follow = (k == self.pose_step + 1)[:, None] & ~fresh  # propagate the previous estimate
        if self.latency > 0:
            v, w, moved = self.ring.at(k - 1 - self.latency)
        else:
            v = obs[..., COL["last_v"]] * core.speed_scale[:, 0]  # (B, N): each robot's own limits
            w = obs[..., COL["last_omega"]] * core.speed_scale[:, 1]
            moved = np.ones(core.B, dtype=bool)
        # the frame stays where the measurement's step does not advance (k <= L): no motion at all
        v, w = np.where(moved[:, None], v, 0.0), np.where(moved[:, None], w, 0.0)
        vt_s, wt_s = np.where(moved[:, None], vt, 0.0), np.where(moved[:, None], wt, 0.0)
        st = st.copy()
        st[..., 3], st[..., 4] = np.where(moved[:, None], st[..., 3], 0.0), np.where(moved[:, None], st[..., 4], 0.0)
        # in the previous frame: the target's arc (mean told velocities) and the robot's own from the origin
        tx, ty, tphi = unicycle_step(st[..., 0], st[..., 1], st[..., 2], 0.5 * (st[..., 3] + vt_s),
                                     0.5 * (st[..., 4] + wt_s), dt)
        rx, ry, rphi = unicycle_step(0.0, 0.0, 0.0, v, w, dt)
        c, s = np.cos(rphi), np.sin(rphi)
        px, py = tx - rx, ty - ry
        prop = np.stack([c * px + s * py, c * py - s * px, wrap_angle(tphi - rphi)], axis=-1)
        cur = np.stack([fx, fy, rel], axis=-1)
        if self.gain < 1.0:  # a noisy fresh measurement corrects the propagated estimate by a fixed gain
            blend = (k == self.pose_step + 1)[:, None] & fresh
            inno = cur - prop
            inno[..., 2] = wrap_angle(inno[..., 2])
            smooth = prop + self.gain * inno
            smooth[..., 2] = wrap_angle(smooth[..., 2])
            cur = np.where(blend[..., None], smooth, cur)
        est = np.where(same[..., None], st[..., :3], np.where(follow[..., None], prop, cur))
        self.pose = np.concatenate([est, np.stack([vt, wt], axis=-1)], axis=-1)
        self.pose_step = k.copy()
        return est[..., 0], est[..., 1], est[..., 2]

    def compensate(self, k, last, fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd):
        """The delayed measurement of step k - min(k, L) moved to step k (:func:`baselines.prediction.compensate`).
        The commands of the window come from the observations' last_v/last_omega (``last`` (B, N, 2),
        applied at k - 1: whoever drove the robot, e.g. a learner under DAgger), or the expert's own
        (:meth:`remember`) where a step was not observed."""
        self.ring.remember(k - 1, last)
        d = np.minimum(k, self.latency)  # (B,): the env repeats the first measurement before step L
        cmds, active = self.ring.window(k, d)
        return compensate(fx, fy, rel, vt, wt, vdt, wdt, cmds, active[..., None], d[:, None], self.core.dt, vdd, wdd)

    def remember(self, k: np.ndarray, cmd: np.ndarray) -> None:
        """The commands (B, N, 2) SI the expert sends at step ``k`` (B,): provisional, the next
        observation reports what was really applied. Nothing to keep without a compensated latency."""
        if self.ring is not None:
            self.ring.remember(k, cmd)
