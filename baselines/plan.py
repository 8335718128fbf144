"""Formation plans: d_i(t), theta_i(t) and their derivatives, and the references they induce.

A plan is what a strategy of Section IV produces. It can be evaluated at any time (the expert needs
the references between samples, e.g. at t + dt/2), and turned into every robot's reference pose and
velocities through eq. 9-13 (:func:`enclose_env.references.compute_references`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enclose_env.geometry import camera_angles
from enclose_env.references import FormationState, References, compute_references
from enclose_env.target import TargetMotion

from baselines import constraints as C


@dataclass(frozen=True, eq=False)
class FormationPlan:
    """Base class. Subclasses implement :meth:`formation`.

    Attributes: ``strategy`` (name), ``formation_angles`` theta_0i (N,) (fixes the cameras),
    ``fov_half_angle`` beta the plan was made for, ``feasible``, ``meta`` (JSON-able summary).
    """

    strategy: str
    formation_angles: np.ndarray
    fov_half_angle: float | tuple[float, ...]  #: one camera model, or one half-angle per robot
    feasible: bool = True
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_robots(self) -> int:
        return int(np.asarray(self.formation_angles).size)

    @property
    def camera_angles(self) -> np.ndarray:
        return camera_angles(self.formation_angles)

    def formation(self, t) -> FormationState:
        """d, ddot, dddot, theta, thetadot, thetaddot at times ``t`` (T,), each (T, N)."""
        raise NotImplementedError

    def references(self, target: TargetMotion, t=None) -> References:
        """Reference trajectories (eq. 9-13) at times ``t`` (default: the target's knots)."""
        t = target.t if t is None else np.asarray(t, dtype=float)
        return compute_references(target.evaluate(t), self.formation(t), self.formation_angles)


@dataclass(frozen=True, eq=False)
class ConstantFormationPlan(FormationPlan):
    """Constant d_i and theta_i (the rigid formation, strategies A and C)."""

    radii: np.ndarray = None  # (N,)
    angles: np.ndarray = None  # (N,)

    def formation(self, t) -> FormationState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return FormationState.constant(self.radii, self.angles, t.size)


def rigid_plan(formation_radii, formation_angles, fov_half_angle: float | tuple[float, ...]) -> ConstantFormationPlan:
    """The desired formation held rigidly (d_i = d_0i, theta_i = theta_0i), as in the paper's Fig. 3."""
    radii = np.asarray(formation_radii, dtype=float)
    angles = np.asarray(formation_angles, dtype=float)
    return ConstantFormationPlan(
        strategy="rigid",
        formation_angles=angles,
        fov_half_angle=C.per_robot_value(fov_half_angle),
        meta={"strategy": "rigid"},
        radii=radii,
        angles=angles,
    )
