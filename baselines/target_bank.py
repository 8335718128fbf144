"""A seeded bank of random targets for planner studies (existence of plans, strategy comparisons).

Target ``k`` of the bank is drawn from ``np.random.default_rng(seed + k)``: two-sided curvature
(:func:`enclose_env.target.smooth_random`) for k % 3 == 0, turning left only for k % 3 == 1 and
right only for k % 3 == 2 (a one-sided curvature in [0.1, 0.955] kappa_max, as a designed slalom or a
racing line has), with kappa_max drawn in [pi/24, pi/10] 1/m.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env.target import TargetMotion, smooth_random

__all__ = ["bank_target"]


def bank_target(k: int, *, seed: int = 0, duration: float = 60.0, dt: float = 0.1) -> TargetMotion:
    """The bank's target number ``k`` (see the module docstring)."""
    rng = np.random.default_rng(seed + k)
    kappa_max = float(rng.uniform(math.pi / 24, math.pi / 10))
    tm = smooth_random(rng, duration=duration, dt=dt, kappa_max=kappa_max)
    side = k % 3
    if side == 0:
        return tm
    s = 1.0 if side == 1 else -1.0
    kap = tm.omega / tm.v  # v >= 0.3 m/s: well defined
    kdot = (tm.omegadot - kap * tm.vdot) / tm.v
    k1 = s * (0.1 * kappa_max + 0.45 * (kap + 0.95 * kappa_max))
    k1dot = s * 0.45 * kdot
    return TargetMotion.from_velocity_profile(tm.t, tm.v, k1 * tm.v, tm.vdot, k1dot * tm.v + k1 * tm.vdot,
                                              phi0=float(tm.phi[0]), name="left" if s > 0 else "right")
