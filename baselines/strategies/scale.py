"""Scale strategies (Sections IV-A, IV-B): the shape theta_i = theta_0i is kept and the scale adapts.

* ``constant-scale`` (A): d_i = d_c = 1/kappa_L for all t (eq. 22, 33); online, needs kappa_t_max only.
* ``variable-scale`` (B): d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36); offline. With
  ``obstacles`` (walls, pillars) it also keeps every robot's safety disc clear of them: d(t) <= d_max(t)
  (see :func:`wall_bound`), one more lower bound on kappa_r in eq. 36.

Arbitrary polar shapes (per-robot d_0i, Conclusion): the whole shape is scaled,
d_i(t) = (d_0i / max_j d_0j) / kappa(t), so kappa is the inverse scale of the farthest robot and the
worst case applies to all robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import maximum_filter1d

from enclose_env.obstacles import ray_clearance
from enclose_env.target import TargetMotion

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.plan import ConstantFormationPlan
from baselines.strategies.common import SampledTarget, base_meta, check_inputs, curvature_range, require_target
from baselines.strategies.gaussian import (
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
from baselines.strategies.registry import Strategy, register

__all__ = ["OBSTACLE_MARGIN", "WallBound", "make_constant_scale", "make_variable_scale", "variable_scale_plan", "wall_bound"]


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
                 basis: Basis, target: SampledTarget, wall: np.ndarray | None = None):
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
        self.kwc_b, self.wall_b = kwc_b, None
        if wall is not None:
            # the obstacles' bound kappa >= kappa_wall(t) joins the lower bound on every sample; at the
            # centres it is held at the ends of the horizon, like the target's motion
            self.kwc = np.maximum(self.kwc, wall)
            self.wall_b = np.interp(basis.centers, t, wall)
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

    def weights_for(self, c: float) -> np.ndarray:
        """The bound terms (kappa_wc(b) - kappa_L) of eq. 34 at the centres for width c, (M, 1).

        With obstacles the wall bound at a centre is its largest value within WALL_REACH c: a
        Gaussian reaches that far, and one centred just outside a narrow passage would otherwise
        pull the scale above d_max inside it, where the bound leaves no room (kappa_wall = kappa_top),
        so that no a > 0 would be feasible."""
        if self.wall_b is None:
            return self.weights
        r = int(math.ceil(WALL_REACH * c / self.basis.spacing))
        wall = maximum_filter1d(self.wall_b, size=2 * r + 1, mode="nearest")
        return (np.minimum(np.maximum(self.kwc_b, wall), self.kL) - self.kL)[:, None]

    def best_a(self, c: float, full: bool = True):
        """Largest feasible a for width c and its area (eq. 36); ``full=False`` checks every 4th
        sample only (the width search), ``full=True`` every sample (the answer)."""
        s0, s1, _ = self.basis.sums(self.weights_for(c), c, second=False)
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


#: m kept between each robot's safety disc and the obstacles beyond robot_safety_radius, by default:
#: the tracking controller follows its references closely but not exactly, and the plan's narrowest
#: point sits on its bound
OBSTACLE_MARGIN = 0.05
#: resolution of the ray search for the obstacles' bound, m (the clearance is rounded down to it)
RAY_STEP = 0.01
#: with obstacles the scale is searched up to this multiple of max(d_0, d_c): farther walls never
#: bind, and the ray search costs its length
RAY_REACH = 3.0
#: a Gaussian of width c counts as reaching WALL_REACH c from its centre (its weight there:
#: exp(-8) = 3e-4), see _ScaleProblem.weights_for
WALL_REACH = 4.0
#: relative room kept below the obstacles' tightest bound (the constant scale of a = 0 is
#: d_max / (1 + WALL_SLACK)): the Gaussians' tails beyond WALL_REACH c need some room to land in
WALL_SLACK = 1e-3


@dataclass(frozen=True)
class WallBound:
    """The obstacles' bound on the scale at the planning samples ``t``.

    ``clearance`` (T, N): how far robot i can sit from the target along its formation ray before its
    disc (radius ``disc``: the safety radius plus the margin) touches an obstacle, m
    (:func:`enclose_env.obstacles.ray_clearance`, capped at ``reach``). ``kappa`` (T,): the least
    kappa the obstacles allow, max_i shape_i / clearance_i (d_i = shape_i / kappa); inf where the
    target itself comes within ``disc`` of an obstacle. ``robot`` (T,): the binding robot (0-based).
    """

    t: np.ndarray
    clearance: np.ndarray
    kappa: np.ndarray
    robot: np.ndarray
    disc: float
    reach: float
    kappa_each: np.ndarray  # (T, N) shape_i / clearance_i: each robot's own bound

    @property
    def d_max(self) -> np.ndarray:
        """d_max(t) = 1 / kappa_wall(t): the largest scale (distance of the farthest robot), m."""
        with np.errstate(divide="ignore"):
            return 1.0 / self.kappa


def wall_bound(target: SampledTarget, shape: np.ndarray, angles: np.ndarray, obstacles, disc: float,
               reach: float) -> WallBound:
    """The obstacles' bound d(t) <= d_max(t) on the samples of ``target`` for a formation of
    ``shape`` (d_i = shape_i d, max 1) and ``angles``: see :class:`WallBound`."""
    st = target.states
    poses = np.column_stack([st.x, st.y, st.phi])
    clear = ray_clearance(obstacles, poses, angles, disc, step=RAY_STEP, d_hi=float(reach))
    with np.errstate(divide="ignore"):
        need = np.where(clear > 0, shape[None, :] / np.where(clear > 0, clear, 1.0), math.inf)  # (T, N)
    robot = np.argmax(need, axis=1)
    return WallBound(target.t, clear, need[np.arange(need.shape[0]), robot], robot, float(disc), float(reach), need)


def _check_walls(strategy, wall: WallBound, radii, angles, beta, target_radius, rr, rt, fov_margin) -> None:
    """InfeasiblePlanError where the obstacles leave less room than the FOV (the target's size, eq.
    44) or collision avoidance (eq. 45) needs: d_max(t) < d_min, naming the times and robots."""
    t, dmax = wall.t, float(np.max(radii))
    lam_min, pairs = C.scale_collision_limit(radii, angles, rr, rt)
    k_size = C.kappa_upper(beta - fov_margin, target_radius)
    k_coll = math.inf if lam_min <= 0 else 1.0 / (lam_min * dmax)
    touch = ~np.isfinite(wall.kappa)
    if np.any(touch):
        raise InfeasiblePlanError(
            strategy, f"the target passes within {wall.disc:.4g} m (robot safety radius + obstacle margin) of an "
            f"obstacle, so no robot disc fits between them",
            robots=range(angles.size), times=t[touch], formation_angles=angles,
            remedies=("move the target's path away from the obstacles", "lower robot_safety_radius or the obstacle margin"))
    k_hi, need = (k_size, f"the target's size (R = {target_radius:g} m, eq. 44) needs d >= {1 / k_size:.4g} m") \
        if k_size <= k_coll else (k_coll, f"collision avoidance (eq. 45) needs d >= {1 / k_coll:.4g} m")
    bad = wall.kappa > k_hi * (1 + 1e-12)
    if np.any(bad):
        k = int(np.argmax(wall.kappa))
        raise InfeasiblePlanError(
            strategy, f"the obstacles allow a scale of at most d = {1 / wall.kappa[k]:.4g} m at t = {t[k]:.2f} s "
            f"(robot {int(wall.robot[k]) + 1}'s safety disc along its formation ray), but {need}",
            robots=np.flatnonzero((wall.kappa_each[bad] > k_hi * (1 + 1e-12)).any(axis=0)), times=t[bad],
            formation_angles=angles,
            remedies=("widen the passage or move the target's path", "lower robot_safety_radius or the obstacle margin",
                      "a smaller target radius or a wider FOV" if k_size <= k_coll else "fewer robots or smaller safety radii"))


def make_variable_scale(target: SampledTarget, radii: np.ndarray, angles: np.ndarray, beta: float, *,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None, n_delta: int = N_DELTA, obstacles=(),
        obstacle_margin: float = OBSTACLE_MARGIN) -> GaussianFormationPlan:
    """Strategy B (Section IV-B): kappa_r(t) of eq. 34 with (a, c) maximising eq. 36,
    area = int (kappa_L - kappa_r) dt, subject to |beta_ri| <= beta at every sample, where beta_ri
    is Case 1 (eq. 19) evaluated with the plan's own ddot_r, and kappa_wc <= kappa_r <= kappa_L.

    Offline: the whole future v_t, omega_t is used. Starts from strategy A (a = 0, always feasible),
    so it never does worse than A.

    ``obstacles`` (:class:`enclose_env.obstacles.Circle` / ``Polygon``, world frame, the target's
    frame of motion): every robot's disc of radius robot_safety_radius + ``obstacle_margin`` (m) stays
    clear of them along its formation ray, d(t) <= d_max(t) (:func:`wall_bound`): one more lower bound
    kappa_r >= kappa_wall(t) = 1/d_max(t) beside kappa_wc, with kappa_L replaced by
    kappa_top = max(kappa_L, max_t kappa_wall) (the constant scale that fits everywhere, strategy A's
    counterpart, a = 0). On a straight target the scale then keeps d_0 where the obstacles allow it
    (kappa >= 1/d_0) instead of growing. InfeasiblePlanError names the times and robots where the
    obstacles leave less room than the FOV or collision avoidance needs.
    """
    strategy = "variable-scale"
    target = require_target(target, strategy)
    if not (math.isfinite(float(obstacle_margin)) and 0.0 <= float(obstacle_margin) <= 100.0):
        raise ValueError(f"obstacle_margin = {obstacle_margin!r} is outside the allowed range [0, 100] m")
    base = make_constant_scale(target, radii, angles, beta, kappa_max=kappa_max, target_radius=target_radius,
                               robot_safety_radius=robot_safety_radius,
                               target_safety_radius=target_safety_radius, fov_margin=fov_margin,
                               kappa_min=kappa_min)
    kL = base.meta["kappa_L"]
    dmax = float(np.max(radii))
    shape = radii / dmax
    meta = dict(base.meta)
    meta["strategy"], meta["online"] = strategy, False
    obstacles = tuple(obstacles)
    wall = None
    if obstacles:
        margin = float(obstacle_margin)
        floor = 1.0 / dmax if kL == 0.0 else 1e-3 * kL  # a straight target keeps d_0 where there is room
        # how far out walls can bind: a straight target's plan never exceeds d_0 (the floor)
        reach = (1.0 + 1e-3) * dmax + RAY_STEP if kL == 0.0 else RAY_REACH * max(dmax, 1.0 / kL)
        wall = wall_bound(target, shape, angles, obstacles, robot_safety_radius + margin, reach)
        _check_walls(strategy, wall, radii, angles, beta, target_radius, robot_safety_radius, target_safety_radius,
                     fov_margin)
        top = max(kL if kL > 0 else floor, float(np.max(wall.kappa)) * (1.0 + WALL_SLACK))
    elif kL == 0.0:  # straight line and no obstacles: any scale works; keep the prescribed one
        meta.update(a=0.0, c=None, area=0.0, kappa_r_min=1.0 / dmax, kappa_r_max=1.0 / dmax)
        return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                     feasible=True, meta=meta, shape=shape, kappa_base=1.0 / dmax,
                                     angle_gauss=(None,) * angles.size)
    else:
        top, floor = kL, 1e-3 * kL
    kr, gs = _optimise_scale(target, radii, angles, beta, target_radius, fov_margin, top, floor, n_delta, meta,
                             None if wall is None else wall.kappa)
    if wall is not None:
        d = shape[None, :] / kr[:, None]
        meta.update(n_obstacles=len(obstacles), obstacle_margin=margin, d_wall_min=float(1.0 / np.max(wall.kappa)),
                    min_obstacle_clearance=float(np.min(wall.clearance - d)))
        if not meta["min_obstacle_clearance"] >= -1e-9:  # the plan itself, on every sample
            bad = (wall.clearance - d < -1e-9)
            raise InfeasiblePlanError(strategy, "the optimised plan leaves d_max(t) (numerical failure)",
                                      robots=np.flatnonzero(bad.any(axis=0)), times=target.t[bad.any(axis=1)],
                                      formation_angles=angles)
    return GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                 feasible=True, meta=meta, shape=shape, kappa_base=float(top),
                                 kappa_gauss=gs, angle_gauss=(None,) * angles.size)


def _optimise_scale(target: SampledTarget, radii, angles, beta, target_radius, fov_margin, kappa_top: float,
                    kappa_floor: float, n_delta: int, meta: dict, wall: np.ndarray | None = None):
    """The one optimiser of eq. 34-36: kappa_r(t) = kappa_top + a sum_b (kappa_wc(b) - kappa_top) G_c(t - b)
    with the width c searched on a ~400-sample sub-grid and the largest feasible a then solved for that
    c on every sample (:class:`_ScaleProblem`). Lower bounds on kappa_r: kappa_wc (the FOV) held above
    ``kappa_floor``, and with obstacles ``wall`` (T,) = kappa_wall(t) on the samples of ``target``.
    Writes a, c, the area and the kappa_r range into ``meta``; returns kappa_r on the samples and the
    Gaussian sum (None where a = 0: the constant kappa_top)."""
    t, st = target.t, target.states
    basis = Basis(t, n_delta)
    prob = _ScaleProblem(t, st, radii, angles, beta, target_radius, fov_margin, kappa_top, kappa_floor, basis,
                         target, wall)
    q = stride(t)
    tc, stc = target.every(q)
    coarse = _ScaleProblem(tc, stc, radii, angles, beta, target_radius, fov_margin, kappa_top, kappa_floor,
                           Basis(tc, n_delta), target, None if wall is None else wall[::q]) if tc.size < t.size else prob
    coarse.stride = 1 if tc.size < t.size else 4
    lo, hi = basis.width_range()
    c, _ = search_width(lambda c: coarse.best_a(c, full=False)[1], lo, hi)
    a, area, (s0, _) = prob.best_a(c)
    kr = kappa_top + a * s0
    gs = GaussianSum(basis.centers, a * prob.weights_for(c)[:, 0], c) if a > 0 else None
    # the paper's a multiplies unnormalised Gaussians; a_normalised = a c sqrt(2 pi) / spacing
    meta.update(a=float(a), c=float(c), a_normalised=float(a * c * math.sqrt(2 * math.pi) / basis.spacing),
                n_delta=int(basis.n_delta), area=float(area))
    if wall is not None:
        meta["kappa_top"] = float(kappa_top)
    meta.update(kappa_r_min=float(kr.min()), kappa_r_max=float(kr.max()),
                d_r_max=float(1.0 / kr.min()), d_r_min=float(1.0 / kr.max()))
    return kr, gs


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
                  description="d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36); the whole future v_t, omega_t; "
                              "keeps clear of obstacles (d(t) <= d_max(t))",
                  options=("obstacles", "obstacle_margin")))
