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
from .compiled import njit_cached

from .sensing import usable_half_angle_scalar

TWO_PI = 2.0 * math.pi

#: rows of the ``info`` block filled by :func:`step_observe`
INFO_ROWS = ("bearing", "fov_margin", "d", "theta", "scale_error", "angle_error", "slot_distance")
#: entries of the ``par`` vector of :func:`step_observe`
PAR = (
    "max_speed", "max_turn_rate", "dt", "inv_observation_scale", "fov_half_angle", "target_radius",
    "w_fov", "w_fov_excess", "w_formation", "w_control", "obs_clip", "horizon",
    "inv_max_speed", "inv_max_turn_rate", "inv_max_speed_dot", "inv_max_turn_rate_dot",
)
#: observation layout, one row per robot (the meaning of each column: ``docs/environment.md``)
OBS_FIELDS = (
    "bearing", "fov_margin", "range", "target_fx", "target_fy", "target_cos_heading", "target_sin_heading",
    "target_v", "target_omega", "target_vdot", "target_omegadot", "last_v", "last_omega",
    "slot_fx", "slot_fy", "slot_cos_angle", "slot_sin_angle", "slot_radius", "time_fraction",
)

# Named indices, used inside the compiled code (numba folds module-level ints into constants).
(
    P_MAX_SPEED, P_MAX_TURN_RATE, P_DT, P_INV_SCALE, P_FOV_HALF_ANGLE, P_TARGET_RADIUS,
    P_W_FOV, P_W_FOV_EXCESS, P_W_FORMATION, P_W_CONTROL, P_OBS_CLIP, P_HORIZON,
    P_INV_MAX_SPEED, P_INV_MAX_TURN_RATE, P_INV_MAX_SPEED_DOT, P_INV_MAX_TURN_RATE_DOT,
) = range(len(PAR))
(
    O_BEARING, O_FOV_MARGIN, O_RANGE, O_TARGET_FX, O_TARGET_FY, O_TARGET_COS_HEADING, O_TARGET_SIN_HEADING,
    O_TARGET_V, O_TARGET_OMEGA, O_TARGET_VDOT, O_TARGET_OMEGADOT, O_LAST_V, O_LAST_OMEGA,
    O_SLOT_FX, O_SLOT_FY, O_SLOT_COS_ANGLE, O_SLOT_SIN_ANGLE, O_SLOT_RADIUS, O_TIME_FRACTION,
) = range(len(OBS_FIELDS))
(I_BEARING, I_FOV_MARGIN, I_D, I_THETA, I_SCALE_ERROR, I_ANGLE_ERROR, I_SLOT_DISTANCE) = range(len(INFO_ROWS))


def _check_names(names: tuple[str, ...], prefix: str, aliases: dict[str, str]) -> None:
    """Each constant PREFIX_NAME must equal the index of its entry: a reordered tuple fails at import."""
    g = globals()
    for k, n in enumerate(names):
        const = prefix + aliases.get(n, n).upper()
        if g.get(const) != k:
            raise ImportError(f"{const} must be {k} (the index of {n!r})")


_check_names(PAR, "P_", {"inv_observation_scale": "inv_scale"})
_check_names(OBS_FIELDS, "O_", {})
_check_names(INFO_ROWS, "I_", {})


@njit_cached(nogil=True)
def _wrap(a: float) -> float:
    return a - TWO_PI * math.floor((a + math.pi) * (1.0 / TWO_PI))


@njit_cached(nogil=True)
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
    speed0, speed1, dt = par[P_MAX_SPEED], par[P_MAX_TURN_RATE], par[P_DT]
    inv_scale, beta_max, target_radius = par[P_INV_SCALE], par[P_FOV_HALF_ANGLE], par[P_TARGET_RADIUS]
    w_fov, w_exc, w_form, w_ctrl = par[P_W_FOV], par[P_W_FOV_EXCESS], par[P_W_FORMATION], par[P_W_CONTROL]
    clip, horizon = par[P_OBS_CLIP], par[P_HORIZON]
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
        tv0, tv1 = tgt[3] * par[P_INV_MAX_SPEED], tgt[4] * par[P_INV_MAX_TURN_RATE]
        tv2, tv3 = tgt[5] * par[P_INV_MAX_SPEED_DOT], tgt[6] * par[P_INV_MAX_TURN_RATE_DOT]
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
            usable = usable_half_angle_scalar(beta_max, target_radius, rng)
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
            info[I_BEARING, b, i] = beta
            info[I_FOV_MARGIN, b, i] = margin
            info[I_D, b, i] = rng
            info[I_THETA, b, i] = theta
            info[I_SCALE_ERROR, b, i] = rng - rad
            info[I_ANGLE_ERROR, b, i] = aerr
            info[I_SLOT_DISTANCE, b, i] = sdist
            in_fov[b, i] = margin >= 0.0
            la0, la1 = last_action[b, i, 0], last_action[b, i, 1]
            o = obs[b, i]
            o[O_BEARING] = min(max(beta * (1.0 / math.pi), -clip), clip)
            o[O_FOV_MARGIN] = min(max(margin * inv_beta, -clip), clip)
            o[O_RANGE] = min(rng * inv_scale, clip)
            o[O_TARGET_FX] = min(max(fx * inv_scale, -clip), clip)
            o[O_TARGET_FY] = min(max(fy * inv_scale, -clip), clip)
            o[O_TARGET_COS_HEADING] = ct * ch + st * s_h  # cos(phi_t - phi_i)
            o[O_TARGET_SIN_HEADING] = st * ch - ct * s_h  # sin(phi_t - phi_i)
            o[O_TARGET_V] = min(max(tv0, -clip), clip)
            o[O_TARGET_OMEGA] = min(max(tv1, -clip), clip)
            o[O_TARGET_VDOT] = min(max(tv2, -clip), clip)
            o[O_TARGET_OMEGADOT] = min(max(tv3, -clip), clip)
            o[O_LAST_V] = la0
            o[O_LAST_OMEGA] = la1
            o[O_SLOT_FX] = min(max((ch * sdx + s_h * sdy) * inv_scale, -clip), clip)
            o[O_SLOT_FY] = min(max((ch * sdy - s_h * sdx) * inv_scale, -clip), clip)
            o[O_SLOT_COS_ANGLE] = robot_const[i, 6]
            o[O_SLOT_SIN_ANGLE] = robot_const[i, 7]
            o[O_SLOT_RADIUS] = min(robot_const[i, 8], clip)
            o[O_TIME_FRACTION] = min(tf, clip)
            r = -w_form * min(sdist / rad, clip) - w_ctrl * (la0 * la0 + la1 * la1)
            if margin < 0.0:
                r -= w_fov + w_exc * min(-margin / max(usable, 1e-6), clip)
            rewards[b, i] = r
    return 0
