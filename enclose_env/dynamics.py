"""Unicycle kinematics (paper eq. 1-2): the exact arc of one step, once.

:func:`arc_step` is the one implementation, a compiled scalar function that the simulation kernel
(:mod:`enclose_env._kernels`), the evasive target (:mod:`enclose_env.evader`) and every batched form
here call; :func:`unicycle_step` (one step, any shape) and :func:`unicycle_chain` (D steps in a row)
are those batched forms, for the estimator and the experts' dead reckoning and delay compensation.
So the simulator, its estimator and the experts integrate a command with the same floating-point
operations.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.util.compiled import njit_cached


@njit_cached(nogil=True, inline="always")
def arc_step(x: float, y: float, phi: float, v: float, omega: float, dt: float):
    """Exact integration of eq. 2 over ``dt`` with (v, omega) held constant: an arc.

    x += (v / omega) (sin(phi + omega dt) - sin phi), y -= (v / omega) (cos(phi + omega dt) - cos phi),
    phi += omega dt, written as the chord: with h = omega dt / 2 the robot moves ``v dt sin(h) / h``
    along ``phi + h`` (the straight line, chord v dt, where h = 0; sin(h) / h is exact for every other
    h, however small, so there is no cancellation near the limit). Returns (x', y', phi', cos phi',
    sin phi'): phi' = (phi + h) + h unwrapped, and its cosine and sine from the half-angle rotation
    (what the kernel needs next, without two more transcendental calls)."""
    half = 0.5 * dt * omega
    sh, chh = math.sin(half), math.cos(half)
    factor = sh / half if half != 0.0 else 1.0
    chord = v * dt * factor
    mid = phi + half
    cm, sm = math.cos(mid), math.sin(mid)
    return x + chord * cm, y + chord * sm, mid + half, cm * chh - sm * sh, sm * chh + cm * sh


@njit_cached(nogil=True)
def _step_flat(x, y, phi, v, omega, dt, out) -> None:
    for j in range(x.shape[0]):
        out[0, j], out[1, j], out[2, j], _, _ = arc_step(x[j], y[j], phi[j], v[j], omega[j], dt[j])


@njit_cached(nogil=True)
def _chain_flat(x, y, phi, v, omega, dt, out) -> None:
    for j in range(x.shape[0]):
        xj, yj, pj = x[j], y[j], phi[j]
        for i in range(v.shape[0]):
            xj, yj, pj, _, _ = arc_step(xj, yj, pj, v[i, j], omega[i, j], dt)
        out[0, j], out[1, j], out[2, j] = xj, yj, pj


def _flat(*arrays) -> tuple[tuple[int, ...], list[np.ndarray]]:
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return b[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in b]


def unicycle_step(x, y, phi, v, omega, dt):
    """:func:`arc_step` over arrays: every argument broadcasts to one shape (any, scalars included);
    returns (x', y', phi') of that shape (phi' unwrapped)."""
    shape, flat = _flat(x, y, phi, v, omega, dt)
    out = np.empty((3, flat[0].size))
    _step_flat(*flat, out)
    return out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape)


def unicycle_chain(x, y, phi, v, omega, dt: float):
    """The pose after the steps i = 0..D-1 of (v[i], omega[i]) from (x, y, phi): D :func:`arc_step`
    in a row. ``v``, ``omega``: (D, ...); ``x``, ``y``, ``phi`` broadcast with their trailing shape.
    Returns (x', y', phi') of the broadcast shape (phi' unwrapped)."""
    v, omega = np.broadcast_arrays(np.asarray(v, dtype=np.float64), np.asarray(omega, dtype=np.float64))
    D = v.shape[0]
    shape, (x, y, phi, _) = _flat(x, y, phi, v[0] if D else np.zeros(v.shape[1:]))
    vv = np.ascontiguousarray(np.broadcast_to(v, (D,) + shape)).reshape(D, x.size)
    ww = np.ascontiguousarray(np.broadcast_to(omega, (D,) + shape)).reshape(D, x.size)
    out = np.empty((3, x.size))
    _chain_flat(x, y, phi, vv, ww, float(dt), out)
    return out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape)
