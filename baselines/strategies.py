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
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.geometry import wrap_angle
from enclose_env.references import FormationState
from enclose_env.target import TargetMotion

from . import constraints as C
from .constraints import InfeasiblePlanError
from .plan import ConstantFormationPlan, FormationPlan

__all__ = [
    "STRATEGIES",
    "ONLINE",
    "InfeasiblePlanError",
    "GaussianSum",
    "GaussianFormationPlan",
    "make_plan",
    "plan_for_config",
    "make_constant_scale",
    "make_constant_angles",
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


def _target_samples(target: TargetMotion, times):
    t = target.t if times is None else np.asarray(times, dtype=float).ravel()
    if t.size < 2 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise ValueError("times must be a finite, strictly increasing array of at least 2 samples")
    st = target.evaluate(t)
    if np.any(st.v < 0):
        k = int(np.flatnonzero(st.v < 0)[0])
        raise ValueError(f"target speed v_t = {st.v[k]!r} < 0 at t = {t[k]!r}: the planner needs v_t >= 0")
    spin = (st.v <= 0) & (st.omega != 0)
    return t, st, spin


def _base_meta(strategy, radii, angles, beta, margin, target_radius, rr, rt, kappa_max):
    return {
        "strategy": strategy,
        "online": ONLINE[strategy],
        "beta": float(beta),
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
        lo, hi = float(np.min(k)), float(np.max(k))
        if kappa_max is not None:
            kmax = float(kappa_max)
            if max(abs(lo), abs(hi)) > kmax * (1 + 1e-9):
                raise ValueError(
                    f"target curvature {max(abs(lo), abs(hi)):.6g} 1/m exceeds kappa_max = {kmax:.6g} 1/m (Assumption 1)"
                )
            lo, hi = -kmax if kappa_min is None else float(kappa_min), kmax
        return lo, hi, (t, st, k)
    kmax = float(kappa_max)
    lo = -kmax if kappa_min is None else float(kappa_min)
    if not lo <= kmax:
        raise ValueError(f"kappa_min = {kappa_min!r} must be <= kappa_max = {kappa_max!r}")
    return lo, kmax, None


# ---------------------------------------------------------------------- A: constant scale
def make_constant_scale(target, radii, angles, beta, *, kappa_max=None, target_radius=0.0,
                        robot_safety_radius=0.0, target_safety_radius=0.0, fov_margin=0.0,
                        times=None, kappa_min=None) -> ConstantFormationPlan:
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


def make_constant_angles(target, radii, angles, beta, *, kappa_max=None, target_radius=0.0,
                         robot_safety_radius=0.0, target_safety_radius=0.0, fov_margin=0.0,
                         times=None, kappa_min=None) -> ConstantFormationPlan:
    """Strategy C (Section IV-C): theta_ci closest to theta_0i inside [max_t theta_low, min_t theta_up]
    (eq. 37-38), d_i = d_0i.

    Online: the Case 4 bounds are monotone in rho = d_0 kappa_t, so their extremes over time are
    their values at the ends of the signed curvature range [kappa_min, kappa_max]; with a target
    that range is measured, without one it is [-kappa_max, kappa_max] (or [kappa_min, kappa_max]).
    """
    strategy = "constant-angles"
    lo, hi, _ = _curvature_range(target, times, kappa_max, kappa_min, strategy)
    meta = _base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                      target_safety_radius, max(abs(lo), abs(hi)))
    rho = np.array([[lo], [hi]]) * radii[None, :]  # (2, N)
    low, up, exists = _angle_bounds(rho, radii, angles, beta, target_radius, fov_margin)
    tmin, tmax = C.constant_angle_range(low, up)
    bad = ~exists.all(axis=0) | (tmin > tmax)
    if np.any(bad):
        raise InfeasiblePlanError(
            strategy,
            "Case 4 has no constant angle for these robots (eq. 28 empty or eq. 32 violated) "
            f"at curvature range [{lo:.4g}, {hi:.4g}] 1/m",
            robots=np.flatnonzero(bad), formation_angles=angles,
        )
    if np.any(radii < target_safety_radius + robot_safety_radius):
        raise InfeasiblePlanError(strategy, "d_0i < R_t + R_r: robots collide with the target",
                                  robots=np.flatnonzero(radii < target_safety_radius + robot_safety_radius),
                                  formation_angles=angles)
    thc = C.choose_constant_angles(angles, tmin, tmax)
    _, coll = C.angle_collision_pairs(thc[None, :], radii, robot_safety_radius)
    if coll:
        n = angles.size
        raise InfeasiblePlanError(
            strategy, "constant angles bring neighbouring robots closer than 2 R_r (eq. 46)",
            robots=sorted({i for i in coll} | {(i + 1) % n for i in coll}), formation_angles=angles,
        )
    moved = np.flatnonzero(np.abs(thc - angles) > 0)
    kL = C.kappa_limit(max(abs(lo), abs(hi)), beta, target_radius, fov_margin)
    meta.update(kappa_L=float(kL), d_c=(float(1 / kL) if kL > 0 else None),
                theta_c=[float(x) for x in wrap_angle(thc)], theta_c_min=[float(x) for x in tmin],
                theta_c_max=[float(x) for x in tmax], moved_robots=[int(i) for i in moved],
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

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        dt = t[..., None] - self.centers  # (..., M)
        inv = 1.0 / (self.width * self.width)
        g = np.exp(-0.5 * dt * dt * inv) * self.weights
        f0 = g.sum(axis=-1)
        f1 = -inv * (dt * g).sum(axis=-1)
        f2 = inv * inv * (dt * dt * g).sum(axis=-1) - inv * f0
        return f0, f1, f2


@dataclass(frozen=True, eq=False)
class GaussianFormationPlan(FormationPlan):
    """d_i(t) = shape_i / kappa(t) with kappa = kappa_base + g_kappa(t) (eq. 34), and
    theta_i(t) = theta_0i + g_i(t) (eq. 40); a ``None`` part stays constant. Strategies B, D, combined."""

    shape: np.ndarray = None  # (N,) d_i = shape_i / kappa
    kappa_base: float = 1.0
    kappa_gauss: GaussianSum | None = None
    angle_gauss: tuple = ()  # N entries, GaussianSum or None

    def kappa(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.kappa_gauss is None:
            z = np.zeros_like(t)
            return z + self.kappa_base, z, z.copy()
        k0, k1, k2 = self.kappa_gauss(t)
        return self.kappa_base + k0, k1, k2

    def formation(self, t) -> FormationState:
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
    formation_radii,
    formation_angles,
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
    if strategy == "constant-scale":
        plan = make_constant_scale(target, radii, angles, float(fov_half_angle), **kw)
    elif strategy == "constant-angles":
        plan = make_constant_angles(target, radii, angles, float(fov_half_angle), **kw)
    elif strategy == "variable-scale":
        plan = make_variable_scale(target, radii, angles, float(fov_half_angle), **kw)
    elif strategy == "variable-angles":
        plan = make_variable_angles(target, radii, angles, float(fov_half_angle), **kw)
    else:
        plan = make_combined(target, radii, angles, float(fov_half_angle), alpha=float(alpha), **kw)
    plan.meta["solve_time_s"] = _time.perf_counter() - t0
    return plan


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


def make_variable_scale(target, radii, angles, beta, **kw):  # filled in below
    raise NotImplementedError("variable-scale is being implemented")


def make_variable_angles(target, radii, angles, beta, **kw):
    raise NotImplementedError("variable-angles is being implemented")


def make_combined(target, radii, angles, beta, *, alpha=0.5, **kw):
    raise NotImplementedError("combined is being implemented")
