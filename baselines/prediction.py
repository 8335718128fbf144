"""Delay compensation for the experts: bring a measurement that is ``d`` steps old up to now.

With a measurement latency of ``d`` steps (``EnvConfig.latency_steps``), a robot at step k observes
the target as seen from its own pose of step k - d (relative position f, relative heading rel) and the
target's velocities of step k - d. Tracking that stale error directly feeds back a quantity that
lags the commands by d dt, and the Kanayama loop loses its phase margin: at dt = 0.1 s it goes
unstable between 6 and 7 steps (0.6-0.7 s).

The compensation is a Smith-predictor-style forward model, using only what the robot has:

1. its own motion since the measurement: the d commands (v, omega) it applied in the window
   [k - d, k - 1] (it knows them; the observation's ``last_v``/``last_omega`` also reports each one),
   integrated with the same exact arc as the simulator (eq. 2), from its pose of step k - d as the
   origin;
2. the target's motion over the same window: a unicycle started at the measured relative pose with
   the measured (v_t, omega_t) extrapolated to second order by (vdot_t, omegadot_t) and their own
   rates (the expert's backward differences of the observed derivatives), also on exact arcs with
   the velocities of each step's midpoint (v_t is kept >= 0, as the planner assumes);
3. the current relative pose (position in the robot's present frame, relative heading) and the
   target's velocities and their derivatives at step k, from 1 and 2. The derivatives matter: the
   feed-forward omega_ri is far more sensitive to omegadot_t than to omega_t near a slow reference
   (see ``baselines.experts.estimate.TargetEstimate._second_derivatives``), so a stale omegadot_t alone pushes a robot that sits
   on the FOV edge (strategies A and C) out of it.

With exact velocity data and no noise the prediction error is that of the Taylor extrapolation of
the target's velocities over d dt, so the loop behaves almost as if there were no latency. The window is ``min(k, latency)`` steps: before step ``latency`` the env repeats the
first measurement of the episode (see ``EncloseCore._measure``).
"""

from __future__ import annotations

import numpy as np

from enclose_env.dynamics import unicycle_chain
from enclose_env.geometry import wrap_angle


def arc_chain(x: np.ndarray, y: np.ndarray, phi: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose after the steps j = 0..D-1 of (v[j], omega[j]) (arrays (D, ...)) from (x, y, phi): the
    composition of D exact arcs, the simulator's own (:func:`enclose_env.dynamics.unicycle_chain`)."""
    return unicycle_chain(x, y, phi, v, omega, dt)


def integrate_commands(commands: np.ndarray, active: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose (x, y, phi) reached from the origin by applying ``commands`` (D, ..., 2) in SI units, step
    j only where ``active`` (D, ...) is true (inactive steps leave the pose unchanged)."""
    v = np.where(active, commands[..., 0], 0.0)
    w = np.where(active, commands[..., 1], 0.0)
    zero = np.zeros(v.shape[1:])
    return arc_chain(zero, zero, zero, v, w, dt)


def extrapolate(value: np.ndarray, rate: np.ndarray, accel: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Second-order Taylor extrapolation value + rate s + accel s^2 / 2."""
    return value + rate * s + 0.5 * accel * s * s


def predict_target(x: np.ndarray, y: np.ndarray, phi: np.ndarray, v: np.ndarray, omega: np.ndarray,
                   vdot: np.ndarray, omegadot: np.ndarray, steps: np.ndarray, dt: float,
                   vddot: np.ndarray | float = 0.0, omegaddot: np.ndarray | float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Target pose after ``steps`` (broadcastable integer array) steps of dt, from pose (x, y, phi)
    with speed and turn rate extrapolated to second order (:func:`extrapolate`; the speed kept >= 0),
    s the time since the start, each step an exact arc at the step's midpoint velocities."""
    steps = np.asarray(steps)
    n = int(np.max(steps)) if steps.size else 0
    x, y, phi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x, y, phi)))
    if n == 0:
        return x.copy(), y.copy(), phi.copy()
    j = np.arange(n).reshape((n,) + (1,) * x.ndim)
    on = j < steps
    s = (j + 0.5) * dt
    vj = np.where(on, np.maximum(extrapolate(v, vdot, vddot, s), 0.0), 0.0)
    wj = np.where(on, extrapolate(omega, omegadot, omegaddot, s), 0.0)
    return arc_chain(x, y, phi, vj, wj, dt)


def compensate(fx: np.ndarray, fy: np.ndarray, rel: np.ndarray, vt: np.ndarray, wt: np.ndarray,
               vdt: np.ndarray, wdt: np.ndarray, commands: np.ndarray, active: np.ndarray,
               steps: np.ndarray, dt: float, vdd: np.ndarray | float = 0.0, wdd: np.ndarray | float = 0.0
               ) -> tuple[np.ndarray, ...]:
    """The measurement (fx, fy, rel, vt, wt) taken ``steps`` steps ago, moved to the present.

    ``fx, fy``: target position in the robot's frame at the measurement; ``rel``: target heading minus
    robot heading then; ``vt, wt, vdt, wdt``: the target's velocities then; ``commands`` (D, ..., 2):
    the robot's commands of the window, oldest first, row j applied j steps after the measurement,
    used where ``active`` (D, ...) is true (``active[j] = j < steps``); ``vdd, wdd``: the second
    derivatives of the target's velocities then (0: linear extrapolation). Returns the present
    (fx, fy, rel, vt, wt, vdt, wdt), every array of the broadcast shape of the inputs."""
    rx, ry, rphi = integrate_commands(commands, active, dt)
    tx, ty, tphi = predict_target(fx, fy, rel, vt, wt, vdt, wdt, steps, dt, vdd, wdd)
    dx, dy = tx - rx, ty - ry
    c, s = np.cos(rphi), np.sin(rphi)
    tau = steps * dt
    return (c * dx + s * dy, -s * dx + c * dy, wrap_angle(tphi - rphi),
            np.maximum(extrapolate(vt, vdt, vdd, tau), 0.0), extrapolate(wt, wdt, wdd, tau),
            vdt + vdd * tau, wdt + wdd * tau)
