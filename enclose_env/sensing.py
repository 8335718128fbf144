"""What each robot's camera and range estimate see of the target (batched, pure)."""

from __future__ import annotations

import numpy as np

from .geometry import rotate_to_frame, wrap_angle


def relative_geometry(robots, target_xy):
    """Target position relative to each robot.

    robots (B, N, 3) x, y, phi; target_xy (B, 2). Returns dx, dy (world frame), range, and the target's
    position in each robot's body frame (fx, fy); each (B, N).
    """
    dx = target_xy[:, None, 0] - robots[..., 0]  # (B, N)
    dy = target_xy[:, None, 1] - robots[..., 1]  # (B, N)
    rng = np.hypot(dx, dy)
    fx, fy = rotate_to_frame(dx, dy, robots[..., 2])
    return dx, dy, rng, fx, fy


def projection(fx, fy, camera_angle):
    """beta_ti: the target's angle in each image, from its body-frame position; (B, N)."""
    return wrap_angle(np.arctan2(fy, fx) - camera_angle)


def usable_half_angle(fov_half_angle: float, target_radius: float, rng):
    """beta - beta_R with sin(beta_R) = R / d (Section IV-F); -inf-free: R >= d gives -pi/2."""
    if target_radius <= 0.0:
        return np.full_like(rng, fov_half_angle)
    ratio = np.clip(target_radius / np.maximum(rng, 1e-12), 0.0, 1.0)
    return fov_half_angle - np.arcsin(ratio)
