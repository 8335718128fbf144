"""Angle strategies (Sections IV-C, IV-D): the scale d_i = d_0i is kept and the angles adapt.

* ``constant-angles`` (C): theta_i = theta_ci (eq. 37-38); online, needs the signed curvature range.
* ``variable-angles`` (D): theta_ri(t) = theta_gi(t), Gaussian-based (eq. 39-42); offline.
"""

from __future__ import annotations


import numpy as np

from enclose_env.geometry import wrap_angle
from enclose_env.references import FormationState, compute_references

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.plan import ConstantFormationPlan
from baselines.strategies.angle_solver import solve_angles
from baselines.strategies.common import SampledTarget, base_meta, check_plan, curvature_range, require_target
from baselines.strategies.gaussian import N_DELTA, Basis, GaussianFormationPlan, stride
from baselines.strategies.registry import Strategy, register

__all__ = ["make_constant_angles", "make_variable_angles"]

#: rad of slack strategy C keeps: none, since C is exact for the target's whole curvature range,
#: including between the samples (the paper's theta_ci sit exactly on the FOV limit)
_SLACK_C = 0.0


def _exact_constant(lo, hi, radii, angles, usable):
    """Eq. 37 solved exactly over the signed curvature range [lo, hi]: (theta_c (N,), exists (N,))."""
    thc, ok = C.exact_constant_angles(lo * radii, hi * radii, angles, usable - _SLACK_C)
    if not np.all(ok):  # robots that have no solution with the slack are solved without it
        thc2, ok2 = C.exact_constant_angles(lo * radii, hi * radii, angles, usable)
        thc, ok = np.where(ok, thc, thc2), ok | ok2
    return thc, ok


def constant_angle_fallback(target: SampledTarget, radii, angles, beta, target_radius, fov_margin,
                            kappa_max=None, kappa_min=None, strategy="variable-angles") -> np.ndarray:
    """Strategy C's constant angle per robot at the prescribed scale (NaN where none exists): the
    limit of eq. 40 as the width c grows without bound (a Gaussian sum of infinite width is a
    constant), and so a member of strategy D's family wherever the finite widths all fail."""
    lo, hi = curvature_range(target, kappa_max, kappa_min, strategy)
    usable = C.effective_fov(beta, target_radius, radii, fov_margin)
    thc, ok = _exact_constant(lo, hi, radii, angles, usable)
    return np.where(ok, thc, np.nan)


def make_constant_angles(target: SampledTarget | None, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None) -> ConstantFormationPlan:
    """Strategy C (Section IV-C): theta_ci closest to theta_0i inside [max_t theta_low, min_t theta_up]
    (eq. 37-38), d_i = d_0i.

    Online: the Case 4 bounds are monotone in rho = d_0 kappa_t, so their extremes over time are
    their values at the ends of the signed curvature range [kappa_min, kappa_max]; with a target
    that range is measured, without one it is [-kappa_max, kappa_max] (or [kappa_min, kappa_max]).
    """
    strategy = "constant-angles"
    lo, hi = curvature_range(target, kappa_max, kappa_min, strategy)
    meta = base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                     target_safety_radius, max(abs(lo), abs(hi)))
    usable = C.effective_fov(beta, target_radius, radii, fov_margin)  # (N,)
    # the paper's eq. 27-28, 38 (reported; they need eq. 32 to hold) ...
    rho = np.array([[lo], [hi]]) * radii[None, :]  # (2, N): the bounds are monotone in rho
    low, up, exists = C.theta_bounds(rho, angles, usable)
    tmin, tmax = C.constant_angle_range(low, up)
    # ... and the exact solution of eq. 37 (the same where eq. 32 holds, also valid where it fails)
    # (_SLACK_C of slack; robots that have no solution with it are solved without it)
    thc, ok = _exact_constant(lo, hi, radii, angles, usable)
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        when = ()
        if target is not None:  # the times at which those robots' unadapted slots lose the target
            t_s, st_s = target.t, target.states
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
    return ConstantFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                 feasible=True, meta=meta, radii=radii.copy(), angles=thc)



def make_variable_angles(target: SampledTarget, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None, n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """Strategy D (Section IV-D): d_i = d_0i; theta_ri = theta_0i for robots that respect the Case 4
    bounds at all times, theta_gi of eq. 40-41 otherwise, (a_i, c_i) per robot minimising eq. 42
    under |beta_ri| <= beta evaluated with thetadot (eq. 26), one gain per violation episode (see
    :class:`~.angle_solver.AngleProblem`). Every width the search finds feasible on its sub-grid is
    tried on the full grid, cheapest first; a robot for which the whole family fails keeps strategy
    C's constant angle when one exists (``meta["constant_fallback"]`` lists those robots). Offline."""
    strategy = "variable-angles"
    target = require_target(target, strategy)
    curvature_range(target, kappa_max, kappa_min, strategy)
    t, st, k = target.t, target.states, target.curvature
    meta = base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                     target_safety_radius, float(np.max(np.abs(k))))
    basis = Basis(t, n_delta)
    coarse_basis = Basis(t[::stride(t)], n_delta)
    T = t.size
    d = np.broadcast_to(radii, (T, radii.size))
    fallback = constant_angle_fallback(target, radii, angles, beta, target_radius, fov_margin, kappa_max, kappa_min)
    gauss, info, (th, thd) = solve_angles(
        strategy, t, st, k, d, 0.0 * d,
        lambda tc: (np.broadcast_to(radii, (np.size(tc), radii.size)), np.zeros((np.size(tc), radii.size))), target,
        angles, beta, target_radius, fov_margin, basis, coarse_basis, angles, fallback=fallback)
    dmax = float(np.max(radii))
    plan = GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                 feasible=True, meta=meta, shape=radii / dmax, kappa_base=1.0 / dmax,
                                 angle_gauss=gauss, angle_offset=tuple(info["angle_offset"]))
    z = np.zeros_like(th)
    margin = check_plan(plan, strategy, t, st, radii, beta, target_radius, fov_margin, robot_safety_radius,
                         target_safety_radius, angles, FormationState(np.array(d), z, z, th, thd, z))
    kL = C.kappa_limit(float(np.max(np.abs(k))), beta, target_radius, fov_margin)
    meta.update(info, kappa_L=float(kL), d_c=(float(1 / kL) if kL > 0 else None),
                theta_c=[float(x) for x in angles], a=info["a_i"], c=info["c_i"],
                n_delta=int(basis.n_delta), min_fov_margin=margin, feasible=True)
    return plan


register(Strategy("constant-angles", make_constant_angles, online=True, section="IV-C",
                  description="theta_i = theta_ci (eq. 37-38); needs the signed curvature range only"))
register(Strategy("variable-angles", make_variable_angles, online=False, section="IV-D",
                  description="theta_ri(t) = theta_gi(t), Gaussian-based (eq. 39-42); the whole future"))
