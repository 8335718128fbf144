"""Scale strategies (Sections IV-A, IV-B): the shape theta_i = theta_0i is kept and the scale adapts.

* ``constant-scale`` (A): d_i = d_c = 1/kappa_L for all t (eq. 22, 33); online, needs kappa_t_max only.
* ``variable-scale`` (B): d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36); offline.

Arbitrary polar shapes (per-robot d_0i, Conclusion): the whole shape is scaled,
d_i(t) = (d_0i / max_j d_0j) / kappa(t), so kappa is the inverse scale of the farthest robot and the
worst case applies to all robots.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from enclose_env.target import TargetMotion

from .. import constraints as C
from ..constraints import InfeasiblePlanError
from ..plan import ConstantFormationPlan
from .common import SampledTarget, base_meta, check_inputs, curvature_range, require_target
from .gaussian import (
    N_DELTA,
    SLACK,
    Basis,
    GaussianFormationPlan,
    GaussianSum,
    largest_feasible,
    largest_feasible_2level,
    search_width,
    stride,
)
from .registry import Strategy, register

__all__ = ["make_constant_scale", "make_variable_scale", "variable_scale_plan"]


def make_constant_scale(target: SampledTarget | None, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None) -> ConstantFormationPlan:
    """Strategy A (Section IV-A): d_c = 1/kappa_L (eq. 33) with kappa_L of eq. 22 (eq. 44 with a size).

    Online: only the curvature bound kappa_t_max is needed. Collision avoidance (eq. 45) and the
    target size (kappa_U = sin(beta)/R) bound kappa_L from above; none left -> InfeasiblePlanError.
    """
    strategy = "constant-scale"
    lo, hi = curvature_range(target, kappa_max, kappa_min, strategy)
    kmax = max(abs(lo), abs(hi))
    kL = C.kappa_limit(kmax, beta, target_radius, fov_margin)
    meta = base_meta(strategy, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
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
    return ConstantFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                 feasible=True, meta=meta, radii=d, angles=angles.copy())



class _ScaleProblem:
    """Eq. 34-36 on a sample grid: kappa_r = kappa_L + a sum_b (kappa_wc(b) - kappa_L) G_c(t - b)."""

    def __init__(self, t, st, radii, angles, beta, target_radius, fov_margin, kappa_L, kappa_floor,
                 basis: Basis, target: SampledTarget):
        self.t, self.v, self.w = t, st.v, st.omega
        self.shape = radii / np.max(radii)
        self.angles = angles
        self.c0, self.s0 = np.cos(angles), np.sin(angles)
        self.beta, self.R, self.margin = beta, target_radius, fov_margin
        self.kL = kappa_L
        kw = dict(shape=self.shape, target_radius=target_radius, fov_margin=fov_margin)
        self.kwc = np.maximum(C.kappa_wc(st.v, st.omega, angles, beta, **kw), kappa_floor)
        cst = target.at(basis.centers)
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
            usable = C.effective_fov(self.beta, self.R, d, self.margin) - SLACK
        else:
            usable = self.beta - self.margin - SLACK
        if np.all(usable < 0.5 * math.pi):
            return bool(np.max(np.abs(y) - np.tan(usable) * x * (1 + 1e-12)) <= 0 and np.min(x) > 0)
        return bool(np.all(np.abs(np.arctan2(-y, x)) <= usable + 1e-12))

    def best_a(self, c: float, full: bool = True):
        """Largest feasible a for width c and its area (eq. 36); ``full=False`` checks every 4th
        sample only (the width search), ``full=True`` every sample (the answer)."""
        s0, s1, _ = self.basis.sums(self.weights, c, second=False)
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
            a = largest_feasible_2level(ok_coarse, lambda x: self.fov_ok(self.kL + x * s0, x * s1), 0.0, a_cap)
        else:
            a = largest_feasible(ok_coarse, 0.0, a_cap)
        area = -a * float(np.sum(s0 * self.dt_w))
        return a, area, (s0, s1)


def make_variable_scale(target: SampledTarget, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None, n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """Strategy B (Section IV-B): kappa_r(t) of eq. 34 with (a, c) maximising eq. 36,
    area = int (kappa_L - kappa_r) dt, subject to |beta_ri| <= beta at every sample, where beta_ri
    is Case 1 (eq. 19) evaluated with the plan's own ddot_r, and kappa_wc <= kappa_r <= kappa_L.

    Offline: the whole future v_t, omega_t is used. Starts from strategy A (a = 0, always feasible),
    so it never does worse than A.
    """
    strategy = "variable-scale"
    target = require_target(target, strategy)
    base = make_constant_scale(target, radii, angles, beta, kappa_max=kappa_max, target_radius=target_radius,
                               robot_safety_radius=robot_safety_radius,
                               target_safety_radius=target_safety_radius, fov_margin=fov_margin,
                               kappa_min=kappa_min)
    kL = base.meta["kappa_L"]
    dmax = float(np.max(radii))
    t, st = target.t, target.states
    meta = dict(base.meta)
    meta["strategy"], meta["online"] = strategy, False
    shape = radii / dmax
    if kL == 0.0:  # straight line: any scale works; keep the prescribed one
        meta.update(a=0.0, c=None, area=0.0, kappa_r_min=1.0 / dmax, kappa_r_max=1.0 / dmax)
        return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                     feasible=True, meta=meta, shape=shape, kappa_base=1.0 / dmax,
                                     angle_gauss=(None,) * angles.size)
    basis = Basis(t, n_delta)
    prob = _ScaleProblem(t, st, radii, angles, beta, target_radius, fov_margin, kL, 1e-3 * kL, basis, target)
    # the width c is searched on a ~400-sample sub-grid; a is then solved for that c on every sample
    tc, stc = target.every(stride(t))
    coarse = _ScaleProblem(tc, stc, radii, angles, beta, target_radius, fov_margin, kL, 1e-3 * kL,
                           Basis(tc, n_delta), target) if tc.size < t.size else prob
    coarse.stride = 1 if tc.size < t.size else 4
    lo, hi = basis.width_range()
    c, area = search_width(lambda c: coarse.best_a(c, full=False)[1], lo, hi)
    a, area, (s0, _) = prob.best_a(c)
    kr = kL + a * s0
    gs = GaussianSum(basis.centers, a * prob.weights[:, 0], c) if a > 0 else None
    # the paper's a multiplies unnormalised Gaussians; a_normalised = a c sqrt(2 pi) / spacing
    meta.update(a=float(a), c=float(c), a_normalised=float(a * c * math.sqrt(2 * math.pi) / basis.spacing),
                n_delta=int(basis.n_delta), area=float(area),
                kappa_r_min=float(kr.min()), kappa_r_max=float(kr.max()),
                d_r_max=float(1.0 / kr.min()), d_r_min=float(1.0 / kr.max()))
    return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                 feasible=True, meta=meta, shape=shape, kappa_base=float(kL),
                                 kappa_gauss=gs, angle_gauss=(None,) * angles.size)


def variable_scale_plan(target: TargetMotion, *, formation_radii: ArrayLike, formation_angles: ArrayLike,
                        fov_half_angle: float, a: float, c: float, times: np.ndarray | None = None,
                        target_radius: float = 0.0, fov_margin: float = 0.0,
                        n_delta: int = N_DELTA) -> GaussianFormationPlan:
    """The eq. 34 plan for given (a, c), unchecked: for brute-force studies of eq. 36."""
    radii, angles = check_inputs("variable-scale", target, formation_radii, formation_angles,
                                 fov_half_angle, None, target_radius, 0.0, 0.0, 0.5, fov_margin)
    sampled = SampledTarget.sample(target, times)
    t, st = sampled.t, sampled.states
    kL = C.kappa_limit(float(np.max(np.abs(C.signed_curvature(st.v, st.omega)))), fov_half_angle,
                       target_radius, fov_margin)
    basis = Basis(t, n_delta)
    prob = _ScaleProblem(t, st, radii, angles, fov_half_angle, target_radius, fov_margin, kL, 1e-3 * kL,
                         basis, sampled)
    gs = GaussianSum(basis.centers, a * prob.weights[:, 0], c)
    return GaussianFormationPlan(strategy="variable-scale", formation_angles=angles,
                                 fov_half_angle=C.per_robot_value(fov_half_angle), meta={"a": a, "c": c, "kappa_L": kL},
                                 shape=radii / np.max(radii), kappa_base=kL, kappa_gauss=gs,
                                 angle_gauss=(None,) * angles.size)



register(Strategy("constant-scale", make_constant_scale, online=True, section="IV-A",
                  description="d_i = d_c = 1/kappa_L for all t (eq. 22, 33); needs kappa_t_max only"))
register(Strategy("variable-scale", make_variable_scale, online=False, section="IV-B",
                  description="d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36); the whole future v_t, omega_t"))
