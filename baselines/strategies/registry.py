"""The one registry of formation strategies: name -> :class:`Strategy`.

Every strategy module of this package registers its strategies here at import
(``register(Strategy(...))``); the planner (:func:`baselines.strategies.make_plan`), the experts, the
CLI and the robustness studies read names, online/offline and descriptions from it and nowhere else.
Adding a strategy is a module in this package that calls :func:`register`, and a test.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

__all__ = ["Strategy", "get", "names", "register", "strategies"]


@dataclass(frozen=True)
class Strategy:
    """One formation strategy.

    ``build(target, radii, angles, fov_half_angle, *, kappa_max, kappa_min, target_radius,
    robot_safety_radius, target_safety_radius, fov_margin, **options)`` returns a
    :class:`~baselines.plan.FormationPlan` or raises
    :class:`~baselines.constraints.InfeasiblePlanError`; ``target`` is a
    :class:`~baselines.strategies.common.SampledTarget` (None only for online strategies, which then
    get the curvature bounds). ``online``: needs only the curvature bound, not the target's future
    (Section IV-G). ``options``: extra keyword arguments of :func:`make_plan` it takes (e.g. alpha).
    ``section``: where it comes from (the paper's section, or "extension").
    """

    name: str
    build: Callable
    online: bool
    description: str
    section: str = ""
    options: tuple[str, ...] = field(default_factory=tuple)


_REGISTRY: dict[str, Strategy] = {}


def register(strategy: Strategy) -> Strategy:
    """Add ``strategy`` under its name (a second registration of the same name is an error)."""
    if strategy.name in _REGISTRY and _REGISTRY[strategy.name] is not strategy:
        raise ValueError(f"strategy {strategy.name!r} is registered twice")
    _REGISTRY[strategy.name] = strategy
    return strategy


def get(name: str) -> Strategy:
    """The strategy called ``name``; ValueError naming the known ones otherwise."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"strategy = {name!r} is not one of {list(_REGISTRY)}") from None


def names() -> tuple[str, ...]:
    """Registered names, in registration order."""
    return tuple(_REGISTRY)


def strategies() -> tuple[Strategy, ...]:
    return tuple(_REGISTRY.values())
