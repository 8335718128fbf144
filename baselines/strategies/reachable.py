"""``reachable-angles`` (an extension beyond the paper): d_i = d_0i and, for every robot whose
theta_0i leaves the FOV, the angle path of least maximal deviation found by propagating the set of
reachable angles (Proposition 1 with thetadot, bounded |thetadot| and |thetaddot|); infeasibility
is proven by an outer bound of that set. The algorithm, on sampled arrays, is
:mod:`baselines.reachability`; this module registers it."""

from __future__ import annotations

import numpy as np

from enclose_env.config import EnvConfig

from baselines import constraints as C
from baselines import reachability as RA
from baselines.strategies.common import SampledTarget, base_meta, check_plan, require_target
from baselines.strategies.registry import Strategy, register

STRATEGY = "reachable-angles"
#: the unicycle limits the bounds are derived from: EnvConfig's defaults
MAX_SPEED = EnvConfig.__dataclass_fields__["max_speed"].default
MAX_TURN_RATE = EnvConfig.__dataclass_fields__["max_turn_rate"].default


def make_reachable_angles(target: SampledTarget | None, radii: np.ndarray, angles: np.ndarray, beta: float, *,
                          kappa_max: float | None = None, target_radius: float = 0.0,
                          robot_safety_radius: float = 0.0, target_safety_radius: float = 0.0,
                          fov_margin: float = 0.0, kappa_min: float | None = None,
                          max_speed: float = MAX_SPEED, max_turn_rate: float = MAX_TURN_RATE,
                          thetadot_max: float | None = None,
                          thetaddot_max: float | None = None) -> RA.ReachableAnglesPlan:
    """Plan with :func:`baselines.reachability.plan_reachable` on the target's samples (the
    midpoints the planner adds are covered by the check on the grid 4x finer) and check the whole
    plan (FOV, collisions) on that grid. Offline."""
    target = require_target(target, STRATEGY)
    for name, val in (("max_speed", max_speed), ("max_turn_rate", max_turn_rate)):
        arr = np.asarray(val, dtype=float)  # one limit for the team or one per robot
        if arr.ndim > 1 or (arr.ndim == 1 and arr.size != angles.size) or not np.all(np.isfinite(arr) & (arr > 0)):
            raise ValueError(f"{name} = {val!r} is outside the allowed range (0, inf) (one value or one per robot)")
    t = target.t
    if t.size >= 3 and np.allclose(t[1::2], 0.5 * (t[:-2:2] + t[2::2]), rtol=0, atol=1e-12):
        t = t[::2]  # the knots, when the planner interleaved midpoints
    plan, info = RA.plan_reachable(target.motion, t, radii, angles, beta, target_radius=target_radius,
                                   fov_margin=fov_margin, max_speed=max_speed, max_turn_rate=max_turn_rate,
                                   thetadot_max=thetadot_max, thetaddot_max=thetaddot_max, strategy=STRATEGY,
                                   evaluate=target.at)
    t4 = RA.fine_grid(t)
    margin = check_plan(plan, STRATEGY, t4, target.at(t4), radii, beta, target_radius, fov_margin,
                        robot_safety_radius, target_safety_radius, angles)
    k = target.curvature
    meta = base_meta(STRATEGY, radii, angles, beta, fov_margin, target_radius, robot_safety_radius,
                     target_safety_radius, float(np.max(np.abs(k))) if k.size else None)
    theta_end = plan.formation(t[-1:]).theta[0]
    meta.update(info, theta_c=[float(x) for x in angles], theta_end=[float(x) for x in theta_end],
                min_fov_margin=margin, fine_grid_factor=4, max_speed=C.per_robot_value(max_speed),
                max_turn_rate=C.per_robot_value(max_turn_rate), a=0.0, c=None, feasible=True)
    object.__setattr__(plan, "meta", meta)
    return plan


register(Strategy(STRATEGY, make_reachable_angles, online=False, section="extension",
                  options=("max_speed", "max_turn_rate"),
                  description="theta_i(t) by propagating the set of reachable angles (Proposition 1 with "
                              "thetadot, bounded |thetadot|, |thetaddot|): decides existence, least max deviation"))
