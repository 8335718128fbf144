"""Unicycle kinematics (paper eq. 1-2) as pure batched functions."""

from __future__ import annotations

import numpy as np


def unicycle_step(x, y, phi, v, omega, dt):
    """Exact integration of eq. 2 over ``dt`` with (v, omega) held constant: an arc.

    The chord has length ``v dt sinc(omega dt / 2)`` and points along ``phi + omega dt / 2``; written
    this way it is exact for every omega including 0 (no division, no branch). Works on any shape.
    """
    half = 0.5 * omega * dt
    chord = v * dt * np.sinc(half / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
    mid = phi + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), phi + omega * dt

