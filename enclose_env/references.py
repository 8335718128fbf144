"""Reference trajectories of the robots for a formation plan (paper eq. 9-13, 15-17), in closed form.

Given the target's state and, per robot, the scale d_i(t), the angle theta_i(t) and their first two
time derivatives, this returns every robot's reference pose, forward speed v_ri (eq. 12), turn rate
omega_ri (eq. 13) and the target's projection beta_ri in its reference camera (eq. 15).

Everything is computed in the target's frame, where the reference velocity (eq. 10 rotated by -phi_t)
is ``p' = (v_t, 0) + ddot (cos th, sin th) + d (omega_t + thdot) (-sin th, cos th)``. Because a
rotation leaves the 2-D cross product unchanged, ``omega_ri = omega_t + (p' x p'') / |p'|^2`` with
``p''`` the derivative of ``p'`` in that frame: this is eq. 13 without its transcription hazards, and
the tests check it against finite differences of the heading (eq. 11).

Remark 1 (indeterminate 0/0 when v_ri = 0): the limit is omega_ri = omega_t, and the heading, which is
then free, is set so the target sits in the centre of the image (beta_ri = 0, i.e. eq. 15 with
beta_ri = 0). No NaN can come out of these functions for finite input.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from enclose_env.geometry import camera_angles, wrap_angle
from enclose_env.target import TargetState

#: below this reference speed (m/s) the heading is indeterminate (Remark 1).
V_EPS = 1e-9


class FormationState(NamedTuple):
    """Per-robot polar formation coordinates and derivatives; every field (T, N) (or broadcastable)."""

    d: np.ndarray
    ddot: np.ndarray
    dddot: np.ndarray
    theta: np.ndarray
    thetadot: np.ndarray
    thetaddot: np.ndarray

    @classmethod
    def constant(cls, d, theta, n_times: int) -> "FormationState":
        """A rigid formation: constant d_i and theta_i over ``n_times`` samples."""
        d = np.broadcast_to(np.asarray(d, dtype=float), np.shape(theta))
        theta = np.asarray(theta, dtype=float)
        d2 = np.broadcast_to(d, (n_times,) + theta.shape).copy()  # (T, N)
        th2 = np.broadcast_to(theta, (n_times,) + theta.shape).copy()  # (T, N)
        z = np.zeros_like(th2)
        return cls(d2, z, z.copy(), th2, z.copy(), z.copy())


class References(NamedTuple):
    """Reference trajectories; every field (T, N)."""

    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    bearing: np.ndarray

    @property
    def pose(self) -> np.ndarray:
        return np.stack([self.x, self.y, self.phi], axis=-1)  # (T, N, 3)

    @property
    def velocity(self) -> np.ndarray:
        return np.stack([self.v, self.omega], axis=-1)  # (T, N, 2)


def _slot_velocity(target: TargetState, f: FormationState):
    """p' of eq. 10 in the target frame (px, py), with the slot direction's rate psid and (cos,
    sin) of theta_i that its derivative reuses."""
    v = np.asarray(target.v, float)[..., None]
    w = np.asarray(target.omega, float)[..., None]
    c, s = np.cos(f.theta), np.sin(f.theta)
    psid = w + f.thetadot  # angular rate of the robot's slot direction
    px = v + f.ddot * c - f.d * psid * s
    py = f.ddot * s + f.d * psid * c
    return px, py, psid, c, s


def reference_velocity_target_frame(target: TargetState, f: FormationState):
    """Reference velocity p' (eq. 10) and its derivative p'' in the target frame; each (T, N)."""
    vd = np.asarray(target.vdot, float)[..., None]
    wd = np.asarray(target.omegadot, float)[..., None]
    px, py, psid, c, s = _slot_velocity(target, f)
    psidd = wd + f.thetaddot
    # d/dt in the target frame; (c, s)' = thdot (-s, c)
    k_perp = f.ddot * f.thetadot + f.ddot * psid + f.d * psidd  # coefficient of (-s, c)
    k_par = f.dddot - f.d * psid * f.thetadot  # coefficient of (c, s)
    pxd = vd + k_par * c - k_perp * s
    pyd = k_par * s + k_perp * c
    return px, py, pxd, pyd


def compute_references(target: TargetState, f: FormationState, formation_angles) -> References:
    """Robots' reference poses and velocities (eq. 9-13) and beta_ri (eq. 15).

    ``target`` fields are (T,); ``f`` fields are (T, N); ``formation_angles`` theta_0i (N,) fixes
    each camera at wrap(theta_0i + pi) from the robot's heading.
    """
    w = np.asarray(target.omega, float)[..., None]
    px, py, pxd, pyd = reference_velocity_target_frame(target, f)
    v2 = px * px + py * py
    vr = np.sqrt(v2)
    moving = vr > V_EPS
    safe_v2 = np.where(moving, v2, 1.0)
    omega_r = np.where(moving, w + (px * pyd - py * pxd) / safe_v2, w)
    xr, yr, phir, beta = _reference_pose_bearing(target, f, formation_angles, px, py, moving)
    return References(xr, yr, phir, vr, omega_r, beta)


def _reference_pose_bearing(target: TargetState, f: FormationState, formation_angles, px, py, moving):
    """The reference pose (eq. 9, 11) and beta_ri (eq. 15) from p' = (px, py) (the one formula of
    both :func:`compute_references` and :func:`reference_bearing`)."""
    theta0 = np.asarray(formation_angles, dtype=float)
    phit = np.asarray(target.phi, float)[..., None]
    rel_heading = np.where(moving, np.arctan2(py, px), f.theta - theta0)  # phi_r - phi_t
    phir = wrap_angle(phit + rel_heading)
    xr = np.asarray(target.x, float)[..., None] + f.d * np.cos(phit + f.theta)
    yr = np.asarray(target.y, float)[..., None] + f.d * np.sin(phit + f.theta)
    beta = projection_angle(
        np.asarray(target.x, float)[..., None] - xr,
        np.asarray(target.y, float)[..., None] - yr,
        phir,
        camera_angles(theta0),
    )
    return xr, yr, phir, beta


def reference_bearing(target: TargetState, f: FormationState, formation_angles) -> np.ndarray:
    """beta_ri (eq. 15) alone, the robots on their references: ``compute_references(...).bearing``
    bit for bit, without the reference velocities' derivatives (for Monte Carlo over many profiles)."""
    px, py, _, _, _ = _slot_velocity(target, f)
    v2 = px * px + py * py
    moving = np.sqrt(v2) > V_EPS
    return _reference_pose_bearing(target, f, formation_angles, px, py, moving)[3]


def projection_angle(dx, dy, heading, camera_angle):
    """beta_ti = wrap(atan2(dy, dx) - phi_i - camera_i): the target's angle in robot i's image."""
    return wrap_angle(np.arctan2(dy, dx) - heading - camera_angle)
