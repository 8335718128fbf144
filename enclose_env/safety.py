"""The FOV safety filter: the smallest change of a proposed action that keeps the target in the camera.

A unicycle with a body-fixed camera turns its camera with its body, so the bearing beta of the target
in the camera changes directly with the turn rate:

    beta_dot = (v sin(alpha) + v_T sin(gamma)) / r - omega,       r_dot = -v cos(alpha) + v_T cos(gamma)

with alpha = beta + c the target's direction in the robot frame (c the camera's mounting angle), r the
range, v_T the target's speed and gamma = phi_T - lambda its heading relative to the line of sight
(lambda = phi + alpha). The barrier

    h = u(r) - |beta| - margin,     u(r) = beta_max - asin(R / r)   (the usable half-angle, Section IV-F)

has relative degree one in (v, omega): its rate is affine in the normalised action
a = (v / v_max, omega / omega_max). The filter keeps each side of it (h+ = u - beta - margin and
h- = u + beta - margin: one side alone would let a fast turn carry the target across the whole image in
one step) and the range barrier h_r = r - r_min (:meth:`FovSafetyFilter.min_range`) from falling faster
than ``rate * h`` (a control barrier function with a linear class-K rate), by solving per robot

    min |a - a_proposed|^2   subject to   G_j . a + C_j >= 0 (j = +, -, r),   a in [-1, 1]^2

exactly (:func:`project_box_polygon`: in two dimensions the minimiser is the proposal, its projection
onto one constraint line or a corner of two, so the nearest feasible of these few points is it).
When no action in the box meets the three (the range barrier can conflict with the FOV when the
policy drives the robot close to the target), the FOV sides alone are kept; when no action meets
those either (the line of sight turns faster than the robot can follow: the target too fast or too
close for omega_max), the policy's own action goes through: no corner of the box is better than
the policy's own attempt at a target that is being lost, and the robot is flagged ``infeasible``.

Only what the robot knows is used: its own observation row (the measured bearing, range, relative
heading and target speed, with the noise and latency of the sensing model) and its own constants
(limits, FOV, camera mounting). The true target state is never read. A robot whose camera does not
see the target now (``target_visible`` = 0: its observation holds the last measurement, which does
not move with the robot) is left to its policy: steering on a held bearing would chase a ghost.
With a measurement delay (``latency_steps`` L) the filter predicts the present from the delayed
measurement: the target runs on with its measured speed and turn rate, the robot with its own last
executed actions (which the filter keeps), both as arcs; the prediction is exact for a target whose
speed and turn rate hold over the delay. Under bearing noise the margin widens by ``noise_sigmas``
standard deviations of the sensor's bearing noise. Neither makes a guarantee under noise: a noisy
measurement can say "inside" for a target just outside.

Why a margin: the robots move on arcs over a control period dt, so the first-order prediction of h
errs by O(dt^2); ``margin`` (rad) absorbs that. ``DEFAULT_RATE`` and ``DEFAULT_MARGIN`` were chosen
on random actions through the filter (``tests/env/test_safety.py``): with them no robot with the target
in view loses it on targets within the feasibility condition (:meth:`FovSafetyFilter.feasible_speed`).

Faces: :class:`SafetyFilteredPolicy` wraps any ``predict()`` policy (an expert, a learned model) and is
recognised by the rollout loop, which records ``filter_active`` and ``filter_infeasible``;
:mod:`enclose_env.envs.safety_wrappers` wraps the SB3 VecEnv and the PettingZoo ParallelEnv so that
learners train through it (shielded RL: the learner's proposed action is what it learns from, the
filtered one is what the robots execute).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from enclose_env._layout import (
    O_BEARING,
    O_RANGE,
    O_TARGET_COS_HEADING,
    O_TARGET_FX,
    O_TARGET_FY,
    O_TARGET_SIN_HEADING,
    O_TARGET_AGE,
    O_TARGET_OMEGA,
    O_TARGET_OMEGADOT,
    O_TARGET_V,
    O_TARGET_VDOT,
    O_TARGET_VISIBLE,
)
from enclose_env.config import EnvConfig
from enclose_env.dynamics import arc_step
from enclose_env.geometry import camera_angles
from enclose_env.sensing import usable_half_angle_scalar
from enclose_env.util.compiled import njit_cached

#: the class-K rate (1/s): h may fall at most as fast as rate * h
DEFAULT_RATE = 2.0
#: rad kept free inside the usable half-angle for the discretisation error of one control period
DEFAULT_MARGIN = math.radians(1.0)
#: standard deviations of the camera's bearing noise added to the margin
DEFAULT_NOISE_SIGMAS = 2.0
#: the largest rate: rate * dt must stay below 1 (above it the discrete barrier overshoots)
MAX_RATE = 100.0


@dataclass(frozen=True)
class FilterResult:
    """What :meth:`FovSafetyFilter.filter` returns: ``actions`` (same shape as the proposal, clipped to
    [-1, 1]), ``active`` (rows whose action the filter changed), ``infeasible`` (rows where no action
    meets the constraint) and ``barrier`` h (rad), each with the proposal's leading shape."""

    actions: np.ndarray
    active: np.ndarray
    infeasible: np.ndarray
    barrier: np.ndarray


class FovSafetyFilter:
    """A batched CBF filter for every robot of a team configured by ``cfg`` (an :class:`EnvConfig`).

    ``rate`` (1/s, in (0, MAX_RATE], with rate * dt < 1) and ``margin`` (rad, in [0, usable half-angle))
    tune it (module docstring); ``noise_sigmas`` widens the margin by that many standard deviations of
    the camera's bearing noise (``cfg.bearing_noise_std``, the sensor's specification). With a
    measurement delay (``cfg.latency_steps``) the filter keeps the robot's last executed actions and
    predicts the present geometry from the delayed measurement (:meth:`reset` clears that memory for
    the envs that restart). One compiled loop over every robot of every env."""

    def __init__(self, cfg: EnvConfig, rate: float = DEFAULT_RATE, margin: float = DEFAULT_MARGIN,
                 noise_sigmas: float = DEFAULT_NOISE_SIGMAS):
        if not isinstance(cfg, EnvConfig):
            raise TypeError(f"cfg must be an EnvConfig, got {type(cfg).__name__}")
        rate, margin = float(rate), float(margin)
        if not (math.isfinite(rate) and 0.0 < rate <= MAX_RATE and rate * cfg.dt < 1.0):
            raise ValueError(f"safety filter rate = {rate!r} is outside the allowed range (0, {min(MAX_RATE, 1.0 / cfg.dt):g}) 1/s "
                             f"(rate * dt must stay below 1; dt = {cfg.dt:g} s)")
        smallest = float(np.min(cfg.fov_half_angles))
        if not (math.isfinite(margin) and 0.0 <= margin < smallest):
            raise ValueError(f"safety filter margin = {margin!r} is outside the allowed range [0, {smallest:.4g}) rad "
                             f"(below the smallest FOV half-angle)")
        ns = float(noise_sigmas)
        if not (math.isfinite(ns) and 0.0 <= ns <= 10.0):
            raise ValueError(f"safety filter noise_sigmas = {noise_sigmas!r} is outside the allowed range [0, 10]")
        self.cfg, self.rate, self.margin, self.noise_sigmas = cfg, rate, margin, ns
        #: the margin the filter keeps: ``margin`` plus noise_sigmas bearing-noise standard deviations
        self.effective_margin = margin + ns * float(cfg.bearing_noise_std)
        self.N = cfg.n_robots
        #: the executed actions the delayed measurements have not seen yet: (rows, latency_steps, 2),
        #: newest last; allocated at the first filter call
        self.history: np.ndarray | None = None
        self._hist_len = int(cfg.latency_steps)
        self.camera = camera_angles(cfg.angles, cfg.camera_offsets)  # (N,) camera axis from the heading
        self.beta_max = cfg.fov_half_angles  # (N,)
        self.v_max = cfg.max_speeds  # (N,)
        self.w_max = cfg.max_turn_rates  # (N,)
        self.scale = cfg.observation_scale
        self.target_radius = float(cfg.target_radius)
        from enclose_env.core import TARGET_AGE_SCALE

        # what the compiled rows read, built once: (N, 5) camera, beta_max, v_max, omega_max, d_0, and
        # the scalars R, observation scale, margin, rate, dt, age scale / dt
        self._rtab = np.ascontiguousarray(np.column_stack(
            [self.camera, self.beta_max, self.v_max, self.w_max, cfg.radii]), dtype=np.float64)
        self._par = np.array([self.target_radius, self.scale, self.effective_margin, self.rate, cfg.dt,
                              TARGET_AGE_SCALE / cfg.dt], dtype=np.float64)

    # ------------------------------------------------------------------ the condition
    def feasible_speed(self, r: float | np.ndarray) -> np.ndarray:
        """The largest target speed (m/s) at range ``r`` for which the constraint can always be met
        (``r`` a scalar, or (..., N) one per robot): omega_max >= v_T (1 / r + u'(r)) with h >= 0. A
        sufficient condition: the robot can turn its camera as fast as the target can move it,
        whatever its own speed."""
        r = np.asarray(r, dtype=float)
        return self.w_max / (1.0 / r + self._du_dr(r))

    def min_range(self, target_speed: float | np.ndarray = 0.0) -> np.ndarray:
        """(N,) the range (m) the filter keeps each robot beyond: the larger of twice the distance robot
        and target can close in one control period (nearer, one step could carry the robot past the
        target and flip the bearing) and twice the range v_T / omega_max at which the line of sight
        turns as fast as the robot can (nearer, no turn keeps the target), capped at half the robot's
        formation radius so that it never fights the formation."""
        v, vm, wm, d0 = np.broadcast_arrays(np.asarray(target_speed, dtype=np.float64), self.v_max, self.w_max,
                                            self.cfg.radii)
        out = np.empty(v.shape)
        _range_floor_all(*(np.ascontiguousarray(x).reshape(-1) for x in (vm, v, wm, d0)), self.cfg.dt, out.reshape(-1))
        return out

    def _du_dr(self, r: np.ndarray) -> np.ndarray:
        """d u / d r of the usable half-angle u = beta_max - asin(R / r) (:func:`_usable_slope`)."""
        r = np.asarray(r, dtype=np.float64)
        flat = np.ascontiguousarray(r.reshape(-1))
        out = np.empty_like(flat)
        _usable_slope_all(self.target_radius, flat, out)
        return out.reshape(r.shape)

    # ------------------------------------------------------------------ the filter

    def reset(self, env_mask=None) -> None:
        """Forget the executed actions of the envs in ``env_mask`` (B,) bool (all by default): they
        restart, and their robots' measurement history with them."""
        if self.history is None:
            return
        if env_mask is None:
            self.history[:] = 0.0
        else:
            m = np.repeat(np.asarray(env_mask, dtype=bool), self.N)
            if m.shape[0] != self.history.shape[0]:
                raise ValueError(f"env_mask must have {self.history.shape[0] // self.N} entries, got {m.shape[0] // self.N}")
            self.history[m] = 0.0

    def _history(self, rows: int) -> np.ndarray:
        if self.history is None or self.history.shape[0] != rows:
            self.history = np.zeros((rows, max(self._hist_len, 1), 2))
        return self.history

    def _rows(self, obs: np.ndarray) -> np.ndarray:
        o = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]), dtype=np.float32)
        if o.shape[0] % self.N:
            raise ValueError(f"the rows ({o.shape[0]}) must be a multiple of n_robots = {self.N}")
        return o

    def constraint(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constraints G . a + C >= 0 on the normalised action from observations (B, N, D):
        G (B, N, 3, 2), C (B, N, 3), one row each for the two sides of the FOV (h+ = u - beta - margin,
        h- = u + beta - margin) and the range (h_r = r - r_min, see :meth:`min_range`), C = b + rate h;
        and the FOV barrier h = min(h+, h-) (B, N). Robots that do not see the target get none (G = 0,
        C = 1). The same compiled rows as :meth:`filter`."""
        lead = obs.shape[:-1]
        o = self._rows(np.asarray(obs))
        G = np.empty((o.shape[0], 3, 2))
        C = np.empty((o.shape[0], 3))
        h = np.empty(o.shape[0])
        # a query: the executed actions are read, never reallocated (a batch of another size sees none)
        hist = self.history if self.history is not None and self.history.shape[0] == o.shape[0] \
            else np.zeros((o.shape[0], max(self._hist_len, 1), 2))
        _constraints_all(o, self.N, self._rtab, self._par, hist, self._hist_len, G, C, h)
        return G.reshape(lead + (3, 2)), C.reshape(lead + (3,)), h.reshape(lead)

    def filter(self, obs, actions) -> FilterResult:
        """Filter ``actions`` (B * N, 2) or (B, N, 2) proposed on observations (B * N, D) or (B, N, D)
        (rows env-major: row b * N + i is robot i of env b). Returns a :class:`FilterResult`.
        One compiled loop over the rows: no Python loop over envs or robots."""
        o = np.asarray(obs)
        a_in = np.asarray(actions, dtype=np.float64)
        lead = a_in.shape[:-1]
        if a_in.shape[-1:] != (2,) or o.ndim not in (2, 3) or o.shape[:-1] != lead:
            raise ValueError(f"actions {a_in.shape} and observations {o.shape} must be (B * N, 2) and (B * N, D), "
                             f"or (B, N, 2) and (B, N, D)")
        rows = self._rows(o)
        a = np.clip(a_in.reshape(-1, 2), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions contain NaN or inf; every action must be a finite number in [-1, 1]")
        M = rows.shape[0]
        out = np.empty((M, 2))
        active = np.empty(M, dtype=np.bool_)
        infeasible = np.empty(M, dtype=np.bool_)
        h = np.empty(M)
        _filter_all(rows, a, self.N, self._rtab, self._par, self._history(M), self._hist_len,
                    out, active, infeasible, h)
        return FilterResult(out.reshape(a_in.shape), active.reshape(lead), infeasible.reshape(lead), h.reshape(lead))


# ---------------------------------------------------------------------------------------- compiled rows
@njit_cached(nogil=True, inline="always")
def _range_floor(v_max, v_t, w_max, dt, d0):
    """:meth:`FovSafetyFilter.min_range` of one robot: max(2 (v_max + |v_T|) dt, 2 |v_T| / omega_max),
    at most d_0 / 2."""
    return min(max(2.0 * (v_max + abs(v_t)) * dt, 2.0 * abs(v_t) / w_max), 0.5 * d0)


@njit_cached(nogil=True)
def _range_floor_all(v_max, v_t, w_max, d0, dt, out):
    for k in range(out.shape[0]):
        out[k] = _range_floor(v_max[k], v_t[k], w_max[k], dt, d0[k])


@njit_cached(nogil=True, inline="always")
def _usable_slope(R, r):
    """d/dr of :func:`enclose_env.sensing.usable_half_angle_scalar`: R / (r^2 sqrt(1 - (R / r)^2)); 0 for
    R = 0 and inside the target."""
    if R <= 0.0:
        return 0.0
    q = min(R / max(r, 1e-12), 1.0)
    if q >= 1.0 - 1e-9:
        return 0.0
    return q / max(r, 1e-12) / math.sqrt(max(1.0 - q * q, 1e-18))


@njit_cached(nogil=True)
def _usable_slope_all(R, r, out):
    for k in range(r.shape[0]):
        out[k] = _usable_slope(R, r[k])


@njit_cached(nogil=True)
def _predict(fx, fy, ch, sh, v_t, w_t, a_t, b_t, hist, n, v_max, w_max, dt):
    """The target's position (fx, fy) and heading (cos, sin) in the robot's frame now, from a measurement
    ``n`` steps old: in the frame of the robot when it measured, the target runs on with its measured
    speed and turn rate (v_T, omega_T, changing at their measured rates a_T, b_T) and the robot with
    its own executed actions (``hist``, newest last), both as arcs (:func:`enclose_env.dynamics.arc_step`)."""
    xt, yt, pt = fx, fy, math.atan2(sh, ch)
    xr, yr, pr = 0.0, 0.0, 0.0
    H = hist.shape[0]
    for k in range(n):
        j = H - n + k
        tm = (k + 0.5) * dt  # the step's midpoint
        xt, yt, pt, _, _ = arc_step(xt, yt, pt, v_t + a_t * tm, w_t + b_t * tm, dt)
        xr, yr, pr, _, _ = arc_step(xr, yr, pr, hist[j, 0] * v_max, hist[j, 1] * w_max, dt)
    dx, dy = xt - xr, yt - yr
    c, s = math.cos(pr), math.sin(pr)
    return c * dx + s * dy, -s * dx + c * dy, math.cos(pt - pr), math.sin(pt - pr)


@njit_cached(nogil=True, inline="always")
def _constraints_row(o, rc, par, hist, hist_len, G, C):
    """Robot row ``o`` (its observation) with constants ``rc`` (camera, beta_max, v_max, omega_max, d_0),
    ``par`` (R, observation scale, margin, rate, dt, age scale / dt) and its executed actions ``hist``:
    fills G (3, 2) and C (3,), returns h. Without a delay no transcendental function runs: the
    target's direction and heading come as cosines and sines in the observation."""
    R, scale, margin, rate, dt = par[0], par[1], par[2], par[3], par[4]
    cam, beta_max, v_max, w_max, d0 = rc[0], rc[1], rc[2], rc[3], rc[4]
    beta = float(o[O_BEARING]) * math.pi
    r = float(o[O_RANGE]) * scale
    fx, fy = float(o[O_TARGET_FX]) * scale, float(o[O_TARGET_FY]) * scale
    ch, sh = float(o[O_TARGET_COS_HEADING]), float(o[O_TARGET_SIN_HEADING])
    v_t = float(o[O_TARGET_V]) * v_max
    if hist_len > 0:  # a delayed measurement: predict the present from the robot's own actions since
        n = min(int(round(float(o[O_TARGET_AGE]) * par[5])), hist_len)
        if n > 0:
            fx, fy, ch, sh = _predict(fx, fy, ch, sh, v_t, float(o[O_TARGET_OMEGA]) * w_max,
                                      float(o[O_TARGET_VDOT]) * v_max, float(o[O_TARGET_OMEGADOT]) * w_max,
                                      hist, n, v_max, w_max, dt)
            r = math.hypot(fx, fy)
            beta = math.atan2(fy, fx) - cam
            beta = (beta + math.pi) % (2.0 * math.pi) - math.pi
    f = math.hypot(fx, fy)
    if f > 1e-9:  # the target's direction alpha = beta + camera in the robot frame
        ca, sa = fx / f, fy / f
    else:
        ca, sa = math.cos(beta + cam), math.sin(beta + cam)
    r = max(r, 1e-6)
    cg, sg = ch * ca + sh * sa, sh * ca - ch * sa  # gamma = psi - alpha, the heading off the line of sight
    du = _usable_slope(R, r)
    u = usable_half_angle_scalar(beta_max, R, r) - margin
    rg0 = -v_max * ca  # r_dot's gradient (rg0, 0) and free term
    rf = v_t * cg
    bg0, bg1 = v_max * sa / r, -w_max  # beta_dot's gradient and free term
    bf = v_t * sg / r
    h_up, h_lo = u - beta, u + beta
    r_min = _range_floor(v_max, v_t, w_max, dt, d0)
    if float(o[O_TARGET_VISIBLE]) > 0.5:
        G[0, 0], G[0, 1] = du * rg0 - bg0, -bg1
        G[1, 0], G[1, 1] = du * rg0 + bg0, bg1
        G[2, 0], G[2, 1] = rg0, 0.0
        C[0] = du * rf - bf + rate * h_up
        C[1] = du * rf + bf + rate * h_lo
        C[2] = rf + rate * (r - r_min)
    else:  # a held measurement: no constraint (the policy's own recovery acts)
        for j in range(3):
            G[j, 0], G[j, 1], C[j] = 0.0, 0.0, 1.0
    return min(h_up, h_lo)


@njit_cached(nogil=True)
def _constraints_all(obs, n_robots, rtab, par, hist, hist_len, G, C, h):
    for m in range(obs.shape[0]):
        h[m] = _constraints_row(obs[m], rtab[m % n_robots], par, hist[m], hist_len, G[m], C[m])


@njit_cached(nogil=True)
def _feasible(n, d, L, x0, x1, tol):
    for j in range(L):
        if n[j, 0] * n[j, 0] + n[j, 1] * n[j, 1] <= 1e-24:
            continue
        if n[j, 0] * x0 + n[j, 1] * x1 + d[j] < -tol * (1.0 + abs(d[j])):
            return False
    return True


@njit_cached(nogil=True)
def _project_row(a0, a1, G, C, tol, out, n, d):
    """The projection of (a0, a1) onto {x in [-1, 1]^2 : G_j . x + C_j >= 0} (see
    :func:`project_box_polygon`) into ``out`` (2,); returns (active, infeasible)."""
    J = C.shape[0]
    ok = True
    for j in range(J):
        if G[j, 0] * a0 + G[j, 1] * a1 + C[j] < 0.0:
            ok = False
            break
    if ok:
        out[0], out[1] = a0, a1
        return False, False
    L = J + 4  # n (>= L, 2) and d (>= L,): the caller's scratch
    for j in range(J):
        n[j, 0], n[j, 1], d[j] = G[j, 0], G[j, 1], C[j]
    for k in range(4):  # the box: +-x0 + 1 >= 0, +-x1 + 1 >= 0
        n[J + k, 0] = (1.0 if k == 0 else -1.0) if k < 2 else 0.0
        n[J + k, 1] = 0.0 if k < 2 else (1.0 if k == 2 else -1.0)
        d[J + k] = 1.0
    best, bx0, bx1 = np.inf, 0.0, 0.0
    for p in range(L):
        nn = n[p, 0] * n[p, 0] + n[p, 1] * n[p, 1]
        if nn <= 1e-24:
            continue
        for q in range(p, L):
            if q == p:  # the projection onto line p
                t = (n[p, 0] * a0 + n[p, 1] * a1 + d[p]) / nn
                x0, x1 = a0 - t * n[p, 0], a1 - t * n[p, 1]
            else:  # the corner of lines p and q
                mm = n[q, 0] * n[q, 0] + n[q, 1] * n[q, 1]
                det = n[p, 0] * n[q, 1] - n[p, 1] * n[q, 0]
                if mm <= 1e-24 or abs(det) <= 1e-12 * math.sqrt(nn * mm):
                    continue
                x0 = (-d[p] * n[q, 1] + d[q] * n[p, 1]) / det
                x1 = (-d[q] * n[p, 0] + d[p] * n[q, 0]) / det
            if not (math.isfinite(x0) and math.isfinite(x1)):
                continue
            if _feasible(n, d, L, x0, x1, tol):
                dist = (x0 - a0) ** 2 + (x1 - a1) ** 2
                if dist < best:
                    best, bx0, bx1 = dist, x0, x1
    if best < np.inf:
        out[0], out[1] = min(max(bx0, -1.0), 1.0), min(max(bx1, -1.0), 1.0)
        return True, False
    out[0], out[1] = a0, a1  # an empty polygon: the proposal, unchanged
    return True, True


@njit_cached(nogil=True)
def _filter_row(a0, a1, G, C, out, n, d):
    """Both FOV sides and the range; where no action meets all three, the FOV sides alone (the target
    in view comes first); where none meets those either, the policy's own action. Returns (active,
    infeasible): infeasible when no action keeps the target in the FOV (``filter_infeasible``)."""
    active, infeasible = _project_row(a0, a1, G, C, 1e-9, out, n, d)
    if infeasible:  # the range floor cannot be kept with the FOV: the FOV alone
        active, infeasible = _project_row(a0, a1, G[:2], C[:2], 1e-9, out, n, d)
        active = active and not infeasible
    return active, infeasible


@njit_cached(nogil=True)
def _filter_all(obs, a, n_robots, rtab, par, hist, hist_len, out, active, infeasible, h):
    G = np.empty((3, 2))
    C = np.empty(3)
    n = np.empty((7, 2))
    d = np.empty(7)
    for m in range(obs.shape[0]):
        h[m] = _constraints_row(obs[m], rtab[m % n_robots], par, hist[m], hist_len, G, C)
        a0, a1 = a[m, 0], a[m, 1]
        if (G[0, 0] * a0 + G[0, 1] * a1 + C[0] >= 0.0 and G[1, 0] * a0 + G[1, 1] * a1 + C[1] >= 0.0
                and G[2, 0] * a0 + G[2, 1] * a1 + C[2] >= 0.0):  # the common case: nothing to change
            out[m, 0], out[m, 1] = a0, a1
            active[m], infeasible[m] = False, False
        else:
            active[m], infeasible[m] = _filter_row(a0, a1, G, C, out[m], n, d)
        if hist_len > 0:  # what the robot executes now, for the next predictions
            for j in range(hist.shape[1] - 1):
                hist[m, j, 0], hist[m, j, 1] = hist[m, j + 1, 0], hist[m, j + 1, 1]
            hist[m, -1, 0], hist[m, -1, 1] = out[m, 0], out[m, 1]


@njit_cached(nogil=True)
def _project_all(a, G, C, tol, out, active, infeasible):
    n = np.empty((G.shape[1] + 4, 2))
    d = np.empty(G.shape[1] + 4)
    for m in range(a.shape[0]):
        active[m], infeasible[m] = _project_row(a[m, 0], a[m, 1], G[m], C[m], tol, out[m], n, d)


def project_box_polygon(a: np.ndarray, G: np.ndarray, C: np.ndarray, tol: float = 1e-9):
    """The Euclidean projection of each row of ``a`` (..., 2), inside [-1, 1]^2, onto the polygon
    {x in [-1, 1]^2 : G_j . x + C_j >= 0 for every j} (G (..., J, 2), C (..., J)).

    Exact, by enumeration of the active sets of a 2-D quadratic programme: the minimiser is ``a``
    itself, its projection onto one constraint line, or the corner of two lines (the box's four
    edges included), so the nearest feasible of these 1 + L + L (L - 1) / 2 points (L = J + 4) is it;
    the enumeration runs only on rows whose proposal breaks a constraint. Returns (x, active,
    infeasible): rows where ``a`` is feasible come back unchanged (active False); where the polygon is
    empty, unchanged too, with infeasible True (and active True)."""
    lead = a.shape[:-1]
    J = G.shape[-2]
    a2 = np.ascontiguousarray(a.reshape(-1, 2), dtype=np.float64)
    M = a2.shape[0]
    out = np.empty((M, 2))
    active = np.empty(M, dtype=np.bool_)
    infeasible = np.empty(M, dtype=np.bool_)
    _project_all(a2, np.ascontiguousarray(G.reshape(M, J, 2), dtype=np.float64),
                 np.ascontiguousarray(C.reshape(M, J), dtype=np.float64), float(tol), out, active, infeasible)
    return out.reshape(lead + (2,)), active.reshape(lead), infeasible.reshape(lead)


class SafetyFilteredPolicy:
    """Any ``predict()`` policy with its actions passed through a :class:`FovSafetyFilter`.

    ``safety_filter``: a filter, or None to build one (with ``rate`` and ``margin``) from the core's
    config at every ``reset(core, env_mask)`` (a policy loaded from a file does not know the team it
    will drive until then). ``predict(obs)`` on (B * N, D) rows returns the filtered actions;
    :attr:`last` holds the latest :class:`FilterResult` (the rollout loop records its ``active`` and
    ``infeasible`` flags); ``reset`` is passed on. The wrapped policy is :attr:`inner`."""

    def __init__(self, policy: Any, safety_filter: FovSafetyFilter | None = None, *, rate: float = DEFAULT_RATE,
                 margin: float = DEFAULT_MARGIN):
        self.inner = policy
        self.safety_filter = safety_filter
        self._settings = (safety_filter.rate, safety_filter.margin) if safety_filter is not None else (float(rate), float(margin))
        if safety_filter is None:
            FovSafetyFilter(EnvConfig(), *self._settings)  # the settings' ranges, checked now
        self.last: FilterResult | None = None
        self.name = f"{getattr(policy, 'name', type(policy).__name__)}+safety-filter"

    def reset(self, core=None, env_mask=None) -> None:
        if core is not None and (self.safety_filter is None or self.safety_filter.cfg != core.cfg):
            self.safety_filter = FovSafetyFilter(core.cfg, *self._settings)
        elif self.safety_filter is not None:
            self.safety_filter.reset(env_mask)  # the restarting envs' executed actions are forgotten
        if callable(getattr(self.inner, "reset", None)):
            self.inner.reset(core, env_mask)

    def __getattr__(self, name: str):  # fallbacks, plans_made, ... of the wrapped policy
        if name.startswith("_") or name in ("inner", "safety_filter", "last", "name"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.safety_filter is None:
            raise RuntimeError("the safety filter is built at reset(core); call reset first")
        if state is None and episode_start is None:
            act, state = self.inner.predict(observation, deterministic=deterministic)
        else:
            act, state = self.inner.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        obs = np.asarray(observation)
        a = np.asarray(act, dtype=np.float64).reshape(obs.shape[:-1] + (2,))
        self.last = self.safety_filter.filter(obs, a)
        return self.last.actions.astype(np.float32), state
