"""What each robot's camera and range estimate see of the target (batched, pure)."""

from __future__ import annotations

import numpy as np



def usable_half_angle(fov_half_angle: float, target_radius: float, rng):
    """beta - beta_R with sin(beta_R) = R / d (Section IV-F); -inf-free: R >= d gives -pi/2."""
    if target_radius <= 0.0:
        return np.full_like(rng, fov_half_angle)
    ratio = np.clip(target_radius / np.maximum(rng, 1e-12), 0.0, 1.0)
    return fov_half_angle - np.arcsin(ratio)
