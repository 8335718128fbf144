"""The compiled inner loop of :class:`~enclose_env.core.EncloseCore`: step, sense, observe, reward.

Why compiled: a numpy step over (B, N) arrays costs about a hundred ufunc calls, i.e. ~80 us even
for one env of five robots, which is most of the PettingZoo step; numba turns the same arithmetic
into one loop over robots with no per-call overhead, and at B = 4096 it matches numpy's vectorised
transcendental functions. Each robot is computed by the same scalar code whatever B is, so env b of
a batch reproduces a single env bit for bit. ``tests/test_core.py`` checks every output against a
plain numpy transcription of the formulas.

The formulas (paper eq. 2, 15-17; Section IV-F for the target size) are in the docstring of
:func:`step_observe`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi

#: rows of the ``info`` block filled by :func:`step_observe`
INFO_ROWS = ("bearing", "fov_margin", "d", "theta", "scale_error", "angle_error", "slot_distance")
#: entries of the ``par`` vector of :func:`step_observe`
PAR = (
    "max_speed", "max_turn_rate", "dt", "inv_observation_scale", "fov_half_angle", "target_radius",
    "w_fov", "w_fov_excess", "w_formation", "w_control", "obs_clip", "horizon",
    "inv_max_speed", "inv_max_turn_rate", "inv_max_speed_dot", "inv_max_turn_rate_dot",
)


@njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    return a - TWO_PI * math.floor((a + math.pi) * (1.0 / TWO_PI))


@njit(cache=True, nogil=True)
def step_observe(
    do_step: bool,
    robots: np.ndarray,  # (B, N, 3) x, y, phi; advanced in place when do_step
    actions: np.ndarray,  # (B, N, 2) normalised; the clipped values go to last_action
    last_action: np.ndarray,  # (B, N, 2)
    table: np.ndarray,  # (M, K + 1, 7) target x, y, phi, v, omega, vdot, omegadot at the step times
    target_index: np.ndarray,  # (B,) row of the table each env follows
    step_count: np.ndarray,  # (B,) each env's step; incremented here when do_step
    needs_reset: np.ndarray,  # (B,) bool; stepping such an env is refused, truncation sets it
    truncated: np.ndarray,  # (B,) bool out: the horizon is reached
    robot_const: np.ndarray,  # (N, 9) cos, sin camera; theta_0i; d_0i; slot x, y; slot obs (3)
    par: np.ndarray,  # (len(PAR),) the scalars named in PAR
    obs: np.ndarray,  # (B, N, OBS_DIM) float32 out
    info: np.ndarray,  # (len(INFO_ROWS), B, N) float64 out
    in_fov: np.ndarray,  # (B, N) bool out
    rewards: np.ndarray,  # (B, N) out (without the collision term)
) -> int:
    """One step of every robot and its sensing.

    Step (eq. 2, exact for constant commands): with h = omega dt / 2 the robot moves along the chord
    v dt sin(h)/h in the direction phi + h and turns by 2h. Sensing: the target in the robot's frame
    (fx, fy); its image angle beta_ti = atan2 of that vector measured from the camera axis (the
    camera fixed at theta_0i + pi from the heading); the usable half-angle beta - asin(R / d)
    (Section IV-F); margin = usable - |beta_ti|. Formation coordinates actually achieved, in the
    target frame: d_i = |p_i - p_t| and theta_i = angle of p_i - p_t from phi_t.
    Returns 0, or without touching anything 1 (a NaN or inf action) or 2 (an env needs a reset).
    Reward = -w_fov [out of view] - w_excess min(excess, clip) - w_form min(|slot - p_i| / d_0i, clip)
    - w_ctrl |a|^2, excess = -margin / usable when out of view.
    """
    B, N = robots.shape[0], robots.shape[1]
    if do_step:  # validate before touching the state: a refused step leaves everything as it was
        for b in range(B):
            if needs_reset[b]:
                return 2
            for i in range(N):
                if not (math.isfinite(actions[b, i, 0]) and math.isfinite(actions[b, i, 1])):
                    return 1
    speed0, speed1, dt = par[0], par[1], par[2]
    inv_scale, beta_max, target_radius = par[3], par[4], par[5]
    w_fov, w_exc, w_form, w_ctrl = par[6], par[7], par[8], par[9]
    clip, horizon = par[10], par[11]
    inv_beta = 1.0 / beta_max
    last = table.shape[1] - 1
    for b in range(B):
        if do_step:
            step_count[b] += 1
            truncated[b] = step_count[b] >= horizon
            needs_reset[b] = truncated[b]
        k = min(step_count[b], last)
        tgt = table[target_index[b], k]
        xt, yt, pt = tgt[0], tgt[1], tgt[2]
        ct, st = math.cos(pt), math.sin(pt)
        tv0, tv1 = tgt[3] * par[12], tgt[4] * par[13]
        tv2, tv3 = tgt[5] * par[14], tgt[6] * par[15]
        tf = step_count[b] / horizon
        for i in range(N):
            cam_c, cam_s, th0, rad = robot_const[i, 0], robot_const[i, 1], robot_const[i, 2], robot_const[i, 3]
            slot_x, slot_y = robot_const[i, 4], robot_const[i, 5]
            x, y, phi = robots[b, i, 0], robots[b, i, 1], robots[b, i, 2]
            a0 = min(max(actions[b, i, 0], -1.0), 1.0)
            a1 = min(max(actions[b, i, 1], -1.0), 1.0)
            if do_step:
                v, w = a0 * speed0, a1 * speed1
                half = 0.5 * dt * w
                sh, chh = math.sin(half), math.cos(half)
                factor = sh / half if half != 0.0 else 1.0
                chord = v * dt * factor
                mid = phi + half
                cm, sm = math.cos(mid), math.sin(mid)
                x += chord * cm
                y += chord * sm
                phi = _wrap(mid + half)
                ch, s_h = cm * chh - sm * sh, sm * chh + cm * sh  # cos, sin of the new heading
                robots[b, i, 0], robots[b, i, 1], robots[b, i, 2] = x, y, phi
                last_action[b, i, 0], last_action[b, i, 1] = a0, a1
            else:
                ch, s_h = math.cos(phi), math.sin(phi)
            dx, dy = xt - x, yt - y
            rng = math.sqrt(dx * dx + dy * dy)
            fx, fy = ch * dx + s_h * dy, ch * dy - s_h * dx
            beta = math.atan2(cam_c * fy - cam_s * fx, cam_c * fx + cam_s * fy)
            usable = beta_max
            if target_radius > 0.0:
                usable -= math.asin(min(target_radius / max(rng, 1e-12), 1.0))
            margin = usable - abs(beta)
            theta = math.atan2(ct * -dy + st * dx, ct * -dx - st * dy)
            aerr = theta - th0
            if aerr >= math.pi:
                aerr -= TWO_PI
            elif aerr < -math.pi:
                aerr += TWO_PI
            sdx = xt + ct * slot_x - st * slot_y - x
            sdy = yt + st * slot_x + ct * slot_y - y
            sdist = math.sqrt(sdx * sdx + sdy * sdy)
            info[0, b, i] = beta
            info[1, b, i] = margin
            info[2, b, i] = rng
            info[3, b, i] = theta
            info[4, b, i] = rng - rad
            info[5, b, i] = aerr
            info[6, b, i] = sdist
            in_fov[b, i] = margin >= 0.0
            la0, la1 = last_action[b, i, 0], last_action[b, i, 1]
            o = obs[b, i]
            o[0] = min(max(beta * (1.0 / math.pi), -clip), clip)
            o[1] = min(max(margin * inv_beta, -clip), clip)
            o[2] = min(rng * inv_scale, clip)
            o[3] = min(max(fx * inv_scale, -clip), clip)
            o[4] = min(max(fy * inv_scale, -clip), clip)
            o[5] = ct * ch + st * s_h  # cos(phi_t - phi_i)
            o[6] = st * ch - ct * s_h  # sin(phi_t - phi_i)
            o[7] = min(max(tv0, -clip), clip)
            o[8] = min(max(tv1, -clip), clip)
            o[9] = min(max(tv2, -clip), clip)
            o[10] = min(max(tv3, -clip), clip)
            o[11] = la0
            o[12] = la1
            o[13] = min(max((ch * sdx + s_h * sdy) * inv_scale, -clip), clip)
            o[14] = min(max((ch * sdy - s_h * sdx) * inv_scale, -clip), clip)
            o[15] = robot_const[i, 6]
            o[16] = robot_const[i, 7]
            o[17] = min(robot_const[i, 8], clip)
            o[18] = min(tf, clip)
            r = -w_form * min(sdist / rad, clip) - w_ctrl * (la0 * la0 + la1 * la1)
            if margin < 0.0:
                r -= w_fov + w_exc * min(-margin / max(usable, 1e-6), clip)
            rewards[b, i] = r
    return 0
