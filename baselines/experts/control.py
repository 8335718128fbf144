"""The expert's control law as a pure function: the references of eq. 9-13 in the target's frame from
the estimated target and the plan, then the Kanayama tracking law (:mod:`baselines.tracking`)."""

from __future__ import annotations

import numpy as np

from enclose_env.geometry import wrap_angle
from enclose_env.references import V_EPS, FormationState, reference_velocity_target_frame
from enclose_env.target import TargetState

from baselines.tracking import TrackingGains, tracking_command


def formation_command(fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd, formation: np.ndarray, theta0: np.ndarray,
                      dt: float, max_speed, max_turn_rate, gains: TrackingGains, feedback: bool = True) -> np.ndarray:
    """(v, omega) commands (B, N, 2) SI, saturated, for robots that see the target at (fx, fy) in their
    own frame with relative heading rel = phi_t - phi, the target moving with v_t, omega_t and their
    first and second derivatives (each (B, N): every robot has its own estimate), on the plan's
    ``formation`` (B, 6, 2, N): the FormationState fields at (t, t + dt/2).

    With the target at the origin heading along x, the reference position is q = d (cos theta,
    sin theta) and the reference heading psi_r = atan2(p'_y, p'_x) (eq. 10-11, at t; Remark 1 where
    v_ri = 0: the heading that centres the target); the pose error in the robot's frame is
    e = f + R(rel) q, e_phi = wrap(psi_r + rel). The feed-forward (v_ri, omega_ri) (eq. 12-13) is taken
    at t + dt/2 with the target's velocities extrapolated there by their derivatives.
    ``feedback=False``: feed-forward only (the errors are zero). ``max_speed``, ``max_turn_rate``:
    (N,) each robot's limits."""
    # eq. 10 and its derivative in the target's frame at (t, t + dt/2), per robot: target fields
    # (2, B, N), formation fields (2, B, N, 1)
    h = np.array([0.0, 0.5 * dt])[:, None, None]  # (2, 1, 1)
    w_s = wt + h * wdt + 0.5 * h * h * wdd  # (2, B, N)
    tgt = TargetState(None, None, None, vt + h * vdt + 0.5 * h * h * vdd, w_s, vdt + h * vdd, wdt + h * wdd)
    fs = FormationState(*np.moveaxis(formation, (1, 2), (0, 1))[..., None])  # fields (2, B, N, 1)
    px, py, pxd, pyd = (x[..., 0] for x in reference_velocity_target_frame(tgt, fs))  # (2, B, N)
    d0, th0 = fs.d[0, ..., 0], fs.theta[0, ..., 0]  # (B, N) at t
    qx, qy = d0 * np.cos(th0), d0 * np.sin(th0)  # reference position, target frame (eq. 9)
    # heading (eq. 11) at t; Remark 1 (v_ri = 0): the heading that centres the target, as in references.py
    moving0 = np.hypot(px[0], py[0]) > V_EPS
    psi = np.where(moving0, np.arctan2(py[0], px[0]), th0 - theta0)
    # feed-forward (eq. 12-13) at t + dt/2
    v2 = px[1] * px[1] + py[1] * py[1]
    v_ff = np.sqrt(v2)
    moving1 = v_ff > V_EPS
    w_ff = np.where(moving1, w_s[1] + (px[1] * pyd[1] - py[1] * pxd[1]) / np.where(moving1, v2, 1.0), w_s[1])
    c, s = np.cos(rel), np.sin(rel)
    ex = fx + c * qx - s * qy
    ey = fy + s * qx + c * qy
    ephi = wrap_angle(psi + rel)
    if not feedback:
        ex, ey, ephi = np.zeros_like(ex), np.zeros_like(ey), np.zeros_like(ephi)
    return tracking_command(ex, ey, ephi, v_ff, w_ff, max_speed, max_turn_rate, gains)
