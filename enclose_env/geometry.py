"""Small pure helpers on angles and planar frames shared by every module."""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle):
    """Wrap angles to [-pi, pi). Works on scalars and arrays of any shape.

    Written with floor rather than ``%``: numpy's float modulo is about 8x slower, and this runs in
    every step."""
    a = np.asarray(angle, dtype=float)
    return a - TWO_PI * np.floor((a + np.pi) * (1.0 / TWO_PI))


def rotate_to_frame(dx, dy, heading):
    """Express a world-frame vector (dx, dy) in a frame rotated by `heading`."""
    c, s = np.cos(heading), np.sin(heading)
    return c * dx + s * dy, -s * dx + c * dy


def default_formation_angles(n_robots: int) -> np.ndarray:
    """Paper eq. 6: theta_0i = pi (2 i / N - 1), i = 1..N (robot i-1 in code). The last one is +pi."""
    i = np.arange(1, n_robots + 1)
    return np.pi * (2.0 * i / n_robots - 1.0)  # (N,)


def camera_angles(formation_angles, camera_offsets=0.0) -> np.ndarray:
    """Fixed camera axis of each robot relative to its heading: wrap(theta_0i + pi) (Section II), turned
    by each camera's mounting offset delta_i (``EnvConfig.camera_offset``; 0 in the paper)."""
    return wrap_angle(np.asarray(formation_angles, dtype=float) + np.pi + np.asarray(camera_offsets, dtype=float))


def check_finite(name: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[0]
        raise ValueError(f"{name} must be finite, got {bad!r}")
