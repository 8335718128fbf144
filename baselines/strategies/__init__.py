"""The paper's formation strategies (Section IV) behind one registry, as formation plans.

=================  ======  ==================================================================
strategy           online  what it adapts (module)
=================  ======  ==================================================================
constant-scale     yes     d_i = d_c = 1/kappa_L for all t (eq. 22, 33) (:mod:`.scale`)
variable-scale     no      d_r(t) = 1/kappa_r(t), Gaussian-based (eq. 34-36) (:mod:`.scale`)
constant-angles    yes     theta_i = theta_ci (eq. 37-38) (:mod:`.angles`)
variable-angles    no      theta_ri(t) = theta_gi(t), Gaussian-based (eq. 39-42) (:mod:`.angles`)
combined           no      scale and angles together (eq. 43) (:mod:`.combined`)
=================  ======  ==================================================================

:data:`STRATEGIES` and :data:`ONLINE` are read from :mod:`.registry`, which every strategy module
fills at import; any other module of this package that registers a strategy is picked up too, so a
new strategy is a module here and a test. Every plan is a :class:`baselines.plan.FormationPlan`
evaluable at any time t, whose ``meta`` says what was chosen. The target is sampled once per call
into a :class:`~.common.SampledTarget` that every strategy reads.
"""

from __future__ import annotations

import importlib
import pkgutil
import time as _time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from enclose_env.util import budget
from enclose_env.config import EnvConfig
from enclose_env.obstacles import obstacle_from
from enclose_env.target import TARGETS, TargetMotion

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.plan import FormationPlan
from baselines.strategies import registry
from baselines.strategies.common import SampledTarget, check_inputs, fov_array, guard_plan, with_midpoints

#: modules that hold machinery, not strategies
_INFRASTRUCTURE = ("registry", "common", "gaussian", "angle_solver")
#: the paper's strategy modules, imported first so that STRATEGIES lists them in its order; every
#: other module of the package is imported after them (alphabetically) and registers its own
_PAPER_MODULES = ("scale", "angles", "combined")
_others = sorted(m.name for m in pkgutil.iter_modules(__path__)
                 if m.name not in _INFRASTRUCTURE + _PAPER_MODULES and not m.name.startswith("_"))
for _name in _PAPER_MODULES + tuple(_others):
    importlib.import_module(f"{__name__}.{_name}")

from baselines.strategies.angles import make_constant_angles, make_variable_angles  # noqa: E402
from baselines.strategies.combined import make_combined  # noqa: E402
from baselines.strategies.gaussian import N_DELTA, GaussianFormationPlan, GaussianSum  # noqa: E402
from baselines.strategies.registry import Strategy  # noqa: E402
from baselines.strategies.scale import make_constant_scale, make_variable_scale, variable_scale_plan  # noqa: E402

__all__ = [
    "N_DELTA",
    "ONLINE",
    "STRATEGIES",
    "GaussianFormationPlan",
    "GaussianSum",
    "InfeasiblePlanError",
    "SampledTarget",
    "Strategy",
    "get_strategy",
    "make_combined",
    "make_constant_angles",
    "make_constant_scale",
    "make_plan",
    "make_variable_angles",
    "make_variable_scale",
    "plan_for_config",
    "registry",
    "variable_scale_plan",
]

#: every registered strategy name, in registration order
STRATEGIES: tuple[str, ...] = registry.names()
#: name -> whether it needs only the curvature bound (Section IV-G)
ONLINE: dict[str, bool] = {s.name: s.online for s in registry.strategies()}
get_strategy = registry.get


def make_plan(
    strategy: str,
    target: TargetMotion | None,
    *,
    formation_radii: ArrayLike,
    formation_angles: ArrayLike,
    fov_half_angle: ArrayLike,
    kappa_max: float | None = None,
    target_radius: float = 0.0,
    robot_safety_radius: float = 0.0,
    target_safety_radius: float = 0.0,
    alpha: float = 0.5,
    fov_margin: float = 0.0,
    times: np.ndarray | None = None,
    kappa_min: float | None = None,
    max_speed: ArrayLike | None = None,
    max_turn_rate: ArrayLike | None = None,
    obstacles: Sequence[Any] = (),
    obstacle_margin: float | None = None,
) -> FormationPlan:
    """Plan the formation with one of :data:`STRATEGIES` (Section IV).

    ``target`` may be None for the online strategies (``ONLINE[strategy]``) when ``kappa_max``
    (the curvature bound of Assumption 1, 1/m) is given; ``kappa_min`` optionally gives a signed
    lower curvature bound (default -kappa_max). ``fov_margin`` (rad) plans with beta - margin
    (Section IV-E). ``fov_half_angle`` (and ``max_speed``, ``max_turn_rate``) are one value for the
    team or one per robot (a heterogeneous team: each robot's constraints use its own). ``times`` is the grid the offline strategies check the FOV on (default: the
    target's knots; they also check every midpoint). ``alpha`` weights eq. 43 (combined only).
    ``obstacles`` (circles, polygons, walls of :mod:`enclose_env.obstacles`, or their config
    mappings; world frame) are planned around by the strategies whose registry entry lists the
    option (variable-scale: d(t) <= d_max(t), each robot's disc of robot_safety_radius +
    ``obstacle_margin`` m kept clear); any other strategy refuses them with a ValueError.
    Raises :class:`InfeasiblePlanError` when no plan satisfies the constraints, ``ValueError`` on
    bad input.
    """
    radii, angles = check_inputs(strategy, target, formation_radii, formation_angles, fov_half_angle,
                                 kappa_max, target_radius, robot_safety_radius, target_safety_radius,
                                 alpha, fov_margin)
    spec = registry.get(strategy)
    obstacles = tuple(obstacle_from(o) for o in (obstacles or ()))
    if (obstacles or obstacle_margin is not None) and "obstacles" not in spec.options:
        takes = [s.name for s in registry.strategies() if "obstacles" in s.options]
        raise ValueError(f"strategy {strategy!r} does not plan around obstacles (obstacles = {len(obstacles)} given); "
                         f"the ones that do: {takes}")
    if target is not None:  # refuse before allocating what cannot fit (N x T references)
        budget.check_plan(2 * (target.t.size if times is None else np.size(times)), len(angles))
    t0 = _time.perf_counter()
    sampled = None
    if target is not None:
        grid = target.t if times is None else np.asarray(times, dtype=float).ravel()
        if not spec.online:
            # offline plans are checked at every sample AND every midpoint, since controllers
            # evaluate references between samples (e.g. at t + dt/2)
            grid = with_midpoints(grid)
        sampled = SampledTarget.sample(target, grid)
    # the robots' unicycle limits (m/s, rad/s), for strategies that bound their references by them
    options = {"alpha": float(alpha), "max_speed": max_speed, "max_turn_rate": max_turn_rate,
               "obstacles": obstacles or None, "obstacle_margin": obstacle_margin}
    plan = spec.build(sampled, radii, angles, fov_array(fov_half_angle, angles.size), kappa_max=kappa_max,
                      target_radius=float(target_radius), robot_safety_radius=float(robot_safety_radius),
                      target_safety_radius=float(target_safety_radius), fov_margin=float(fov_margin),
                      kappa_min=kappa_min, **{k: options[k] for k in spec.options if options[k] is not None})
    if sampled is not None:  # never a non-finite plan, never one that leaves the FOV called feasible
        margin = guard_plan(plan, sampled, strategy, float(target_radius), float(fov_margin))
        # the strategies measure against beta - beta_R - fov_margin (what they plan with); reported
        # against the usable FOV beta - beta_R, the planning margin included
        planned = min(margin, float(plan.meta.get("min_fov_margin", margin)))
        plan.meta["min_fov_margin_planned"] = planned
        plan.meta["min_fov_margin"] = planned + float(fov_margin)
    plan.meta["solve_time_s"] = _time.perf_counter() - t0
    return plan


def plan_for_config(cfg: EnvConfig, strategy: str, target: TargetMotion | None, **kw: Any) -> FormationPlan:
    """:func:`make_plan` with the formation, FOV, size and safety radii of an :class:`EnvConfig`
    (per-robot cameras: :func:`~baselines.constraints.planning_fov_half_angle`), and its obstacles for
    the strategies that plan around them."""
    args = dict(
        formation_radii=cfg.radii,
        formation_angles=cfg.angles,
        fov_half_angle=C.planning_fov_half_angle(cfg),
        target_radius=cfg.target_radius,
        robot_safety_radius=cfg.robot_safety_radius,
        target_safety_radius=cfg.target_safety_radius,
        max_speed=cfg.max_speed,
        max_turn_rate=cfg.max_turn_rate,
    )
    if cfg.obstacles and "obstacles" in registry.get(strategy).options:
        args["obstacles"] = cfg.obstacles  # the others ignore the scene, as the rigid formation does
    if target is None and "kappa_max" not in kw and TARGETS[cfg.target].per_env:  # bounded by Assumption 1
        args["kappa_max"] = cfg.random_kappa_max
    args.update(kw)
    return make_plan(strategy, target, **args)
