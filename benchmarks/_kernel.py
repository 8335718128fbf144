"""The bare numpy unicycle-plus-bearing kernel: the practical speed limit of a numpy step.

It does only what any such simulator must: integrate eq. 2 exactly over dt (arc) for B x N robots and
measure each robot's bearing to its target (one arctan2), with in-place operations and preallocated
buffers. No observation assembly, rewards, info or validation.
"""

from __future__ import annotations

import numpy as np


class BareKernel:
    def __init__(self, batch_size: int, n_robots: int, dt: float = 0.1, seed: int = 0):
        rng = np.random.default_rng(seed)
        shape = (batch_size, n_robots)
        self.x, self.y = rng.normal(size=shape), rng.normal(size=shape)
        self.phi = rng.uniform(-np.pi, np.pi, shape)
        self.tx, self.ty = np.zeros((batch_size, 1)), np.zeros((batch_size, 1))
        self.dt = dt
        self._half = np.empty(shape)
        self._chord = np.empty(shape)
        self._tmp = np.empty(shape)
        self._tmp2 = np.empty(shape)
        self.bearing = np.empty(shape)

    def step(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        half, chord, tmp, tmp2 = self._half, self._chord, self._tmp, self._tmp2
        np.multiply(omega, 0.5 * self.dt, out=half)
        np.multiply(half, 1.0 / np.pi, out=tmp)
        np.multiply(v, self.dt, out=chord)
        chord *= np.sinc(tmp)  # exact arc chord factor (no out= in np.sinc)
        np.add(self.phi, half, out=tmp)  # heading at mid-step
        np.cos(tmp, out=tmp2)
        tmp2 *= chord
        self.x += tmp2
        np.sin(tmp, out=tmp2)
        tmp2 *= chord
        self.y += tmp2
        self.phi += half
        self.phi += half
        np.subtract(self.ty, self.y, out=tmp)
        np.subtract(self.tx, self.x, out=tmp2)
        np.arctan2(tmp, tmp2, out=self.bearing)
        self.bearing -= self.phi
        return self.bearing
