"""The one usable-FOV function (paper Section IV-F), shared by the kernel, the core, the planner's
constraints and the metrics.

A target of radius R seen from distance d subtends the half-angle beta_R with sin(beta_R) = R / d, so
the part of the camera's half field of view beta in which the target's centre may lie with the whole
target in the image is beta - beta_R. Where R >= d (the camera inside the target) beta_R = pi / 2.

:func:`usable_half_angle_scalar` is the formula (compiled, callable from other compiled code);
:func:`usable_half_angle` is the same formula as a numpy ufunc (broadcasts over arrays, accepts
scalars). Neither ever returns NaN or inf for finite inputs: d <= 0 counts as R >= d.
"""

from __future__ import annotations

import math

from enclose_env.util.compiled import njit_cached, vectorize_cached


@njit_cached(nogil=True)
def usable_half_angle_scalar(fov_half_angle: float, target_radius: float, d: float) -> float:
    """beta - asin(min(R / d, 1)) (Section IV-F); beta when R <= 0."""
    if target_radius <= 0.0:
        return fov_half_angle
    return fov_half_angle - math.asin(min(target_radius / max(d, 1e-12), 1.0))


@vectorize_cached(["float64(float64, float64, float64)"])
def usable_half_angle(fov_half_angle, target_radius, d):  # noqa: D103 - the ufunc form of the above
    return usable_half_angle_scalar(fov_half_angle, target_radius, d)


usable_half_angle.__doc__ = (
    "usable_half_angle(fov_half_angle, target_radius, d): the ufunc form of usable_half_angle_scalar "
    "(broadcasts; beta - asin(min(R / d, 1)), beta when R <= 0)."
)
