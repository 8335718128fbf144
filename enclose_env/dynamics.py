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


def unicycle_arc(x, y, phi, v, omega, dt):
    """:func:`unicycle_step` that also returns cos and sin of the new heading, for free.

    The arc's half-turn ``h = omega dt / 2`` gives the chord factor sin(h) / h and, with cos(h), the
    rotation from the mid-step heading to the new one, so four trigonometric calls serve the step and
    the sensing that follows it (np.sinc would cost a where, a product and a division more).
    Returns x, y, phi (unwrapped), cos(phi), sin(phi).
    """
    half = (0.5 * dt) * omega
    sh, ch = np.sin(half), np.cos(half)
    factor = np.divide(sh, half, out=np.ones_like(half), where=half != 0.0)  # sin(h)/h, 1 at h = 0
    chord = (v * dt) * factor
    mid = phi + half
    cm, sm = np.cos(mid), np.sin(mid)
    return x + chord * cm, y + chord * sm, mid + half, cm * ch - sm * sh, sm * ch + cm * sh
