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
INFO_ROWS = ("beta", "fov_margin", "d", "theta", "scale_error", "angle_error", "slot_distance")


@njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    return a - TWO_PI * math.floor((a + math.pi) * (1.0 / TWO_PI))


@njit(cache=True, nogil=True)
def validate_actions(actions: np.ndarray) -> bool:
    """True when every action entry is finite (NaN/inf must raise in the caller)."""
    flat = actions.ravel()
    for k in range(flat.size):
        if not math.isfinite(flat[k]):
            return False
    return True


@njit(cache=True, nogil=True)
def step_observe(
    do_step: bool,
    robots: np.ndarray,  # (B, N, 3) x, y, phi; advanced in place when do_step
    actions: np.ndarray,  # (B, N, 2) normalised; clipped copy written to last_action
    last_action: np.ndarray,  # (B, N, 2) out
    speed: np.ndarray,  # (2,) max_speed, max_turn_rate
    dt: float,
    tgt: np.ndarray,  # (B, 7) x, y, phi, v, omega, vdot, omegadot at the new time
    time_fraction: np.ndarray,  # (B,) k / horizon
    cam_c: np.ndarray,  # (N,) cos, sin of the camera angles
    cam_s: np.ndarray,
    theta0: np.ndarray,  # (N,)
    radii: np.ndarray,  # (N,)
    slot_x: np.ndarray,  # (N,) d_0i cos theta_0i, d_0i sin theta_0i
    slot_y: np.ndarray,
    slot_obs: np.ndarray,  # (N, 3) cos theta_0i, sin theta_0i, d_0i / scale
    vel_scale: np.ndarray,  # (4,) 1/max_speed, 1/max_turn_rate, 1/max_speed, 1/max_turn_rate
    inv_scale: float,  # 1 / observation_scale
    beta_max: float,  # FOV half-angle beta
    target_radius: float,  # R (0: a point target)
    weights: np.ndarray,  # (4,) fov, fov_excess, formation, control
    clip: float,
    obs: np.ndarray,  # (B, N, OBS_DIM) float32 out
    info: np.ndarray,  # (len(INFO_ROWS), B, N) float64 out
    rewards: np.ndarray,  # (B, N) out (without the collision term)
) -> None:
    """One step of every robot and its sensing.

    Step (eq. 2, exact for constant commands): with h = omega dt / 2 the robot moves along the chord
    v dt sin(h)/h in the direction phi + h and turns by 2h. Sensing: the target in the robot's frame
    (fx, fy); its image angle beta_ti = atan2 of that vector measured from the camera axis (the
    camera fixed at theta_0i + pi from the heading); the usable half-angle beta - asin(R / d)
    (Section IV-F); margin = usable - |beta_ti|. Formation coordinates actually achieved, in the
    target frame: d_i = |p_i - p_t| and theta_i = angle of p_i - p_t from phi_t.
    Reward = -w_fov [out of view] - w_excess min(excess, clip) - w_form min(|slot - p_i| / d_0i, clip)
    - w_ctrl |a|^2, excess = -margin / usable when out of view.
    """
    B, N = robots.shape[0], robots.shape[1]
    w_fov, w_exc, w_form, w_ctrl = weights[0], weights[1], weights[2], weights[3]
    inv_beta = 1.0 / beta_max
    for b in range(B):
        xt, yt, pt = tgt[b, 0], tgt[b, 1], tgt[b, 2]
        ct, st = math.cos(pt), math.sin(pt)
        tv0, tv1 = tgt[b, 3] * vel_scale[0], tgt[b, 4] * vel_scale[1]
        tv2, tv3 = tgt[b, 5] * vel_scale[2], tgt[b, 6] * vel_scale[3]
        tf = time_fraction[b]
        for i in range(N):
            x, y, phi = robots[b, i, 0], robots[b, i, 1], robots[b, i, 2]
            a0 = min(max(actions[b, i, 0], -1.0), 1.0)
            a1 = min(max(actions[b, i, 1], -1.0), 1.0)
            if do_step:
                v, w = a0 * speed[0], a1 * speed[1]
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
            beta = math.atan2(cam_c[i] * fy - cam_s[i] * fx, cam_c[i] * fx + cam_s[i] * fy)
            usable = beta_max
            if target_radius > 0.0:
                usable -= math.asin(min(target_radius / max(rng, 1e-12), 1.0))
            margin = usable - abs(beta)
            theta = math.atan2(ct * -dy + st * dx, ct * -dx - st * dy)
            aerr = theta - theta0[i]
            if aerr >= math.pi:
                aerr -= TWO_PI
            elif aerr < -math.pi:
                aerr += TWO_PI
            sdx = xt + ct * slot_x[i] - st * slot_y[i] - x
            sdy = yt + st * slot_x[i] + ct * slot_y[i] - y
            sdist = math.sqrt(sdx * sdx + sdy * sdy)
            info[0, b, i] = beta
            info[1, b, i] = margin
            info[2, b, i] = rng
            info[3, b, i] = theta
            info[4, b, i] = rng - radii[i]
            info[5, b, i] = aerr
            info[6, b, i] = sdist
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
            o[15] = slot_obs[i, 0]
            o[16] = slot_obs[i, 1]
            o[17] = min(slot_obs[i, 2], clip)
            o[18] = min(tf, clip)
            r = -w_form * min(sdist / radii[i], clip) - w_ctrl * (la0 * la0 + la1 * la1)
            if margin < 0.0:
                r -= w_fov + w_exc * min(-margin / max(usable, 1e-6), clip)
            rewards[b, i] = r
