"""The compiled inner loop of :class:`~enclose_env.core.EncloseCore`: step, sense, observe, reward.

Why compiled: a numpy step over (B, N) arrays costs about a hundred ufunc calls, i.e. ~80 us even
for one env of five robots, which is most of the PettingZoo step; numba turns the same arithmetic
into one loop over robots with no per-call overhead, and at B = 4096 it matches numpy's vectorised
transcendental functions. Each robot is computed by the same scalar code whatever B is, so env b of
a batch reproduces a single env bit for bit. ``tests/test_core.py`` checks every output against a
plain numpy transcription of the formulas.

The formulas (paper eq. 2, 15-17; Section IV-F for the target size) are in the docstring of
:func:`step_observe`; what a camera measures and what a robot holds without a measurement are in
:func:`_sense_env`.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env._layout import (  # noqa: F401  (the layout, re-exported for the core and the tests)
    F_COLLISION, F_IN_FOV, F_TARGET_VISIBLE, F_UNSEEN_REASON, FLAG_ROWS, H_SHARED, I_ANGLE_ERROR, I_BEARING, I_D, I_FOV_MARGIN, I_REWARD, I_SCALE_ERROR, I_SLOT_DISTANCE,
    I_THETA, INFO_ROWS, N_MEASURED, O_BEARING, O_CAMERA_OFFSET, O_FOV_HALF_ANGLE, O_FOV_MARGIN, O_LAST_OMEGA,
    O_LAST_V, O_MAX_SPEED, O_MAX_TURN_RATE, O_PREVIEW, O_RANGE, O_SLOT_COS_ANGLE, O_SLOT_FX, O_SLOT_FY,
    O_SLOT_RADIUS, O_SLOT_SIN_ANGLE, O_TARGET_AGE, O_TARGET_COS_HEADING, O_TARGET_FX, O_TARGET_FY,
    O_TARGET_OMEGA, O_TARGET_OMEGADOT, O_TARGET_SHARED, O_TARGET_SIN_HEADING, O_TARGET_V, O_TARGET_VDOT,
    O_TARGET_VISIBLE, O_TIME_FRACTION, OBS_FIELDS, OUT_OF_RANGE, OUTSIDE_FOV, P_CAMERA, P_CAMERA_RANGE, P_DT,
    P_HORIZON, P_INV_AGE_SCALE, P_INV_SCALE, P_OBS_CLIP, P_OBSTACLES, P_ROBOT_SAFETY_RADIUS, P_SENSE_IN_KERNEL,
    P_SHARE, P_TARGET_RADIUS, P_TARGET_SAFETY_RADIUS, P_TERMINATE_ON_COLLISION, P_W_COLLISION, P_W_CONTROL,
    P_W_FORMATION, P_W_FOV, P_W_FOV_EXCESS, PAR, RC_CAMERA_COS, RC_CAMERA_SIN, RC_D0, RC_FOV_HALF_ANGLE,
    RC_INV_FOV_HALF_ANGLE, RC_INV_MAX_SPEED, RC_INV_MAX_TURN_RATE, RC_MAX_SPEED, RC_MAX_TURN_RATE,
    RC_OBS_CAMERA_OFFSET, RC_OBS_FOV_HALF_ANGLE, RC_OBS_MAX_SPEED, RC_OBS_MAX_TURN_RATE, RC_SLOT_COS,
    RC_SLOT_RADIUS_OBS, RC_SLOT_SIN, RC_SLOT_X, RC_SLOT_Y, RC_THETA0, ROBOT_CONST, STEP_BAD_ACTION,
    STEP_NEEDS_RESET, STEP_OK, T_OMEGA, T_OMEGADOT, T_PHI, T_V, T_VDOT, T_X, T_Y, TABLE_COLUMNS, VISIBLE,
    StepCode, UnseenReason,
)
from enclose_env.dynamics import arc_step
from enclose_env.obstacles import obstacles_env
from enclose_env.sensing import usable_half_angle_scalar
from enclose_env.util.compiled import njit_cached

TWO_PI = 2.0 * math.pi

@njit_cached(nogil=True)
def _wrap(a: float) -> float:
    return a - TWO_PI * math.floor((a + math.pi) * (1.0 / TWO_PI))


@njit_cached(nogil=True)
def _clip(x: float, c: float) -> float:
    return min(max(x, -c), c)


@njit_cached(nogil=True)
def _write_measured(o, fx: float, fy: float, hc: float, hs: float, rc, par) -> None:
    """The measured columns of one robot (constants ``rc``, a row of robot_const) from the target's
    position (fx, fy) (m) and heading (hc, hs) relative to it: the formulas of the true observation
    in :func:`step_observe`."""
    clip, inv_scale, beta_max = par[P_OBS_CLIP], par[P_INV_SCALE], rc[RC_FOV_HALF_ANGLE]
    cam_c, cam_s = rc[RC_CAMERA_COS], rc[RC_CAMERA_SIN]
    rng = math.sqrt(fx * fx + fy * fy)
    beta = math.atan2(cam_c * fy - cam_s * fx, cam_c * fx + cam_s * fy)
    margin = usable_half_angle_scalar(beta_max, par[P_TARGET_RADIUS], rng) - abs(beta)
    o[O_BEARING] = _clip(beta * (1.0 / math.pi), clip)
    o[O_FOV_MARGIN] = _clip(margin / beta_max, clip)
    o[O_RANGE] = min(rng * inv_scale, clip)
    o[O_TARGET_FX] = _clip(fx * inv_scale, clip)
    o[O_TARGET_FY] = _clip(fy * inv_scale, clip)
    o[O_TARGET_COS_HEADING] = hc
    o[O_TARGET_SIN_HEADING] = hs


@njit_cached(nogil=True, inline="always")
def _sense_env(b, obs, visible, robots, held, seen_step, k_now, k_meas, robot_const, par) -> None:
    """Camera sensing of env b, the one camera model: turn the measured columns of ``obs[b]`` (all
    robots' measurements, as if every camera saw the target, taken at step ``k_meas``) into what each
    robot knows at step ``k_now`` (k_now - k_meas = the latency). :func:`step_observe` applies it to
    the exact measurements of the step; the core applies it through :func:`sense` after replacing them
    by noisy or delayed ones.

    * ``sensing = 'full'`` (par camera = 0): every robot measures; ``target_visible`` = 1.
    * ``'camera'``: robot i measures only where ``visible[b, i]`` (target in its usable FOV and within
      ``camera_range``). Seeing robots store their columns in ``held``. With ``communication =
      'share'`` a blind robot gets the team's fused measurement: the mean of the seeing robots'
      target positions in the world frame and the circular mean of their target headings,
      expressed in its own frame (robots know their own poses in a common frame, as a networked team
      does), marked ``target_shared`` = 1. Otherwise it keeps ``held`` unchanged; a robot with no
      measurement yet gets the unknown value (zeros, heading (1, 0), ``target_age`` at the clip).
    * ``target_age`` = (k_now - step of the measurement held) dt / age scale, clipped.
    """
    N = robots.shape[1]
    age = min((k_now - k_meas) * par[P_DT] * par[P_INV_AGE_SCALE], par[P_OBS_CLIP])  # of this step's measurement
    if par[P_CAMERA] == 0.0:
        for i in range(N):
            obs[b, i, O_TARGET_VISIBLE] = 1.0
            obs[b, i, O_TARGET_AGE] = age
            obs[b, i, O_TARGET_SHARED] = 0.0
        return
    share, delayed = par[P_SHARE] != 0.0, k_now != k_meas
    inv_scale, clip, dt, inv_age = par[P_INV_SCALE], par[P_OBS_CLIP], par[P_DT], par[P_INV_AGE_SCALE]
    n_vis = 0
    px = py = hx = hy = 0.0
    for i in range(N):
        o, h = obs[b, i], held[b, i]
        if visible[b, i]:  # keeps its measurement (target_visible = 1, target_shared = 0 as the step wrote them)
            for c in range(N_MEASURED):
                h[c] = o[c]
            h[H_SHARED] = 0.0
            seen_step[b, i] = k_meas
            if delayed:
                o[O_TARGET_AGE] = age
            if share:  # this robot's measurement of the target, in the world frame
                n_vis += 1
                c_i, s_i = math.cos(robots[b, i, 2]), math.sin(robots[b, i, 2])
                fx, fy = o[O_TARGET_FX] / inv_scale, o[O_TARGET_FY] / inv_scale
                hc, hs = o[O_TARGET_COS_HEADING], o[O_TARGET_SIN_HEADING]
                px += robots[b, i, 0] + c_i * fx - s_i * fy
                py += robots[b, i, 1] + s_i * fx + c_i * fy
                hx += c_i * hc - s_i * hs
                hy += s_i * hc + c_i * hs
        elif not share:  # its last measurement, or the unknown value (with share: below)
            o[O_TARGET_VISIBLE] = 0.0
            seen = seen_step[b, i]
            if seen >= 0:
                for c in range(N_MEASURED):
                    o[c] = h[c]
                o[O_TARGET_AGE] = min((k_now - seen) * dt * inv_age, clip)
                o[O_TARGET_SHARED] = h[H_SHARED]
            else:
                for c in range(N_MEASURED):
                    o[c] = 0.0
                o[O_TARGET_COS_HEADING] = 1.0
                o[O_TARGET_AGE] = clip
                o[O_TARGET_SHARED] = 0.0
    if not share:
        return
    for i in range(N):
        if visible[b, i]:
            continue
        o = obs[b, i]
        if n_vis > 0:  # the team's, in its own frame
            o[O_TARGET_VISIBLE] = 0.0
            c_i, s_i = math.cos(robots[b, i, 2]), math.sin(robots[b, i, 2])
            _team(o, px, py, hx, hy, n_vis, robots[b, i, 0], robots[b, i, 1], c_i, s_i, robot_const[i], par)
            for c in range(N_MEASURED):
                held[b, i, c] = o[c]
            held[b, i, H_SHARED] = 1.0
            seen_step[b, i] = k_meas
            o[O_TARGET_SHARED] = 1.0
            if delayed:
                o[O_TARGET_AGE] = age
            continue
        h = held[b, i]
        # the same hold as above (written out twice: a helper call here slowed the whole step)
        o[O_TARGET_VISIBLE] = 0.0
        seen = seen_step[b, i]
        if seen >= 0:
            for c in range(N_MEASURED):
                o[c] = h[c]
            o[O_TARGET_AGE] = min((k_now - seen) * dt * inv_age, clip)
            o[O_TARGET_SHARED] = h[H_SHARED]
        else:
            for c in range(N_MEASURED):
                o[c] = 0.0
            o[O_TARGET_COS_HEADING] = 1.0
            o[O_TARGET_AGE] = clip
            o[O_TARGET_SHARED] = 0.0


@njit_cached(nogil=True)
def _team(o, px, py, hx, hy, n_vis, x, y, c, s, rc, par) -> None:
    """The team's measurement (sums px, py of the seeing robots' target positions and hx, hy of
    their target heading vectors, world frame) written as robot (x, y, heading (c, s))'s own."""
    px, py = px / n_vis, py / n_vis
    hn = math.sqrt(hx * hx + hy * hy)
    if hn > 0.0:
        hx, hy = hx / hn, hy / hn
    else:  # opposite headings cancel: any unit vector is as good
        hx, hy = 1.0, 0.0
    dx, dy = px - x, py - y
    _write_measured(o, c * dx + s * dy, c * dy - s * dx, c * hx + s * hy, c * hy - s * hx, rc, par)


@njit_cached(nogil=True)
def sense(obs, visible, robots, held, seen_step, step_count, meas_step, robot_const, par) -> None:
    """:func:`_sense_env` for every env, after :func:`step_observe` (with par sense_in_kernel = 0) wrote
    the observations and the core replaced their measured columns by noisy or delayed ones
    (``meas_step`` (B,): the step each env's measurement was taken at)."""
    for b in range(obs.shape[0]):
        _sense_env(b, obs, visible, robots, held, seen_step, step_count[b], meas_step[b], robot_const, par)


@njit_cached(nogil=True)
def step_observe(
    do_step: bool,
    robots: np.ndarray,  # (B, N, 3) x, y, phi; advanced in place when do_step
    actions: np.ndarray,  # (B, N, 2) normalised; the clipped values go to last_action
    last_action: np.ndarray,  # (B, N, 2)
    table: np.ndarray,  # (M, K + 1, 7) TABLE_COLUMNS at the step times
    target_index: np.ndarray,  # (B,) row of the table each env follows
    step_count: np.ndarray,  # (B,) each env's step; incremented here when do_step
    needs_reset: np.ndarray,  # (B,) bool; stepping such an env is refused, truncation sets it
    done: np.ndarray,  # (2, B) bool out: truncated (the horizon is reached), terminated (a collision
    # with par terminate_on_collision set; a terminated env is not truncated and needs a reset)
    robot_const: np.ndarray,  # (N, len(ROBOT_CONST))
    par: np.ndarray,  # (len(PAR),) the scalars named in PAR
    preview: np.ndarray,  # (K,) int64 step offsets of the preview columns
    held: np.ndarray,  # (B, N, N_MEASURED + 1) float32: each robot's last measurement (camera sensing)
    seen_step: np.ndarray,  # (B, N) int64: the step of that measurement, -1 for none
    obs: np.ndarray,  # (B, N, O_PREVIEW + 2 K) float32 out
    info: np.ndarray,  # (len(INFO_ROWS) + 1, B, N) float64 out: INFO_ROWS, then the rewards (I_REWARD)
    flags: np.ndarray,  # (len(FLAG_ROWS), B, N) int8 out: in_fov; visible (the camera detects the
    # target: in_fov and within camera_range); collision (each 0/1); unseen_reason (UnseenReason codes)
    obstacles: tuple,  # enclose_env.obstacles.pack(...): circles, vertices, boxes, offsets; obstacles_env
    # runs when par[P_OBSTACLES] != 0
) -> int:
    """One step of every robot and its sensing.

    Step (eq. 2, exact for constant commands): with h = omega dt / 2 the robot moves along the chord
    v dt sin(h)/h in the direction phi + h and turns by 2h. Sensing: the target in the robot's frame
    (fx, fy); its image angle beta_ti = atan2 of that vector measured from the camera axis (the
    camera fixed at theta_0i + pi + delta_i from the heading, delta_i = ``camera_offset``); the usable
    half-angle beta_i - asin(R / d) (Section IV-F; beta_i and the speed limits are per robot); margin = usable - |beta_ti|. Formation coordinates actually achieved, in the
    target frame: d_i = |p_i - p_t| and theta_i = angle of p_i - p_t from phi_t.
    Collisions (Section IV-F): d_i < R_r + R_t, or two robots closer than 2 R_r.
    Obstacles and occlusion (when active): :func:`enclose_env.obstacles.obstacles_env`, per env, after
    the collision test and before the camera model.
    Returns StepCode.OK, or without touching anything StepCode.BAD_ACTION (a NaN or inf action) or
    StepCode.NEEDS_RESET (an env needs a reset).
    Few, merged arguments and outputs on purpose: at B = 1 each array argument costs the call about
    65 ns of type dispatch and each output the caller about 0.2 us to allocate, on a 5 us step.
    Reward = -w_fov [out of view] - w_excess min(excess, clip) - w_form min(|slot - p_i| / d_0i, clip)
    - w_ctrl |a|^2 - w_col [collision], excess = -margin / usable when out of view.
    With par sense_in_kernel = 1 the camera model (:func:`_sense_env`) is applied here, per env after
    its robots; the core sets it to 0 and applies :func:`sense` itself when noise or latency change the
    measurements.
    """
    B, N = robots.shape[0], robots.shape[1]
    in_fov, visible, collision, reason = flags[F_IN_FOV], flags[F_TARGET_VISIBLE], flags[F_COLLISION], flags[F_UNSEEN_REASON]
    rewards = info[I_REWARD]
    truncated, terminated = done[0], done[1]
    terminate = do_step and par[P_TERMINATE_ON_COLLISION] != 0.0
    if do_step:  # validate before touching the state: a refused step leaves everything as it was
        for b in range(B):
            if needs_reset[b]:
                return STEP_NEEDS_RESET
            for i in range(N):
                if not (math.isfinite(actions[b, i, 0]) and math.isfinite(actions[b, i, 1])):
                    return STEP_BAD_ACTION
    dt = par[P_DT]
    inv_scale, target_radius = par[P_INV_SCALE], par[P_TARGET_RADIUS]
    w_fov, w_exc, w_form, w_ctrl = par[P_W_FOV], par[P_W_FOV_EXCESS], par[P_W_FORMATION], par[P_W_CONTROL]
    clip, horizon = par[P_OBS_CLIP], par[P_HORIZON]
    camera, cam_range = par[P_CAMERA] != 0.0, par[P_CAMERA_RANGE]
    rr, rt, w_col = par[P_ROBOT_SAFETY_RADIUS], par[P_TARGET_SAFETY_RADIUS], par[P_W_COLLISION]
    hit_target, hit_robot = rr + rt, 2.0 * rr
    can_collide = hit_target > 0.0
    in_kernel = par[P_SENSE_IN_KERNEL] != 0.0
    obst_on = par[P_OBSTACLES] != 0.0
    circles, verts, boxes, offsets = obstacles
    last = table.shape[1] - 1
    K = preview.shape[0]
    for b in range(B):
        if do_step:
            step_count[b] += 1
            truncated[b] = step_count[b] >= horizon
            needs_reset[b] = truncated[b]
        k = min(step_count[b], last)
        tgt = table[target_index[b], k]
        xt, yt, pt = tgt[T_X], tgt[T_Y], tgt[T_PHI]
        ct, st = math.cos(pt), math.sin(pt)
        tf = step_count[b] / horizon
        for i in range(N):
            rc = robot_const[i]
            cam_c, cam_s = rc[RC_CAMERA_COS], rc[RC_CAMERA_SIN]
            beta_max, inv_beta = rc[RC_FOV_HALF_ANGLE], rc[RC_INV_FOV_HALF_ANGLE]
            inv_v, inv_w = rc[RC_INV_MAX_SPEED], rc[RC_INV_MAX_TURN_RATE]
            th0, rad = robot_const[i, RC_THETA0], robot_const[i, RC_D0]
            slot_x, slot_y = robot_const[i, RC_SLOT_X], robot_const[i, RC_SLOT_Y]
            x, y, phi = robots[b, i, 0], robots[b, i, 1], robots[b, i, 2]
            a0 = min(max(actions[b, i, 0], -1.0), 1.0)
            a1 = min(max(actions[b, i, 1], -1.0), 1.0)
            if do_step:
                x, y, phi, ch, s_h = arc_step(x, y, phi, a0 * rc[RC_MAX_SPEED], a1 * rc[RC_MAX_TURN_RATE], dt)
                phi = _wrap(phi)  # (ch, s_h: cos, sin of the new heading)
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
            vis = (margin >= 0.0 and rng <= cam_range) or not camera
            visible[b, i] = vis
            reason[b, i] = VISIBLE if vis else (OUTSIDE_FOV if margin < 0.0 else OUT_OF_RANGE)
            la0, la1 = last_action[b, i, 0], last_action[b, i, 1]
            o = obs[b, i]
            o[O_BEARING] = _clip(beta * (1.0 / math.pi), clip)
            o[O_FOV_MARGIN] = _clip(margin * inv_beta, clip)
            o[O_RANGE] = min(rng * inv_scale, clip)
            o[O_TARGET_FX] = _clip(fx * inv_scale, clip)
            o[O_TARGET_FY] = _clip(fy * inv_scale, clip)
            o[O_TARGET_COS_HEADING] = ct * ch + st * s_h  # cos(phi_t - phi_i)
            o[O_TARGET_SIN_HEADING] = st * ch - ct * s_h  # sin(phi_t - phi_i)
            o[O_TARGET_V] = _clip(tgt[T_V] * inv_v, clip)  # relative to this robot's own limits
            o[O_TARGET_OMEGA] = _clip(tgt[T_OMEGA] * inv_w, clip)
            o[O_TARGET_VDOT] = _clip(tgt[T_VDOT] * inv_v, clip)
            o[O_TARGET_OMEGADOT] = _clip(tgt[T_OMEGADOT] * inv_w, clip)
            o[O_LAST_V] = la0
            o[O_LAST_OMEGA] = la1
            o[O_SLOT_FX] = _clip((ch * sdx + s_h * sdy) * inv_scale, clip)
            o[O_SLOT_FY] = _clip((ch * sdy - s_h * sdx) * inv_scale, clip)
            o[O_SLOT_COS_ANGLE] = robot_const[i, RC_SLOT_COS]
            o[O_SLOT_SIN_ANGLE] = robot_const[i, RC_SLOT_SIN]
            o[O_SLOT_RADIUS] = min(robot_const[i, RC_SLOT_RADIUS_OBS], clip)
            o[O_TIME_FRACTION] = min(tf, clip)
            o[O_TARGET_VISIBLE], o[O_TARGET_AGE], o[O_TARGET_SHARED] = 1.0, 0.0, 0.0  # 'full'; see below
            o[O_FOV_HALF_ANGLE], o[O_CAMERA_OFFSET] = rc[RC_OBS_FOV_HALF_ANGLE], rc[RC_OBS_CAMERA_OFFSET]
            o[O_MAX_SPEED], o[O_MAX_TURN_RATE] = rc[RC_OBS_MAX_SPEED], rc[RC_OBS_MAX_TURN_RATE]
            r = -w_form * min(sdist / rad, clip) - w_ctrl * (la0 * la0 + la1 * la1)
            if margin < 0.0:
                r -= w_fov + w_exc * min(-margin / max(usable, 1e-6), clip)
            rewards[b, i] = r
            collision[b, i] = can_collide and rng < hit_target
        if can_collide and hit_robot > 0.0:
            for i in range(N):
                for j in range(i + 1, N):
                    ddx, ddy = robots[b, i, 0] - robots[b, j, 0], robots[b, i, 1] - robots[b, j, 1]
                    if ddx * ddx + ddy * ddy < hit_robot * hit_robot:
                        collision[b, i] = True
                        collision[b, j] = True
        if can_collide:
            for i in range(N):
                if collision[b, i]:
                    rewards[b, i] -= w_col
        if obst_on:
            obstacles_env(b, robots, xt, yt, circles, verts, boxes, offsets, par, visible, collision, rewards, reason)
        terminated[b] = False
        if terminate:
            for i in range(N):
                if collision[b, i]:
                    terminated[b] = True
            if terminated[b]:
                truncated[b] = False
                needs_reset[b] = True
        for j in range(K):  # the same target samples for every robot, each relative to its own limits
            pv = table[target_index[b], min(step_count[b] + preview[j], last)]
            for i in range(N):
                obs[b, i, O_PREVIEW + 2 * j] = _clip(pv[T_V] * robot_const[i, RC_INV_MAX_SPEED], clip)
                obs[b, i, O_PREVIEW + 2 * j + 1] = _clip(pv[T_OMEGA] * robot_const[i, RC_INV_MAX_TURN_RATE], clip)
        if in_kernel and camera:
            _sense_env(b, obs, visible, robots, held, seen_step, step_count[b], step_count[b], robot_const, par)
    return STEP_OK
