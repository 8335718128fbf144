"""``combined`` (eq. 43): scale and angles adapted together, between strategies B and D."""

from __future__ import annotations

import numpy as np

from enclose_env.references import FormationState

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.strategies.angle_solver import solve_angles
from baselines.strategies.angles import constant_angle_fallback
from baselines.strategies.common import SampledTarget, check_plan, curvature_range, require_target
from baselines.strategies.gaussian import N_DELTA, Basis, GaussianFormationPlan, GaussianSum, stride
from baselines.strategies.registry import Strategy, register
from baselines.strategies.scale import make_variable_scale

__all__ = ["make_combined"]


def make_combined(target: SampledTarget, radii: np.ndarray, angles: np.ndarray, beta: float, *, alpha: float = 0.5,
        kappa_max: float | None = None, target_radius: float = 0.0, robot_safety_radius: float = 0.0,
        target_safety_radius: float = 0.0, fov_margin: float = 0.0,
        kappa_min: float | None = None, n_delta: int = N_DELTA,
        n_lambda: int = 5) -> GaussianFormationPlan:
    """Scale and angles adapted together (eq. 43), in the reading documented in docs/planner.md.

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
    target = require_target(target, strategy)
    B = make_variable_scale(target, radii, angles, beta, kappa_max=kappa_max, target_radius=target_radius,
                            robot_safety_radius=robot_safety_radius, target_safety_radius=target_safety_radius,
                            fov_margin=fov_margin, kappa_min=kappa_min, n_delta=n_delta)
    curvature_range(target, kappa_max, kappa_min, strategy)
    t, st, k = target.t, target.states, target.curvature
    basis = Basis(t, n_delta)
    coarse_basis = Basis(t[::stride(t)], n_delta)
    dmax = float(np.max(radii))
    shape = radii / dmax
    k0 = 1.0 / dmax
    kB, kB1, _ = B.kappa(t)
    # at lam = 1 (strategy D's scale) a robot may keep strategy C's constant angle
    fallback = constant_angle_fallback(target, radii, angles, beta, target_radius, fov_margin, kappa_max, kappa_min,
                                       strategy)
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

        gauss, info, (th, thd) = solve_angles(strategy, t, st, k, d, ddot, d_at, target, angles, beta,
                                              target_radius, fov_margin, basis, coarse_basis, angles, search,
                                              widths, estimate, fallback if lam == 1.0 else None)
        if estimate:
            return None, info, float(sum(info["deviation_area"])), None
        kg = None
        if B.kappa_gauss is not None and lam < 1:
            kg = GaussianSum(B.kappa_gauss.centers, (1 - lam) * B.kappa_gauss.weights, B.kappa_gauss.width)
        plan = GaussianFormationPlan(strategy=strategy, formation_angles=angles, fov_half_angle=C.per_robot_value(beta),
                                     feasible=True, meta={}, shape=shape,
                                     kappa_base=float((1 - lam) * B.kappa_base + lam * k0),
                                     kappa_gauss=kg, angle_gauss=gauss, angle_offset=tuple(info["angle_offset"]))
        dev = float(sum(info["deviation_area"]))
        z = np.zeros_like(th)
        return plan, info, dev, FormationState(d, ddot, z, th, thd, z)

    results = {}
    widths = None
    d_failed: list = []
    for lam in np.linspace(1.0, 0.0, n_lambda):
        lam = float(lam)
        try:
            # interior members reuse D's widths c_i and are only estimated on the sub-grid; the
            # chosen one is then solved on every sample
            interior = lam not in (0.0, 1.0)
            results[lam] = build(lam, (5, 2) if interior else (9, 5), widths, estimate=interior)
        except InfeasiblePlanError as exc:
            if lam == 1.0:
                d_failed = exc.robots
            continue
        if lam == 1.0:
            widths = results[lam][1]["c_i"]
    if not results:
        raise InfeasiblePlanError(strategy, "no member of the B-to-D family is feasible (at the prescribed scale "
                                  "these robots have no angle plan)", robots=d_failed, formation_angles=angles)
    # the deviation is normalised by the far end of the feasible family (D itself when D is feasible)
    lam_end = max(results)
    dev_D = results[lam_end][2]
    scores = {}
    for lam, (_, _, dev, _) in results.items():
        dev_n = dev / dev_D if dev_D > 0 else 0.0
        scores[lam] = alpha * lam / lam_end - (1 - alpha) * dev_n if lam_end > 0 else 0.0
    # the members in the order of their score (ties: the smaller lam); an interior member's score is
    # an estimate on the sub-grid, so it is solved exactly here, and where that fails the next is tried
    lam_best, unsolved = None, []
    for lam in sorted(scores, key=lambda lam: (-round(scores[lam], 12), lam)):
        if results[lam][0] is None:
            try:
                results[lam] = build(lam, (5, 2), widths)
            except InfeasiblePlanError:  # the estimate was optimistic
                unsolved.append(lam)
                continue
        lam_best = lam
        break
    if lam_best is None:
        raise InfeasiblePlanError(strategy, "no member of the B-to-D family solves exactly on every sample",
                                  robots=d_failed, formation_angles=angles)
    plan, info, dev, f = results[lam_best]
    margin = check_plan(plan, strategy, t, st, radii, beta, target_radius, fov_margin, robot_safety_radius,
                         target_safety_radius, angles, f)
    kap = (1 - lam_best) * kB + lam_best * k0
    area = float(np.sum((B.meta["kappa_L"] - kap) * np.gradient(t)))
    meta = dict(B.meta)
    meta.update(info, strategy=strategy, online=False, alpha=float(alpha), lam=float(lam_best),
                lam_max_feasible=float(lam_end), lam_unsolved=[float(x) for x in unsolved],
                scores={f"{l:.3f}": float(v) for l, v in sorted(scores.items())},
                area=area, deviation_total=dev, a_scale=B.meta["a"], c_scale=B.meta["c"],
                a=info["a_i"], c=info["c_i"], theta_c=[float(x) for x in angles],
                kappa_r_min=float(kap.min()), kappa_r_max=float(kap.max()), min_fov_margin=margin,
                feasible=True)
    object.__setattr__(plan, "meta", meta)
    return plan


register(Strategy("combined", make_combined, online=False, section="IV-D, eq. 43", options=("alpha",),
                  description="scale and angles together (eq. 43), weighted by alpha; the whole future"))
