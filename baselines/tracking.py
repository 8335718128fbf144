"""Unicycle trajectory tracking: feed-forward of the reference velocities plus feedback on the pose
error expressed in the robot's frame (Kanayama et al., "A stable tracking control method for an
autonomous mobile robot", ICRA 1990), batched over any leading shape (typically (B, N)).

Law. With the error in the robot's frame

    e_x   =  cos(phi) (x_r - x) + sin(phi) (y_r - y)
    e_y   = -sin(phi) (x_r - x) + cos(phi) (y_r - y)
    e_phi =  wrap(phi_r - phi)

the commands are

    v     = v_r cos(e_phi) + k_x e_x
    omega = omega_r + v_r k_y e_y + k_phi sin(e_phi)

then saturated to |v| <= max_speed, |omega| <= max_turn_rate. (v_r, omega_r) are the reference
velocities of eq. 12-13 (paper); the pose reference is eq. 9 and 11.

Gains (defaults k_x = 1 1/s, k_y = 1 1/m^2, k_phi = 2 1/s). Linearised about the reference
(constant v_r > 0), the longitudinal error obeys e_x' = -k_x e_x + omega_r e_y and the lateral pair
e_y' = v_r e_phi - omega_r e_x, e_phi' = -k_y v_r^2 e_y - k_phi e_phi, so the lateral characteristic
polynomial is s^2 + k_phi s + k_y v_r^2: both roots are real and negative for v_r <= 1 m/s
(critically damped at v_r = 1 m/s), and a Lyapunov function V = (e_x^2 + e_y^2)/2 + (1 - cos e_phi)/k_y
has V' = -k_x e_x^2 - (k_phi / k_y) sin^2 e_phi <= 0 for the unsaturated continuous law, for any v_r
(Kanayama's argument; with the heading term not scaled by v_r it needs no sign condition). At
dt = 0.1 s the fastest continuous pole is at most k_phi = 2 1/s, so |pole dt| <= 0.2: the
zero-order-hold discretisation keeps every discrete pole inside the unit circle with a wide margin
(forward Euler would need |pole dt| < 2). The heading gain is not scaled by v_r so the heading still
converges when a reference speed passes through zero (Remark 1 of the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from enclose_env.geometry import rotate_to_frame, wrap_angle


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the Kanayama tracking law (module docstring). All must be finite and > 0."""

    k_x: float = 1.0  #: 1/s, longitudinal error gain
    k_y: float = 1.0  #: 1/m^2, lateral error gain (multiplied by v_r)
    k_phi: float = 2.0  #: 1/s, heading error gain

    def __post_init__(self) -> None:
        for name in ("k_x", "k_y", "k_phi"):
            val = float(getattr(self, name))
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"{name} = {val!r} is outside the allowed range (0, inf)")


def pose_error_robot_frame(pose: ArrayLike, ref_pose: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e_x, e_y, e_phi) of a reference pose w.r.t. the robot, in the robot's frame.

    ``pose``, ``ref_pose``: (..., 3) arrays x, y, phi. Returns three (...) arrays.
    """
    pose = np.asarray(pose, dtype=float)
    ref = np.asarray(ref_pose, dtype=float)
    ex, ey = rotate_to_frame(ref[..., 0] - pose[..., 0], ref[..., 1] - pose[..., 1], pose[..., 2])
    return ex, ey, wrap_angle(ref[..., 2] - pose[..., 2])


def tracking_command(
    ex: ArrayLike,
    ey: ArrayLike,
    ephi: ArrayLike,
    v_ref: ArrayLike,
    omega_ref: ArrayLike,
    max_speed: ArrayLike,
    max_turn_rate: ArrayLike,
    gains: TrackingGains | None = None,
) -> np.ndarray:
    """Kanayama law on errors already in the robot frame; returns (..., 2) (v, omega) in SI units,
    saturated to the limits. Every input broadcasts to a common shape (e.g. (B, N)); the limits too
    (one per robot, (N,), for a heterogeneous team)."""
    g = TrackingGains() if gains is None else gains
    for name, lim in (("max_speed", max_speed), ("max_turn_rate", max_turn_rate)):
        if not np.all((np.asarray(lim, dtype=float) > 0) & np.isfinite(lim)):
            raise ValueError(f"{name} = {lim!r} is outside the allowed range (0, inf)")
    ex, ey, ephi, v_ref, omega_ref = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (ex, ey, ephi, v_ref, omega_ref)))
    v = v_ref * np.cos(ephi) + g.k_x * ex
    w = omega_ref + v_ref * g.k_y * ey + g.k_phi * np.sin(ephi)
    out = np.stack([np.clip(v, -max_speed, max_speed), np.clip(w, -max_turn_rate, max_turn_rate)], axis=-1)
    # a non-finite reference must never become a command
    return np.where(np.isfinite(out), out, 0.0)


def track(pose: ArrayLike, ref_pose: ArrayLike, v_ref: ArrayLike, omega_ref: ArrayLike, max_speed: float,
          max_turn_rate: float, gains: TrackingGains | None = None) -> np.ndarray:
    """Tracking command (..., 2) for robot poses (..., 3) and reference poses (..., 3)."""
    ex, ey, ephi = pose_error_robot_frame(pose, ref_pose)
    return tracking_command(ex, ey, ephi, v_ref, omega_ref, max_speed, max_turn_rate, gains)
