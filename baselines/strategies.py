"""The paper's four formation strategies and their combination (Section IV), as formation plans.

=================  ======  ==================================================================
strategy           online  what it adapts
=================  ======  ==================================================================
constant-scale     yes     d_i = d_c = 1/kappa_L for all t (eq. 22, 33); needs kappa_t_max only
variable-scale     no      d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36); whole future v_t, omega_t
constant-angles    yes     theta_i = theta_ci (eq. 37-38); needs the signed curvature range only
variable-angles    no      theta_ri(t) = theta_gi(t), Gaussian-based (eq. 39-42); whole future
combined           no      scale and angles together (eq. 43, reading documented in make_combined)
=================  ======  ==================================================================

Every plan is a :class:`baselines.plan.FormationPlan` evaluable at any time t (analytic sums of
Gaussians with exact derivatives, or constants), whose ``meta`` says what was chosen. Arbitrary
polar shapes (per-robot d_0i, theta_0i, Conclusion): scale strategies scale the whole shape,
d_i(t) = (d_0i / max_j d_0j) / kappa(t), so kappa is the inverse scale of the farthest robot and the
worst case applies to all robots; angle strategies keep every d_0i.
"""

from __future__ import annotations

import math
import threading
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from enclose_env.config import EnvConfig
from enclose_env.geometry import wrap_angle
from enclose_env.references import FormationState, compute_references
from enclose_env.target import TargetMotion

from . import constraints as C
from .constraints import InfeasiblePlanError
from .plan import ConstantFormationPlan, FormationPlan

__all__ = [
    "ONLINE",
    "STRATEGIES",
    "GaussianFormationPlan",
    "GaussianSum",
    "InfeasiblePlanError",
    "make_combined",
    "make_constant_angles",
    "make_constant_scale",
    "make_plan",
    "make_variable_angles",
    "make_variable_scale",
    "plan_for_config",
    "variable_scale_plan",
]

STRATEGIES = ("constant-scale", "variable-scale", "constant-angles", "variable-angles", "combined")
ONLINE = {
    "constant-scale": True,
    "variable-scale": False,
    "constant-angles": True,
    "variable-angles": False,
    "combined": False,
}


# ---------------------------------------------------------------------- input checks
def _check_inputs(strategy, target, radii, angles, beta, kappa_max, target_radius, rr, rt, alpha, margin):
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy = {strategy!r} is not one of {list(STRATEGIES)}")
    angles = np.asarray(angles, dtype=float).ravel()
    if angles.size < 1:
        raise ValueError("formation_angles must hold at least one angle")
    if not np.all(np.isfinite(angles)) or np.any(np.abs(angles) > math.pi + 1e-12):
        raise ValueError(f"formation_angles must be finite and in [-pi, pi], got {angles.tolist()!r}")
    radii = np.broadcast_to(np.asarray(radii, dtype=float), angles.shape).astype(float)
    if not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError(f"formation_radii must be finite and > 0, got {radii.tolist()!r}")
    if not (0 < float(beta) < math.pi):
        raise ValueError(f"fov_half_angle = {beta!r} is outside the allowed range (0, pi)")
    if not (0 <= float(margin) < float(beta)):
        raise ValueError(f"fov_margin = {margin!r} is outside the allowed range [0, fov_half_angle = {beta!r})")
    for name, val in (("target_radius", target_radius), ("robot_safety_radius", rr),
                      ("target_safety_radius", rt)):
        if not (math.isfinite(float(val)) and float(val) >= 0):
            raise ValueError(f"{name} = {val!r} is outside the allowed range [0, inf)")
    if target_radius > 0 and target_radius >= float(radii.min()):
        raise ValueError(
            f"target_radius = {target_radius!r} must be smaller than every formation radius (min {float(radii.min())!r})"
        )
    if not (0.0 <= float(alpha) <= 1.0):
        raise ValueError(f"alpha = {alpha!r} is outside the allowed range [0, 1]")
    if kappa_max is not None and not (math.isfinite(float(kappa_max)) and float(kappa_max) >= 0):
        raise ValueError(f"kappa_max = {kappa_max!r} is outside the allowed range [0, inf)")
    if target is None:
        if not ONLINE[strategy]:
            raise ValueError(
                f"strategy {strategy!r} is offline: it needs the target's whole future motion (Section IV-G); "
                f"pass target (online strategies: {[s for s in STRATEGIES if ONLINE[s]]})"
            )
        if kappa_max is None:
            raise ValueError(f"strategy {strategy!r} without a target needs kappa_max (the curvature bound)")
    return radii, angles


#: target states memoised during one make_plan call (the combined strategy asks for the same
#: samples and centres many times); per thread, and cleared when the call returns, so a target
#: changed in place between calls is never served stale values
_LOCAL = threading.local()


def _evaluate(target: TargetMotion, times: np.ndarray):
    """target.evaluate(times), memoised within one make_plan call."""
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        return target.evaluate(times)
    times = np.ascontiguousarray(times, dtype=float)
    key = (id(target), times.size, hash(times.tobytes()))
    st = cache.get(key)
    if st is None:
        st = cache[key] = target.evaluate(times)
    return st


def _target_samples(target: TargetMotion, times):
    t = target.t if times is None else np.asarray(times, dtype=float).ravel()
    if t.size < 2 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise ValueError("times must be a finite, strictly increasing array of at least 2 samples")
    st = _evaluate(target, t)
    if np.any(st.v < 0):
        k = int(np.flatnonzero(st.v < 0)[0])
        raise ValueError(f"target speed v_t = {st.v[k]!r} < 0 at t = {t[k]!r}: the planner needs v_t >= 0")
    spin = (st.v <= 0) & (st.omega != 0)
    return t, st, spin


def _base_meta(strategy, radii, angles, beta, margin, target_radius, rr, rt, kappa_max):
    return {
        "strategy": strategy,
        "online": ONLINE[strategy],
        "fov_half_angle": float(beta),
        "fov_margin": float(margin),
        "d0": float(np.max(radii)),
        "formation_radii": [float(x) for x in radii],
        "n_robots": int(angles.size),
        "theta0": [float(x) for x in angles],
        "camera_angle": [float(x) for x in wrap_angle(angles + math.pi)],
        "target_radius": float(target_radius),
        "robot_safety_radius": float(rr),
        "target_safety_radius": float(rt),
        "kappa_t_max": None if kappa_max is None else float(kappa_max),
    }


def _curvature_between(target: TargetMotion, t: np.ndarray) -> np.ndarray:
    """The extreme signed curvatures of the target inside every interval of ``t`` (its C1
    interpolation can turn more sharply between samples than at them): 5 points per interval, then a
    vectorised golden-section refinement around the best one, in the intervals that can hold the
    global maximum or minimum. Returns candidate extremes (their max and min are the range)."""
    h = np.diff(t)  # (T-1,)
    f = np.linspace(0.0, 1.0, 5)
    tt = t[:-1, None] + f * h[:, None]  # (T-1, 5)

    def kap(x):
        v, w = target.velocities(x)
        spin = (v <= 0) & (w != 0)
        if np.any(spin):
            raise InfeasiblePlanError("planner", "the target turns on the spot (v_t = 0, omega_t != 0) "
                                      "between samples: unbounded curvature", times=x[spin])
        return C.signed_curvature(np.maximum(v, 0.0), w)

    k = kap(tt)
    out = []
    for sign in (1.0, -1.0):
        best = np.max(sign * k, axis=1)  # (T-1,)
        top = float(np.max(best))
        # only the global extremes matter: refine the intervals whose samples come within 1 % of it
        rows = np.flatnonzero(best >= top - 0.01 * abs(top) - 1e-12)
        kr, tr = k[rows], tt[rows]
        j = np.argmax(sign * kr, axis=1)
        r = np.arange(rows.size)
        a = tr[r, np.maximum(j - 1, 0)]
        b = tr[r, np.minimum(j + 1, 4)]
        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        f1, f2 = sign * kap(x1), sign * kap(x2)
        for _ in range(12):
            left = f1 >= f2  # the maximum lies in [a, x2]
            b = np.where(left, x2, b)
            a = np.where(left, a, x1)
            x1n = np.where(left, b - _GOLDEN * (b - a), x2)
            x2n = np.where(left, x1, a + _GOLDEN * (b - a))
            fn = sign * kap(np.where(left, x1n, x2n))
            f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
            x1, x2 = x1n, x2n
        out.append(sign * np.maximum(np.maximum(f1, f2), sign * kr[r, j]))
    return np.concatenate(out)


def _curvature_range(target, times, kappa_max, kappa_min, strategy):
    """Signed curvature bounds (lo, hi) and the sampled curvature (or None when offline data absent)."""
    if target is not None:
        t, st, spin = _target_samples(target, times)
        if np.any(spin):
            raise InfeasiblePlanError(
                strategy, "the target turns on the spot (v_t = 0, omega_t != 0): unbounded curvature",
                times=t[spin],
            )
        k = C.signed_curvature(st.v, st.omega)
        # the range also covers the curvature between the samples (3 more points per interval),
        # where the target's C1 interpolation can turn slightly more sharply than at the samples
        cache = getattr(_LOCAL, "cache", None)
        key = ("between", id(target), t.size, hash(np.ascontiguousarray(t).tobytes()))
        kd = None if cache is None else cache.get(key)
        if kd is None:
            kd = _curvature_between(target, t)
            if cache is not None:
                cache[key] = kd
        lo, hi = float(min(np.min(k), np.min(kd))), float(max(np.max(k), np.max(kd)))
        if kappa_max is not None:
            kmax = float(kappa_max)
            ks = float(np.max(np.abs(k)))
            if ks > kmax * (1 + 1e-9):
                raise ValueError(
                    f"target curvature {ks:.6g} 1/m exceeds kappa_max = {kmax:.6g} 1/m (Assumption 1)"
                )
            # the bound, widened only by what the interpolation adds between the samples
            lo = min(-kmax if kappa_min is None else float(kappa_min), lo)
            hi = max(kmax, hi)
        return lo, hi, (t, st, k)
    kmax = float(kappa_max)
    lo = -kmax if kappa_min is None else float(kappa_min)
    if not lo <= kmax:
        raise ValueError(f"kappa_min = {kappa_min!r} must be <= kappa_max = {kappa_max!r}")
    return lo, kmax, None


# ---------------------------------------------------------------------- A: constant scale
def make_constant_scale(target: TargetMotion | None, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0, times: np.ndarray | None = None,
        kappa_min: float | None = None) -> ConstantFormationPlan:
    """Strategy A (Section IV-A): d_c = 1/kappa_L (eq. 33) with kappa_L of eq. 22 (eq. 44 with a size).

    Online: only the curvature bound kappa_t_max is needed. Collision avoidance (eq. 45) and the
    target size (kappa_U = sin(beta)/R) bound kappa_L from above; none left -> InfeasiblePlanError.
    """
    strategy = "constant-scale"
    lo, hi, _ = _curvature_range(target, times, kappa_max, kappa_min, strategy)
    kmax = max(abs(lo), abs(hi))
    kL = C.kappa_limit(kmax, beta, target_radius, fov_margin)
    meta = _base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                      target_safety_radius, kmax)
    if not math.isfinite(kL):
        raise InfeasiblePlanError(
            strategy,
            f"no scale keeps a target of radius {target_radius} m in view at curvature {kmax:.4g} 1/m "
            f"(needs 2 R kappa_t + cos(beta) <= 1, eq. 44)",
            formation_angles=angles,
        )
    dmax = float(np.max(radii))
    shape = radii / dmax
    lam_min, pairs = C.scale_collision_limit(radii, angles, robot_safety_radius, target_safety_radius)
    if kL == 0.0:
        # a straight-line target allows any scale (Section IV-A): keep the prescribed shape
        kL_used = 1.0 / dmax
    else:
        kL_used = kL
    # d_i = shape_i / kappa = lambda d_0i, so lambda = 1 / (kappa d0max) must be >= lam_min (eq. 45)
    if lam_min > 0 and 1.0 / (kL_used * dmax) < lam_min * (1 - 1e-12):
        robots = sorted({i for p in pairs for i in p}) if pairs else list(range(angles.size))
        raise InfeasiblePlanError(
            strategy,
            f"the FOV needs d_c <= {1 / kL_used:.4g} m but collision avoidance (eq. 45) needs "
            f"d >= {lam_min * dmax:.4g} m",
            robots=robots, formation_angles=angles,
        )
    d = shape / kL_used
    meta.update(kappa_L=float(kL), d_c=float(1.0 / kL_used), kappa_U=C.kappa_upper(beta - fov_margin, target_radius),
                theta_c=[float(x) for x in angles], a=0.0, c=None, feasible=True)
    return ConstantFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                 feasible=True, meta=meta, radii=d, angles=angles.copy())


# ---------------------------------------------------------------------- C: constant angles
def _angle_bounds(rho, radii, angles, beta, target_radius, fov_margin):
    usable = C.effective_fov(beta, target_radius, radii, fov_margin)  # (N,)
    return C.theta_bounds(rho, angles, usable)


def make_constant_angles(target: TargetMotion | None, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0, times: np.ndarray | None = None,
        kappa_min: float | None = None) -> ConstantFormationPlan:
    """Strategy C (Section IV-C): theta_ci closest to theta_0i inside [max_t theta_low, min_t theta_up]
    (eq. 37-38), d_i = d_0i.

    Online: the Case 4 bounds are monotone in rho = d_0 kappa_t, so their extremes over time are
    their values at the ends of the signed curvature range [kappa_min, kappa_max]; with a target
    that range is measured, without one it is [-kappa_max, kappa_max] (or [kappa_min, kappa_max]).
    """
    strategy = "constant-angles"
    lo, hi, samples = _curvature_range(target, times, kappa_max, kappa_min, strategy)
    meta = _base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                      target_safety_radius, max(abs(lo), abs(hi)))
    usable = C.effective_fov(beta, target_radius, radii, fov_margin)  # (N,)
    # the paper's eq. 27-28, 38 (reported; they need eq. 32 to hold) ...
    rho = np.array([[lo], [hi]]) * radii[None, :]  # (2, N): the bounds are monotone in rho
    low, up, exists = C.theta_bounds(rho, angles, usable)
    tmin, tmax = C.constant_angle_range(low, up)
    # ... and the exact solution of eq. 37 (the same where eq. 32 holds, also valid where it fails)
    # (_SLACK_C of slack; robots that have no solution with it are solved without it)
    thc, ok = C.exact_constant_angles(lo * radii, hi * radii, angles, usable - _SLACK_C)
    if not np.all(ok):
        thc2, ok2 = C.exact_constant_angles(lo * radii, hi * radii, angles, usable)
        thc, ok = np.where(ok, thc, thc2), ok | ok2
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        when = ()
        if samples is not None:  # the times at which those robots' unadapted slots lose the target
            t_s, st_s, _ = samples
            rigid = compute_references(st_s, FormationState.constant(radii, angles, t_s.size), angles)
            out = np.abs(rigid.bearing[:, bad]) > usable[bad]
            when = t_s[np.any(out, axis=1)]
        raise InfeasiblePlanError(
            strategy,
            "no constant angle keeps these robots' target in view (Case 4, eq. 27-28; checked exactly) "
            f"over the curvature range [{lo:.4g}, {hi:.4g}] 1/m; the times are those at which they lose "
            "it on their unadapted slots",
            robots=bad, times=when, formation_angles=angles,
        )
    if np.any(radii < target_safety_radius + robot_safety_radius):
        raise InfeasiblePlanError(strategy, "d_0i < R_t + R_r: robots collide with the target",
                                  robots=np.flatnonzero(radii < target_safety_radius + robot_safety_radius),
                                  formation_angles=angles)
    _, coll = C.angle_collision_pairs(thc[None, :], radii, robot_safety_radius)
    if coll:
        n = angles.size
        raise InfeasiblePlanError(
            strategy, "constant angles bring neighbouring robots closer than 2 R_r (eq. 46)",
            robots=sorted({i for i in coll} | {(i + 1) % n for i in coll}), formation_angles=angles,
        )
    moved = np.flatnonzero(np.abs(thc - angles) > 1e-8)
    kL = C.kappa_limit(max(abs(lo), abs(hi)), beta, target_radius, fov_margin)
    meta.update(kappa_L=float(kL), d_c=(float(1 / kL) if kL > 0 else None),
                theta_c=[float(x) for x in wrap_angle(thc)],
                theta_c_min=[float(x) if e else None for x, e in zip(tmin, exists.all(axis=0))],
                theta_c_max=[float(x) if e else None for x, e in zip(tmax, exists.all(axis=0))],
                moved_robots=[int(i) for i in moved],
                a=0.0, c=None, feasible=True)
    return ConstantFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                 feasible=True, meta=meta, radii=radii.copy(), angles=thc)


# ---------------------------------------------------------------------- Gaussian-based plans
@dataclass(frozen=True, eq=False)
class GaussianSum:
    """g(t) = sum_b w_b exp(-((t - b) / (c sqrt 2))^2) and its first two derivatives (eq. 34, 40).

    ``centers`` b = t_delta of eq. 35 and ``weights`` w_b (already holding a times the sampled
    bound term) are (M,); ``width`` is c > 0.
    """

    centers: np.ndarray
    weights: np.ndarray
    width: float

    def __call__(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        shape = t.shape
        t = t.ravel()
        b, w, c = self.centers, self.weights, float(self.width)
        inv = 1.0 / (c * c)
        m = b.size
        step = (b[-1] - b[0]) / (m - 1) if m > 1 else 0.0
        uniform = m > 2 and np.allclose(np.diff(b), step, rtol=1e-9, atol=1e-12)
        span = 10.0 * c  # exp(-50) ~ 2e-22: terms beyond are below rounding
        if uniform and 2 * span / step + 2 < m:
            # only the centres within 10 c of each time contribute: gather a band of them
            width = int(math.ceil(2 * span / step)) + 2
            j0 = np.floor((t - span - b[0]) / step).astype(np.int64)
            idx = j0[:, None] + np.arange(width)  # (T, W)
            valid = (idx >= 0) & (idx < m)
            idx = np.clip(idx, 0, m - 1)
            dt = t[:, None] - b[idx]
            e = np.where(valid, np.exp(-0.5 * inv * dt * dt), 0.0) * w[idx]
        else:
            dt = t[:, None] - b[None, :]
            e = np.exp(-0.5 * inv * dt * dt) * w
        f0 = e.sum(axis=1)
        m1 = np.einsum("ij,ij->i", e, dt)  # sum (t - b) G w
        m2 = np.einsum("ij,ij,ij->i", e, dt, dt)  # sum (t - b)^2 G w
        return f0.reshape(shape), (-inv * m1).reshape(shape), (inv * inv * m2 - inv * f0).reshape(shape)


@dataclass(frozen=True, eq=False)
class GaussianFormationPlan(FormationPlan):
    """d_i(t) = shape_i / kappa(t) with kappa = kappa_base + g_kappa(t) (eq. 34), and
    theta_i(t) = theta_0i + g_i(t) (eq. 40); a ``None`` part stays constant. Strategies B, D, combined."""

    shape: np.ndarray = None  # (N,) d_i = shape_i / kappa
    kappa_base: float = 1.0
    kappa_gauss: GaussianSum | None = None
    angle_gauss: tuple = ()  # N entries, GaussianSum or None

    def kappa(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.kappa_gauss is None:
            z = np.zeros_like(t)
            return z + self.kappa_base, z, z.copy()
        k0, k1, k2 = self.kappa_gauss(t)
        return self.kappa_base + k0, k1, k2

    def formation(self, t: ArrayLike) -> FormationState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k, k1, k2 = self.kappa(t)
        k, k1, k2 = k[:, None], k1[:, None], k2[:, None]
        s = np.asarray(self.shape, dtype=float)[None, :]
        d = s / k  # (T, N)
        ddot = -s * k1 / k**2
        dddot = s * (2.0 * k1 * k1 / k**3 - k2 / k**2)
        th0 = np.asarray(self.formation_angles, dtype=float)
        th = np.broadcast_to(th0, d.shape).copy()  # (T, N)
        thd = np.zeros_like(th)
        thdd = np.zeros_like(th)
        for i, g in enumerate(self.angle_gauss):
            if g is not None:
                g0, g1, g2 = g(t)
                th[:, i] += g0
                thd[:, i] = g1
                thdd[:, i] = g2
        return FormationState(d, ddot, dddot, th, thd, thdd)


# ---------------------------------------------------------------------- public entry point
def make_plan(
    strategy: str,
    target: TargetMotion | None,
    *,
    formation_radii: ArrayLike,
    formation_angles: ArrayLike,
    fov_half_angle: float,
    kappa_max: float | None = None,
    target_radius: float = 0.0,
    robot_safety_radius: float = 0.0,
    target_safety_radius: float = 0.0,
    alpha: float = 0.5,
    fov_margin: float = 0.0,
    times: np.ndarray | None = None,
    kappa_min: float | None = None,
) -> FormationPlan:
    """Plan the formation with one of :data:`STRATEGIES` (Section IV).

    ``target`` may be None for the online strategies (``ONLINE[strategy]``) when ``kappa_max``
    (the curvature bound of Assumption 1, 1/m) is given; ``kappa_min`` optionally gives a signed
    lower curvature bound (default -kappa_max). ``fov_margin`` (rad) plans with beta - margin
    (Section IV-E). ``times`` is the grid the offline strategies check the FOV on (default: the
    target's knots). ``alpha`` weights eq. 43 (combined only). Raises :class:`InfeasiblePlanError`
    when no plan satisfies the constraints, ``ValueError`` on bad input.
    """
    radii, angles = _check_inputs(strategy, target, formation_radii, formation_angles, fov_half_angle,
                                  kappa_max, target_radius, robot_safety_radius, target_safety_radius,
                                  alpha, fov_margin)
    kw = dict(kappa_max=kappa_max, target_radius=float(target_radius),
              robot_safety_radius=float(robot_safety_radius),
              target_safety_radius=float(target_safety_radius), fov_margin=float(fov_margin),
              times=times, kappa_min=kappa_min)
    t0 = _time.perf_counter()
    outer = getattr(_LOCAL, "cache", None)
    _LOCAL.cache = {} if outer is None else outer
    try:
        plan = _dispatch(strategy, target, radii, angles, float(fov_half_angle), float(alpha), times, kw)
    finally:
        _LOCAL.cache = outer
    plan.meta["solve_time_s"] = _time.perf_counter() - t0
    return plan


def _dispatch(strategy, target, radii, angles, fov_half_angle, alpha, times, kw):
    if not ONLINE[strategy]:
        # the offline plans are checked at every sample AND every midpoint, since controllers
        # evaluate references between samples (e.g. at t + dt/2)
        kw["times"] = _with_midpoints(target.t if times is None else np.asarray(times, dtype=float).ravel())
    if strategy == "constant-scale":
        return make_constant_scale(target, radii, angles, fov_half_angle, **kw)
    if strategy == "constant-angles":
        return make_constant_angles(target, radii, angles, fov_half_angle, **kw)
    if strategy == "variable-scale":
        return make_variable_scale(target, radii, angles, fov_half_angle, **kw)
    if strategy == "variable-angles":
        return make_variable_angles(target, radii, angles, fov_half_angle, **kw)
    return make_combined(target, radii, angles, fov_half_angle, alpha=alpha, **kw)


def _with_midpoints(t: np.ndarray) -> np.ndarray:
    out = np.empty(2 * t.size - 1)
    out[::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


def plan_for_config(cfg: EnvConfig, strategy: str, target: TargetMotion | None, **kw: Any) -> FormationPlan:
    """:func:`make_plan` with the formation, FOV, size and safety radii of an :class:`EnvConfig`."""
    args = dict(
        formation_radii=cfg.radii,
        formation_angles=cfg.angles,
        fov_half_angle=cfg.fov_half_angle,
        target_radius=cfg.target_radius,
        robot_safety_radius=cfg.robot_safety_radius,
        target_safety_radius=cfg.target_safety_radius,
    )
    if target is None and "kappa_max" not in kw and cfg.target == "random":
        args["kappa_max"] = cfg.random_kappa_max
    args.update(kw)
    return make_plan(strategy, target, **args)



# ---------------------------------------------------------------------- Gaussian machinery
#: number of Gaussian centres N_delta of eq. 35 (at most; fewer on short grids)
N_DELTA = 200
#: rad kept free by the optimised plans (B, D, combined) beyond the samples and midpoints they are
#: checked on, so that the continuous-time plan stays inside the FOV between them as well
_SLACK = 5e-5
#: the same for strategy C's constant angles: none, since C is exact for the target's whole curvature
#: range, including between the samples (the paper's theta_ci sit exactly on the FOV limit)
_SLACK_C = 0.0
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


class _Basis:
    """Sums of Gaussians at the centres t_delta (eq. 35) on a fixed sample grid, for many widths c.

    ``sums(W, c)`` gives S0, S1, S2 (value and first two time derivatives) of
    sum_b W[b] exp(-((t - b) / (c sqrt 2))^2) at the samples, for every column of W at once; the
    plan's parameter a only scales these, so one width costs one evaluation and any number of a
    values are then free.

    Centres: eq. 35 spaces N_delta + 1 of them over [t_i, t_f]. A sum of Gaussians over that
    interval alone is halved near its ends, which would make the plan move towards the nominal
    formation at the start and the end for no reason (and add a spurious ddot there). So the
    centres continue at the same spacing for half the horizon beyond each end, where the bound
    terms take the target's end values (the target's motion held); widths are limited to a quarter
    of the horizon, so the padding covers at least 2 c. On a uniform grid the centres are every
    m-th sample and the sums are convolutions done by FFT (kernel cut at 8 c, below 1e-13 of its
    peak); otherwise a dense matrix is used.
    """

    def __init__(self, t: np.ndarray, n_delta: int = N_DELTA):
        self.t = t
        T = t.size
        h = np.diff(t)
        dur = float(t[-1] - t[0])
        self.uniform = bool(np.allclose(h, h[0], rtol=1e-9, atol=1e-12))
        if self.uniform:
            self.h = dur / (T - 1)
            m = max(1, int(round((T - 1) / max(1, min(n_delta, T - 1)))))
            J = int(math.ceil(0.5 * (T - 1) / m))
            self.pad = J * m  # samples of padding on each side
            j = np.arange(-J, (T - 1) // m + J + 1)
            self.idx = self.pad + j * m  # positions in the padded grid
            self.centers = t[0] + self.h * (j * m)
            self.spacing = m * self.h
            self.n_delta = (T - 1) // m
        else:
            n = int(max(2, min(n_delta, T - 1)))
            self.spacing = dur / n
            self.n_delta = n
            J = int(math.ceil(0.5 * n))
            self.centers = t[0] + self.spacing * np.arange(-J, n + J + 1)
            self.mid = 0.5 * (t[0] + t[-1])
            self.D2 = (t[:, None] - self.centers[None, :]) ** 2  # (T, M)
            self.tm = t - self.mid
            self.bm = self.centers - self.mid

    def sums(self, W: np.ndarray, c: float):
        """W (M, K) -> S0, S1, S2 each (T, K)."""
        inv = 1.0 / (c * c)
        if self.uniform:
            T = self.t.size
            Tp = T + 2 * self.pad
            L = int(min(Tp - 1, math.ceil(8.0 * c / self.h)))
            tau = self.h * np.arange(-L, L + 1)
            g = np.exp(-0.5 * inv * tau * tau)
            kern = np.stack([g, -inv * tau * g, (inv * inv * tau * tau - inv) * g])  # (3, 2L+1)
            # only the padded samples within L of the horizon can reach it
            lo, hi = max(0, self.pad - L), min(Tp, self.pad + T + L)
            u = np.zeros((hi - lo, W.shape[1]))
            keep = (self.idx >= lo) & (self.idx < hi)
            u[self.idx[keep] - lo] = W[keep]
            n = (hi - lo) + 2 * L + 1
            nfft = 1 << (n - 1).bit_length()
            U = np.fft.rfft(u, nfft, axis=0)  # (F, K)
            Kf = np.fft.rfft(kern, nfft, axis=1)  # (3, F)
            full = np.fft.irfft(U[None, :, :] * Kf[:, :, None], nfft, axis=1)  # (3, nfft, K)
            start = L + self.pad - lo
            out = full[:, start:start + T, :]
            return out[0], out[1], out[2]
        g = np.exp(self.D2 * (-0.5 * inv))
        b = self.bm
        t = self.tm[:, None]
        cols = [np.stack([g @ w, g @ (b * w), g @ (b * b * w)], axis=1) for w in W.T]  # matvecs: fast
        p0, p1, p2 = (np.stack([c_[:, q] for c_ in cols], axis=1) for q in range(3))
        m1 = t * p0 - p1  # sum (t - b) G w
        m2 = t * t * p0 - 2.0 * t * p1 + p2  # sum (t - b)^2 G w
        return p0, -inv * m1, inv * inv * m2 - inv * p0

    def width_range(self) -> tuple[float, float]:
        return self.spacing, 0.25 * (self.t[-1] - self.t[0])


def _search_width(objective, lo: float, hi: float, n_grid: int = 9, n_refine: int = 5):
    """Maximise objective(c) over c in [lo, hi]: log grid, then golden section around the best."""
    cs = np.geomspace(lo, hi, n_grid)
    vals = [objective(float(c)) for c in cs]
    k = int(np.argmax(vals))
    if not np.isfinite(vals[k]):
        return float(cs[k]), -math.inf
    a, b = math.log(cs[max(k - 1, 0)]), math.log(cs[min(k + 1, n_grid - 1)])
    best_c, best_v = float(cs[k]), vals[k]
    x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    f1, f2 = objective(math.exp(x1)), objective(math.exp(x2))
    for _ in range(n_refine):
        if f1 >= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - _GOLDEN * (b - a)
            f1 = objective(math.exp(x1))
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + _GOLDEN * (b - a)
            f2 = objective(math.exp(x2))
    for x, f in ((x1, f1), (x2, f2)):
        if f > best_v:
            best_c, best_v = math.exp(x), f
    return best_c, best_v


def _largest_feasible(ok, lo: float, hi: float, rtol: float = 1e-5) -> float:
    """Largest a in [lo, hi] with ok(a), given ok(lo); bisection (feasible set taken as an interval)."""
    if ok(hi):
        return hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _first_feasible(ok_many, lo: float, hi: float, k: int = 16, rtol: float = 1e-4) -> float:
    """Smallest feasible a in (lo, hi], given ok(hi) and not ok(lo), by k-section: ok_many takes an
    array of candidates and answers all of them in one vectorised call."""
    while hi - lo > rtol * hi:
        cand = lo + (hi - lo) * np.arange(1, k + 1) / k
        ok = ok_many(cand)
        j = int(np.argmax(ok))  # ok[-1] is hi's answer: True
        hi = float(cand[j])
        lo = float(cand[j - 1]) if j > 0 else lo
    return hi


def _largest_feasible_2level(ok_coarse, ok_full, lo: float, hi: float) -> float:
    """:func:`_largest_feasible` on a coarse sub-grid first, then confirmed on every sample: the
    answer is always checked on the full grid, the coarse pass only saves evaluations."""
    a = _largest_feasible(ok_coarse, lo, hi)
    if ok_full(a):
        return a
    b = a * (1 - 1e-3)
    if ok_full(b):
        return _largest_feasible(ok_full, b, a)
    return _largest_feasible(ok_full, lo, b)


def _coarse(t, st, n: int = 250):
    """Every q-th sample (about n of them) for the width searches; the answer is always re-solved
    and checked on every sample."""
    q = max(1, (t.size - 1) // n)
    return t[::q], type(st)(*(np.asarray(x)[::q] for x in st))


def _stride(t, n: int = 250) -> int:
    return max(1, (t.size - 1) // n)


# ---------------------------------------------------------------------- B: variable scale
class _ScaleProblem:
    """Eq. 34-36 on a sample grid: kappa_r = kappa_L + a sum_b (kappa_wc(b) - kappa_L) G_c(t - b)."""

    def __init__(self, t, st, radii, angles, beta, target_radius, fov_margin, kappa_L, kappa_floor,
                 basis: _Basis, target: TargetMotion):
        self.t, self.v, self.w = t, st.v, st.omega
        self.shape = radii / np.max(radii)
        self.angles = angles
        self.c0, self.s0 = np.cos(angles), np.sin(angles)
        self.beta, self.R, self.margin = beta, target_radius, fov_margin
        self.kL = kappa_L
        kw = dict(shape=self.shape, target_radius=target_radius, fov_margin=fov_margin)
        self.kwc = np.maximum(C.kappa_wc(st.v, st.omega, angles, beta, **kw), kappa_floor)
        cst = _evaluate(target, basis.centers)
        kwc_b = np.maximum(C.kappa_wc(cst.v, cst.omega, angles, beta, **kw), kappa_floor)
        self.weights = (np.minimum(kwc_b, kappa_L) - kappa_L)[:, None]  # (M, 1), <= 0
        self.basis = basis
        self.dt_w = np.gradient(t)  # trapezoid-like weights for the area integral
        self.stride = 4  # of the coarse checks in best_a(full=False)

    def fov_ok(self, kappa, kdot, sel=slice(None)) -> bool:
        """|beta_ri| <= usable beta at every sample (Case 1, eq. 18-19 with the plan's ddot);
        ``kappa``, ``kdot`` are given on the samples ``sel``."""
        s = self.shape
        d = s / kappa[:, None]  # (T, N)
        ddot = -s * (kdot / kappa**2)[:, None]
        dw = d * self.w[sel, None]
        x = self.v[sel, None] + ddot * self.c0 - dw * self.s0  # X' of eq. 19 (its denominator, negated)
        y = dw * self.c0 + ddot * self.s0  # -Y'
        if self.R > 0:
            usable = C.effective_fov(self.beta, self.R, d, self.margin) - _SLACK
        else:
            usable = self.beta - self.margin - _SLACK
        if np.all(usable < 0.5 * math.pi):
            return bool(np.max(np.abs(y) - np.tan(usable) * x * (1 + 1e-12)) <= 0 and np.min(x) > 0)
        return bool(np.all(np.abs(np.arctan2(-y, x)) <= usable + 1e-12))

    def best_a(self, c: float, full: bool = True):
        """Largest feasible a for width c and its area (eq. 36); ``full=False`` checks every 4th
        sample only (the width search), ``full=True`` every sample (the answer)."""
        s0, s1, _ = self.basis.sums(self.weights, c)
        s0, s1 = s0[:, 0], s1[:, 0]
        neg = s0 < -1e-15
        if not np.any(neg):
            return 0.0, 0.0, (s0, s1)
        # kappa_r >= kappa_wc (the lower bound of Section IV-B) is linear in a
        a_cap = float(np.min((self.kL - self.kwc[neg]) / -s0[neg]))
        if not a_cap > 0:
            return 0.0, 0.0, (s0, s1)
        sel = slice(None, None, 4 if full else self.stride)
        c0, c1 = s0[sel], s1[sel]
        ok_coarse = lambda x: self.fov_ok(self.kL + x * c0, x * c1, sel)
        if full:
            a = _largest_feasible_2level(ok_coarse, lambda x: self.fov_ok(self.kL + x * s0, x * s1), 0.0, a_cap)
        else:
            a = _largest_feasible(ok_coarse, 0.0, a_cap)
        area = -a * float(np.sum(s0 * self.dt_w))
        return a, area, (s0, s1)


def make_variable_scale(target: TargetMotion, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0, times: np.ndarray | None = None,
        kappa_min: float | None = None, n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """Strategy B (Section IV-B): kappa_r(t) of eq. 34 with (a, c) maximising eq. 36,
    area = int (kappa_L - kappa_r) dt, subject to |beta_ri| <= beta at every sample, where beta_ri
    is Case 1 (eq. 19) evaluated with the plan's own ddot_r, and kappa_wc <= kappa_r <= kappa_L.

    Offline: the whole future v_t, omega_t is used. Starts from strategy A (a = 0, always feasible),
    so it never does worse than A.
    """
    strategy = "variable-scale"
    base = make_constant_scale(target, radii, angles, beta, kappa_max=kappa_max, target_radius=target_radius,
                               robot_safety_radius=robot_safety_radius,
                               target_safety_radius=target_safety_radius, fov_margin=fov_margin,
                               times=times, kappa_min=kappa_min)
    kL = base.meta["kappa_L"]
    dmax = float(np.max(radii))
    t, st, _ = _target_samples(target, times)
    meta = dict(base.meta)
    meta["strategy"], meta["online"] = strategy, False
    shape = radii / dmax
    if kL == 0.0:  # straight line: any scale works; keep the prescribed one
        meta.update(a=0.0, c=None, area=0.0, kappa_r_min=1.0 / dmax, kappa_r_max=1.0 / dmax)
        return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                     feasible=True, meta=meta, shape=shape, kappa_base=1.0 / dmax,
                                     angle_gauss=(None,) * angles.size)
    basis = _Basis(t, n_delta)
    prob = _ScaleProblem(t, st, radii, angles, beta, target_radius, fov_margin, kL, 1e-3 * kL, basis, target)
    # the width c is searched on a ~400-sample sub-grid; a is then solved for that c on every sample
    tc, stc = _coarse(t, st)
    coarse = _ScaleProblem(tc, stc, radii, angles, beta, target_radius, fov_margin, kL, 1e-3 * kL,
                           _Basis(tc, n_delta), target) if tc.size < t.size else prob
    coarse.stride = 1 if tc.size < t.size else 4
    lo, hi = basis.width_range()
    c, area = _search_width(lambda c: coarse.best_a(c, full=False)[1], lo, hi)
    a, area, (s0, _) = prob.best_a(c)
    kr = kL + a * s0
    gs = GaussianSum(basis.centers, a * prob.weights[:, 0], c) if a > 0 else None
    # the paper's a multiplies unnormalised Gaussians; a_normalised = a c sqrt(2 pi) / spacing
    meta.update(a=float(a), c=float(c), a_normalised=float(a * c * math.sqrt(2 * math.pi) / basis.spacing),
                n_delta=int(basis.n_delta), area=float(area),
                kappa_r_min=float(kr.min()), kappa_r_max=float(kr.max()),
                d_r_max=float(1.0 / kr.min()), d_r_min=float(1.0 / kr.max()))
    return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                 feasible=True, meta=meta, shape=shape, kappa_base=float(kL),
                                 kappa_gauss=gs, angle_gauss=(None,) * angles.size)


def variable_scale_plan(target: TargetMotion, *, formation_radii: ArrayLike, formation_angles: ArrayLike,
                        fov_half_angle: float, a: float, c: float, times: np.ndarray | None = None,
                        target_radius: float = 0.0, fov_margin: float = 0.0,
                        n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """The eq. 34 plan for given (a, c), unchecked: for brute-force studies of eq. 36."""
    radii, angles = _check_inputs("variable-scale", target, formation_radii, formation_angles,
                                  fov_half_angle, None, target_radius, 0.0, 0.0, 0.5, fov_margin)
    t, st, _ = _target_samples(target, times)
    kL = C.kappa_limit(float(np.max(np.abs(C.signed_curvature(st.v, st.omega)))), fov_half_angle,
                       target_radius, fov_margin)
    basis = _Basis(t, n_delta)
    prob = _ScaleProblem(t, st, radii, angles, fov_half_angle, target_radius, fov_margin, kL, 1e-3 * kL,
                         basis, target)
    gs = GaussianSum(basis.centers, a * prob.weights[:, 0], c)
    return GaussianFormationPlan(strategy="variable-scale", formation_angles=angles,
                                 fov_half_angle=float(fov_half_angle), meta={"a": a, "c": c, "kappa_L": kL},
                                 shape=radii / np.max(radii), kappa_base=kL, kappa_gauss=gs,
                                 angle_gauss=(None,) * angles.size)


# ---------------------------------------------------------------------- D: variable angles
@njit(cache=True, nogil=True)
def _angle_fov_ok(a, s0, s1, v, w, d, ddot, tan_u, c0, sn0, step, out):
    """Compiled :meth:`_AngleProblem.fov_ok` for usable half-angles below pi/2 (eq. 17 rotated by
    -theta_0, in the tan form): out[k] = every sample j (every ``step``-th) keeps |beta| in view with
    theta - theta_0 = a[k] s0[j]; a candidate stops at its first violation."""
    T = v.shape[0]
    for k in range(a.shape[0]):
        ak = a[k]
        ok = True
        for j in range(0, T, step):
            dth = ak * s0[j]
            dw = d[j] * (w[j] + ak * s1[j])
            x = v[j] * math.cos(dth) + ddot[j] * c0 - dw * sn0
            if not x > 0.0:
                ok = False
                break
            y = v[j] * math.sin(dth) - ddot[j] * sn0 - dw * c0
            if abs(y) - tan_u[j] * x * (1 + 1e-12) > 0.0:
                ok = False
                break
        out[k] = ok


class _AngleProblem:
    """Eq. 39-42 for one robot: theta_g = theta_0 + a sum_b (theta_x_up + theta_x_low)(b) G_c(t - b)
    with (a, c) minimising int |theta_0 - theta_g| dt under |beta_ri| <= beta (Proposition 1: eq. 26
    with thetadot, plus ddot when the scale varies, as in the combined strategy)."""

    def __init__(self, t, v, w, d, ddot, theta0, usable, low, up, corr_b, basis: _Basis):
        self.t, self.v, self.w = t, v, w
        self.d, self.ddot = d, ddot  # (T,)
        self.th0 = float(theta0)
        self.c0, self.s0 = math.cos(theta0), math.sin(theta0)
        self.usable = usable  # (T,) or scalar
        self.tan_u = np.tan(usable - _SLACK)
        self.wide = bool(np.any(np.asarray(usable) - _SLACK >= 0.5 * math.pi))  # tan form needs < pi/2
        self.low, self.up = low, up  # (T,)
        self.corr = corr_b[:, None]  # (M, 1)
        self.basis = basis
        self.dt_w = np.gradient(t)
        self.sub = slice(None, None, 4)
        T = np.shape(t)[0]
        self._d_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(d, dtype=float), (T,)))
        self._ddot_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(ddot, dtype=float), (T,)))
        self._tan_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(self.tan_u, dtype=float), (T,)))

    def fov_ok(self, a, s0, s1, sel=slice(None)) -> np.ndarray:
        """a (K,) -> (K,) booleans: |beta| <= usable at every sample of ``sel``."""
        if not self.wide:  # the common case: a compiled loop that stops at a candidate's first violation
            a = np.ascontiguousarray(a, dtype=float).ravel()
            out = np.empty(a.size, dtype=np.bool_)
            _angle_fov_ok(a, s0, s1, self.v, self.w, self._d_arr, self._ddot_arr, self._tan_arr,
                          self.c0, self.s0, sel.step or 1, out)
            return out
        a = np.asarray(a, dtype=float)[:, None]
        dth = a * s0[sel]  # theta - theta_0, (K, T)
        om = self.w[sel] + a * s1[sel]
        dW = self.d[sel] * om
        dd = self.ddot[sel] if np.ndim(self.ddot) else self.ddot
        v = self.v[sel]
        cs, sn = np.cos(dth), np.sin(dth)
        # eq. 17: beta = atan2(Y, X) - theta_0 with X = ddot + v cos th, Y = v sin th - d W; rotated
        # by -theta_0: X' = ddot cos th0 + v cos(th - th0) - d W sin th0,
        #              Y' = -ddot sin th0 + v sin(th - th0) - d W cos th0, and beta = atan2(Y', X')
        x = v * cs + dd * self.c0 - dW * self.s0
        y = v * sn - dd * self.s0 - dW * self.c0
        if self.wide:
            u = self.usable[sel] if np.ndim(self.usable) else self.usable
            return np.all(np.abs(np.arctan2(y, x)) <= u - _SLACK, axis=1)
        tu = self.tan_u[sel] if np.ndim(self.tan_u) else self.tan_u
        # float reductions: much faster than np.all over boolean temporaries
        return (np.max(np.abs(y) - tu * x * (1 + 1e-12), axis=1) <= 0) & (np.min(x, axis=1) > 0)

    def best_a(self, c: float, full: bool = True):
        """Smallest feasible a for width c, its cost int |theta_g - theta_0| dt, and the sums;
        ``full=False`` checks every 4th sample only (the width search)."""
        s0, s1, s2 = self.basis.sums(self.corr, c)
        s0, s1, s2 = s0[:, 0], s1[:, 0], s2[:, 0]
        lo_r, up_r = self.low - self.th0, self.up - self.th0
        pos, neg = s0 > 1e-12, s0 < -1e-12
        zero = ~(pos | neg)
        if np.any(zero & ((lo_r > 1e-12) | (up_r < -1e-12))):
            return math.inf, math.inf, None
        with np.errstate(divide="ignore", invalid="ignore"):
            a_lo = max(0.0, float(np.max(np.concatenate([lo_r[pos] / s0[pos], up_r[neg] / s0[neg], [0.0]]))))
            a_hi = float(np.min(np.concatenate([up_r[pos] / s0[pos], lo_r[neg] / s0[neg], [math.inf]])))
        if not (a_lo <= a_hi) or not math.isfinite(a_lo):
            return math.inf, math.inf, None
        if not math.isfinite(a_hi):
            a_hi = max(4.0 * a_lo, 1.0)
        sums = (s0, s1, s2)
        if self.fov_ok([a_lo], s0, s1, slice(None) if full else self.sub)[0]:
            a = a_lo
        else:
            u = np.concatenate([[0.0], np.geomspace(1e-3, 1.0, 15)])
            cand = a_lo + (a_hi - a_lo) * u
            ok = self.fov_ok(cand, s0, s1, self.sub)
            k = np.flatnonzero(ok)
            if k.size == 0:
                return math.inf, math.inf, None
            j = int(k[0])
            lo, hi = float(cand[j - 1]), float(cand[j])  # infeasible, feasible (coarse)
            hi = _first_feasible(lambda x: self.fov_ok(x, s0, s1, self.sub), lo, hi)
            # confirm on every sample, moving up towards a_hi if the coarse grid missed a peak
            a = hi
            if full and not self.fov_ok([a], s0, s1)[0]:
                more = a + (a_hi - a) * np.geomspace(1e-4, 1.0, 24)
                okf = self.fov_ok(more, s0, s1)
                kk = np.flatnonzero(okf)
                if kk.size == 0:
                    return math.inf, math.inf, None
                a = float(more[kk[0]])
        cost = a * float(np.sum(np.abs(s0) * self.dt_w))
        return a, cost, sums


def _ratio(ddot, v):
    """ddot / v_t per robot, 0 where the target is at rest; (T, N)."""
    v = np.asarray(v, dtype=float)[:, None]
    ddot = np.asarray(ddot, dtype=float)
    return np.where(v > 0, ddot / np.where(v > 0, v, 1.0), 0.0) * np.ones_like(ddot)


def _open_sides(rho, angles, usable, low, up, sigma=0.0):
    """Where eq. 27 has no root on one side (|rho cos(theta_0 -+ beta)| > 1, so eq. 32 fails), that
    side does not bound theta: set it to -+inf instead of treating the robot as infeasible. The
    final exact FOV check of every plan guards this reading."""
    g_lo, g_hi = angles - usable, angles + usable
    lo_ok = np.abs(rho * np.cos(g_lo) + sigma * np.sin(g_lo)) <= 1.0
    up_ok = np.abs(rho * np.cos(g_hi) + sigma * np.sin(g_hi)) <= 1.0
    return np.where(lo_ok, low, -np.inf), np.where(up_ok, up, np.inf)


def _solve_angles(strategy, t, st, k, d, ddot, d_at, target, angles, beta, target_radius, fov_margin, basis,
                  coarse_basis, names_angles, search=(9, 5), widths=None, estimate=False):
    """Run eq. 39-42 for every robot whose theta_0i leaves the FOV; d, ddot (T, N) and the scale at
    the centres d_b (M, N). ``search`` = (grid, golden steps) of the width search. Returns
    (angle_gauss tuple, info dict, (theta, thetadot) on the samples, each (T, N))."""
    n = angles.size
    usable = C.effective_fov(beta, target_radius, d, fov_margin)  # (T, N)
    # with a varying scale (combined) the bounds of eq. 27 carry ddot / v_t as well
    sigma = _ratio(ddot, st.v)
    low, up, exists = C.theta_bounds(k[:, None] * d, angles, usable, sigma)
    tmin, tmax = C.constant_angle_range(low, up)
    # eq. 39: adapt only robots whose prescribed angle leaves the FOV at some sample (checked
    # exactly with this scale profile; equivalent to theta_0i outside [theta_c^min, theta_c^max]
    # where the Case 4 bounds exist)
    b0 = C.projection_angles(st.v, st.omega, d, ddot, np.broadcast_to(angles, d.shape), 0.0, angles)
    moved = np.flatnonzero(np.any(np.abs(b0) > usable, axis=0))
    low, up = _open_sides(k[:, None] * d, angles, usable, low, up, sigma)
    empty = low > up
    bad = [int(i) for i in moved if np.any(empty[:, i])]
    if bad:
        fail_t = t[np.any(empty[:, bad], axis=1)]
        raise InfeasiblePlanError(
            strategy, "the Case 4 interval of angles (eq. 28) is empty at some times for these robots",
            robots=bad, times=fail_t, formation_angles=names_angles,
        )
    gauss: list = [None] * n
    info = {"moved_robots": [int(i) for i in moved], "a_i": [0.0] * n, "c_i": [None] * n,
            "deviation_area": [0.0] * n,
            "theta_c_min": [float(x) if e else None for x, e in zip(tmin, exists.all(axis=0))],
            "theta_c_max": [float(x) if e else None for x, e in zip(tmax, exists.all(axis=0))]}
    th = np.broadcast_to(angles, d.shape).copy()  # (T, N)
    thd = np.zeros_like(th)
    if moved.size == 0:
        return tuple(gauss), info, (th, thd)
    def corr_at(centres):
        """theta_x_up + theta_x_low of eq. 41 at the centres: the correction eq. 40 smooths; (M, N)."""
        d_b, ddot_b = d_at(centres)
        st_b = _evaluate(target, centres)
        kb = C.signed_curvature(st_b.v, st_b.omega)
        sig_b = _ratio(ddot_b, st_b.v)
        usable_b = C.effective_fov(beta, target_radius, d_b, fov_margin)
        low_b, up_b, _ = C.theta_bounds(kb[:, None] * d_b, angles, usable_b, sig_b)
        low_b, up_b = _open_sides(kb[:, None] * d_b, angles, usable_b, low_b, up_b, sig_b)
        return np.maximum(low_b - angles, 0.0) + np.minimum(up_b - angles, 0.0)

    q = _stride(t)
    corr_b = None if (estimate and q > 1) else corr_at(basis.centers)
    corr_c = corr_at(coarse_basis.centers) if q > 1 else corr_b
    failed = []
    for i in moved:
        prob = None if corr_b is None else _AngleProblem(
            t, st.v, st.omega, d[:, i], ddot[:, i], angles[i], usable[:, i], low[:, i], up[:, i], corr_b[:, i], basis)
        if q > 1:  # the width is searched on every q-th sample, a then solved on all of them
            sl = slice(None, None, q)
            coarse = _AngleProblem(t[sl], st.v[sl], st.omega[sl], d[sl, i], ddot[sl, i], angles[i],
                                   usable[sl, i], low[sl, i], up[sl, i], corr_c[:, i], coarse_basis)
            coarse.sub = slice(None)
        else:
            coarse = prob
        lo, hi = basis.width_range()
        solve = (lambda c, pr=coarse: pr.best_a(c, full=False)) if estimate else prob.best_a
        a = cost = math.inf
        if widths is not None and widths[i] is not None:
            c = float(widths[i])
            a, cost, sums = solve(c)
        if not math.isfinite(cost):  # no width given, or the given one admits no a: search
            c, _ = _search_width(lambda c, pr=coarse: -pr.best_a(c, full=False)[1], lo, hi, *search)
            a, cost, sums = solve(c)
        if not math.isfinite(cost):
            failed.append(int(i))
            continue
        if estimate:
            info["a_i"][i], info["c_i"][i], info["deviation_area"][i] = float(a), float(c), float(cost)
            continue
        gauss[i] = GaussianSum(basis.centers, a * corr_b[:, i], c)
        th[:, i] += a * sums[0]
        thd[:, i] = a * sums[1]
        info["a_i"][i], info["c_i"][i], info["deviation_area"][i] = float(a), float(c), float(cost)
    if failed:
        raise InfeasiblePlanError(
            strategy, "no Gaussian-based theta_g (eq. 40) keeps these robots in view (eq. 42 has no feasible a, c)",
            robots=failed, formation_angles=names_angles,
        )
    return tuple(gauss), info, (th, thd)


def _check_plan(plan: FormationPlan, strategy, t, st, radii, beta, target_radius, fov_margin,
                robot_safety_radius, target_safety_radius, angles, f: FormationState | None = None):
    """Final check of the whole plan on every sample: FOV (Proposition 1, all robots together) and
    collisions (eq. 46 for angle changes, d_i >= R_t + R_r). ``f`` is the plan's formation on the
    samples when already computed (by the FFT sums, the same functions as the plan's Gaussian sums
    to ~1e-14); otherwise the plan is evaluated. Raises InfeasiblePlanError."""
    f = plan.formation(t) if f is None else f
    b = C.projection_angles(st.v, st.omega, f.d, f.ddot, f.theta, f.thetadot, angles)
    usable = C.effective_fov(beta, target_radius, f.d, fov_margin)
    over = np.abs(b) > usable + 1e-9
    if np.any(over):
        raise InfeasiblePlanError(strategy, "the optimised plan leaves the usable FOV (numerical failure)",
                                  robots=np.flatnonzero(over.any(axis=0)), times=t[over.any(axis=1)],
                                  formation_angles=angles)
    near = f.d < target_safety_radius + robot_safety_radius
    if np.any(near):
        raise InfeasiblePlanError(strategy, "robots come closer to the target than R_t + R_r",
                                  robots=np.flatnonzero(near.any(axis=0)), times=t[near.any(axis=1)],
                                  formation_angles=angles)
    bad, pairs = C.angle_collision_pairs(f.theta, f.d, robot_safety_radius)
    if pairs:
        n = angles.size
        raise InfeasiblePlanError(
            strategy, "neighbouring robots come closer than 2 R_r (eq. 45/46)",
            robots=sorted(set(pairs) | {(i + 1) % n for i in pairs}), times=t[bad.any(axis=1)],
            formation_angles=angles)
    return float(np.min(usable - np.abs(b)))


def make_variable_angles(target: TargetMotion, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0, times: np.ndarray | None = None,
        kappa_min: float | None = None, n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """Strategy D (Section IV-D): d_i = d_0i; theta_ri = theta_0i for robots that respect the Case 4
    bounds at all times, theta_gi of eq. 40-41 otherwise, (a_i, c_i) per robot minimising eq. 42
    under |beta_ri| <= beta evaluated with thetadot (eq. 26). Offline."""
    strategy = "variable-angles"
    _, _, (t, st, k) = _curvature_range(target, times, kappa_max, kappa_min, strategy)
    meta = _base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                      target_safety_radius, float(np.max(np.abs(k))))
    basis = _Basis(t, n_delta)
    coarse_basis = _Basis(t[::_stride(t)], n_delta)
    T = t.size
    d = np.broadcast_to(radii, (T, radii.size))
    gauss, info, (th, thd) = _solve_angles(
        strategy, t, st, k, d, 0.0 * d,
        lambda tc: (np.broadcast_to(radii, (np.size(tc), radii.size)), np.zeros((np.size(tc), radii.size))), target,
        angles, beta, target_radius, fov_margin, basis, coarse_basis, angles)
    dmax = float(np.max(radii))
    plan = GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                 feasible=True, meta=meta, shape=radii / dmax, kappa_base=1.0 / dmax,
                                 angle_gauss=gauss)
    z = np.zeros_like(th)
    margin = _check_plan(plan, strategy, t, st, radii, beta, target_radius, fov_margin, robot_safety_radius,
                         target_safety_radius, angles, FormationState(np.array(d), z, z, th, thd, z))
    kL = C.kappa_limit(float(np.max(np.abs(k))), beta, target_radius, fov_margin)
    meta.update(info, kappa_L=float(kL), d_c=(float(1 / kL) if kL > 0 else None),
                theta_c=[float(x) for x in angles], a=info["a_i"], c=info["c_i"],
                n_delta=int(basis.n_delta), min_fov_margin=margin, feasible=True)
    return plan


def _vw(st):
    return st.v, st.omega


# ---------------------------------------------------------------------- combined (eq. 43)
def make_combined(target: TargetMotion, radii: np.ndarray, angles: np.ndarray, beta: float, *, alpha: float = 0.5,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0, times: np.ndarray | None = None,
        kappa_min: float | None = None, n_delta: int = N_DELTA,
        n_lambda: int = 5) -> GaussianFormationPlan:
    """Scale and angles adapted together (eq. 43), in the reading documented in the README.

    The family: kappa_lam(t) = (1 - lam) kappa_B(t) + lam / d_0 for lam in [0, 1] (strategy B's
    scale at lam = 0, the prescribed scale at lam = 1), and at each lam the angles of strategy D's
    construction (eq. 39-42) for that scale, checked with Proposition 1 (ddot and thetadot together).
    lam = 0 is strategy B (no angle needs to move), lam = 1 is strategy D.

    Eq. 43 is read with consistent signs: maximise alpha * (scale term) - (1 - alpha) * (deviation
    term), where the scale term is how much of the prescribed scale is kept, normalised so B scores
    0 and D scores 1 (it is eq. 36's area int (kappa_L - kappa) dt rescaled between the two), and the
    deviation term is int sum_i |theta_0i - theta_gi| dt normalised by D's. So alpha = 0 gives B
    (the deviation alone is minimised: zero), alpha = 1 gives D (the scale alone is maximised), as
    the sentence after eq. 43 says. Ties go to the smaller lam.
    """
    strategy = "combined"
    B = make_variable_scale(target, radii, angles, beta, kappa_max=kappa_max, target_radius=target_radius,
                            robot_safety_radius=robot_safety_radius, target_safety_radius=target_safety_radius,
                            fov_margin=fov_margin, times=times, kappa_min=kappa_min, n_delta=n_delta)
    _, _, (t, st, k) = _curvature_range(target, times, kappa_max, kappa_min, strategy)
    basis = _Basis(t, n_delta)
    coarse_basis = _Basis(t[::_stride(t)], n_delta)
    dmax = float(np.max(radii))
    shape = radii / dmax
    k0 = 1.0 / dmax
    kB, kB1, _ = B.kappa(t)
    dev_D = None

    def build(lam: float, search=(9, 5), widths=None, estimate=False):
        kap = (1 - lam) * kB + lam * k0
        kap1 = (1 - lam) * kB1
        d = shape / kap[:, None]
        ddot = -shape * (kap1 / kap**2)[:, None]
        def d_at(tc):
            kk, kk1, _ = B.kappa(tc)
            kl = (1 - lam) * kk + lam * k0
            return shape / kl[:, None], -shape * ((1 - lam) * kk1 / kl**2)[:, None]

        gauss, info, (th, thd) = _solve_angles(strategy, t, st, k, d, ddot, d_at, target, angles, beta,
                                               target_radius, fov_margin, basis, coarse_basis, angles, search,
                                               widths, estimate)
        if estimate:
            return None, info, float(sum(info["deviation_area"])), None
        kg = None
        if B.kappa_gauss is not None and lam < 1:
            kg = GaussianSum(B.kappa_gauss.centers, (1 - lam) * B.kappa_gauss.weights, B.kappa_gauss.width)
        plan = GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=float(beta),
                                     feasible=True, meta={}, shape=shape,
                                     kappa_base=float((1 - lam) * B.kappa_base + lam * k0),
                                     kappa_gauss=kg, angle_gauss=gauss)
        dev = float(sum(info["deviation_area"]))
        z = np.zeros_like(th)
        return plan, info, dev, FormationState(d, ddot, z, th, thd, z)

    results = {}
    widths = None
    for lam in np.linspace(1.0, 0.0, n_lambda):
        lam = float(lam)
        try:
            # interior members reuse D's widths c_i and are only estimated on the sub-grid; the
            # chosen one is then solved on every sample
            interior = lam not in (0.0, 1.0)
            results[lam] = build(lam, (5, 2) if interior else (9, 5), widths, estimate=interior)
        except InfeasiblePlanError:
            continue
        if lam == 1.0:
            widths = results[lam][1]["c_i"]
    if not results:
        raise InfeasiblePlanError(strategy, "no member of the B-to-D family is feasible", formation_angles=angles)
    # the deviation is normalised by the far end of the feasible family (D itself when D is feasible)
    lam_end = max(results)
    dev_D = results[lam_end][2]
    scores = {}
    for lam, (_, _, dev, _) in results.items():
        dev_n = dev / dev_D if dev_D > 0 else 0.0
        scores[lam] = alpha * lam / lam_end - (1 - alpha) * dev_n if lam_end > 0 else 0.0
    best = max(scores.values())
    lam_best = min(l for l, v in scores.items() if v >= best - 1e-12)
    if results[lam_best][0] is None:
        try:
            results[lam_best] = build(lam_best, (5, 2), widths)
        except InfeasiblePlanError:  # the estimate was optimistic: fall back to the best exact member
            del results[lam_best], scores[lam_best]
            exact = {lam: v for lam, v in scores.items() if results[lam][0] is not None}
            best = max(exact.values())
            lam_best = min(l for l, v in exact.items() if v >= best - 1e-12)
    plan, info, dev, f = results[lam_best]
    margin = _check_plan(plan, strategy, t, st, radii, beta, target_radius, fov_margin, robot_safety_radius,
                         target_safety_radius, angles, f)
    kap = (1 - lam_best) * kB + lam_best * k0
    area = float(np.sum((B.meta["kappa_L"] - kap) * np.gradient(t)))
    meta = dict(B.meta)
    meta.update(info, strategy=strategy, online=False, alpha=float(alpha), lam=float(lam_best),
                lam_max_feasible=float(lam_end),
                scores={f"{l:.3f}": float(v) for l, v in sorted(scores.items())},
                area=area, deviation_total=dev, a_scale=B.meta["a"], c_scale=B.meta["c"],
                a=info["a_i"], c=info["c_i"], theta_c=[float(x) for x in angles],
                kappa_r_min=float(kap.min()), kappa_r_max=float(kap.max()), min_fov_margin=margin,
                feasible=True)
    object.__setattr__(plan, "meta", meta)
    return plan
