"""Each robot's estimate of the target's velocities from its own relative measurements (Section IV-G).

The paper assumes "the estimation of the current velocities of the target (e.g. by means of a state
observer implemented in each robot)". This is that observer, one per robot, batched over (B, N), with
no communication between robots.

Inputs per robot and step (after the env's noise and latency): the target's bearing in the image
beta, its range, and its heading relative to the robot's; and the robot's own (v, omega) command
(odometry). It never reads the true velocity columns of the measurement.

Method (three linear Kalman filters, identical models, vectorised over (B, N)):

1. Odometry. The robot integrates its own pose (x_o, y_o, phi_o) in its own start frame from its
   (v, omega) commands with the same exact arc as the simulator (eq. 2). With a measurement latency of
   L steps it keeps the last L + 1 poses and pairs each delayed measurement with the pose it was
   taken from.
2. Measurement in the odometry frame (an inertial frame): target position
   p = (x_o, y_o) + R(phi_o) range (cos, sin)(beta + camera_i) and heading phi_t = phi_o + rel_heading
   (unwrapped against the prediction).
3. Filters: x and y each with a white-jerk (constant-acceleration) model, state (p, p', p''); and the
   heading with the same model, state (phi_t, omega_t, omegadot_t). Process noise spectral densities
   ``q_position`` (m^2/s^5) and ``q_heading`` (rad^2/s^5). Measurement variances
   R_p = range_noise_std^2 + (range bearing_noise_std)^2 (an isotropic bound on the polar
   covariance, so x and y decouple) and R_phi = 2 bearing_noise_std^2 (the relative heading carries the
   bearing noise), each floored at (1 mm)^2 and (1e-4 rad)^2 so the filters stay well conditioned
   without noise.
4. Output: for a unicycle p' = v_t (cos phi_t, sin phi_t) and the tangential part of p'' is vdot_t, so
   v_t = p' . u, vdot_t = p'' . u with u = (cos, sin)(phi_t estimate); omega_t and omegadot_t come from
   the heading filter.

At a reset the state starts at the first measurement with zero velocities and a wide prior
(1 m/s, 1 m/s^2, 1 rad/s, 1 rad/s^2 std), so the estimate settles within a few seconds.

Dropouts (camera sensing): where ``valid`` is False the robot has no measurement this step; its
filters only predict, so the velocity estimate continues through the gap instead of freezing. An
undamped white-jerk prediction extrapolates the last acceleration without bound (a few seconds of
a noisy acceleration estimate already give m/s of velocity error), so while predicting blind the
accelerations decay with time constant ``DROPOUT_TAU`` = 2 s (a Singer-type model): the velocity
can change by at most about the last acceleration times 2 s. A
robot that has never measured the target starts its filters at its first measurement and reports
zeros until then.
"""

from __future__ import annotations

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.dynamics import unicycle_step
from enclose_env.geometry import camera_angles, wrap_angle

_PRIOR_STD = (1.0, 1.0)  # velocity, acceleration prior std (m/s, m/s^2 and rad/s, rad/s^2)
#: time constant (s) of the decay of the estimated accelerations while a robot predicts blind
DROPOUT_TAU = 2.0


def _ca_model(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the discrete white-jerk model with state (position, rate, acceleration)."""
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = q * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return F, Q


class TargetVelocityEstimator:
    """Per-robot Kalman estimate of (v_t, omega_t, vdot_t, omegadot_t); see the module docstring.

    ``update(meas (B, N, 7), own_vel (B, N, 2), mask_reset (B,) bool or None) -> (B, N, 4)`` with
    measurement columns (beta, range, rel_heading, ...) as :meth:`EncloseCore._measure` builds them.
    """

    def __init__(self, cfg: EnvConfig, batch_size: int, q_position: float = 1e-3, q_heading: float = 1e-5) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size = {batch_size!r} is outside the allowed range [1, inf)")
        for name, q in (("q_position", q_position), ("q_heading", q_heading)):
            if not (np.isfinite(q) and q > 0):
                raise ValueError(f"{name} = {q!r} is outside the allowed range (0, inf)")
        self.cfg = cfg
        self.B, self.N = int(batch_size), cfg.n_robots
        self.dt = cfg.dt
        self.camera = camera_angles(cfg.angles, cfg.camera_offsets)  # (N,)
        self.F_pos, self.Q_pos = _ca_model(cfg.dt, q_position)
        self.F_phi, self.Q_phi = _ca_model(cfg.dt, q_heading)
        self.r_pos_floor = 1e-3**2
        self.r_phi = max(2.0 * cfg.bearing_noise_std**2, 1e-4**2)
        L = cfg.latency_steps
        self.odo = np.zeros((L + 1, self.B, self.N, 3))  # (L + 1, B, N, 3) odometry poses, newest last
        self.x = np.zeros((3, self.B, self.N, 3))  # (filter x/y/phi, B, N, state)
        self.P = np.zeros((3, self.B, self.N, 3, 3))  # covariances
        self._decay = float(np.exp(-cfg.dt / DROPOUT_TAU))
        self._fresh = np.ones((self.B, self.N), dtype=bool)  # no measurement since the reset yet

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the envs in ``mask`` (B,) bool; their next update starts from its measurement."""
        mask = np.ones(self.B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.B,):
            raise ValueError(f"mask must have shape ({self.B},), got {mask.shape}")
        self._fresh[mask] = True

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _predict(x, P, F, Q):
        x = np.einsum("ij,...j->...i", F, x)
        P = np.einsum("ij,...jk,lk->...il", F, P, F) + Q
        return x, P

    @staticmethod
    def _correct(x, P, z, r):
        """Scalar measurement of the first state component; z, r (...,)."""
        s = P[..., 0, 0] + r  # (...,)
        k = P[..., :, 0] / s[..., None]  # (..., 3)
        x = x + k * (z - x[..., 0])[..., None]
        P = P - k[..., :, None] * P[..., 0, None, :]
        P = 0.5 * (P + np.swapaxes(P, -1, -2))  # keep it symmetric against rounding
        return x, P

    def update(self, meas: np.ndarray, own_vel: np.ndarray, mask_reset: np.ndarray | None = None,
               valid: np.ndarray | None = None) -> np.ndarray:
        """One filter step; returns the estimates (B, N, 4): v_t, omega_t, vdot_t, omegadot_t.
        ``valid`` (B, N) bool: which robots measured the target this step (None: all); the others
        predict only."""
        meas = np.asarray(meas, dtype=float)
        own_vel = np.asarray(own_vel, dtype=float)
        if meas.shape[:2] != (self.B, self.N) or meas.shape[-1] < 3:
            raise ValueError(f"meas must have shape ({self.B}, {self.N}, 7), got {meas.shape}")
        if own_vel.shape != (self.B, self.N, 2):
            raise ValueError(f"own_vel must have shape ({self.B}, {self.N}, 2), got {own_vel.shape}")
        restart = np.zeros(self.B, dtype=bool) if mask_reset is None else np.asarray(mask_reset, dtype=bool)
        env_new = restart | self._fresh.all(axis=1)  # envs whose odometry restarts at the origin
        self._fresh[restart] = True
        ok = np.ones((self.B, self.N), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        fresh = self._fresh & ok  # robots whose filters start at this measurement
        cfg = self.cfg
        # 1. odometry (a fresh env restarts at its own origin with no motion yet)
        o = self.odo[-1]
        x, y, phi = unicycle_step(o[..., 0], o[..., 1], o[..., 2], own_vel[..., 0], own_vel[..., 1], self.dt)
        new = np.stack([x, y, wrap_angle(phi)], axis=-1)
        new[env_new] = 0.0
        self.odo[:-1] = self.odo[1:]
        self.odo[-1] = new
        self.odo[:, env_new] = 0.0
        pose = self.odo[0]  # the pose the (possibly delayed) measurement was taken from
        # 2. measurement in the odometry frame
        beta, rng, relh = meas[..., 0], meas[..., 1], meas[..., 2]
        ang = pose[..., 2] + beta + self.camera
        zx = pose[..., 0] + rng * np.cos(ang)
        zy = pose[..., 1] + rng * np.sin(ang)
        zphi = pose[..., 2] + relh
        r_pos = np.maximum(cfg.range_noise_std**2 + (rng * cfg.bearing_noise_std) ** 2, self.r_pos_floor)
        # 3. filters
        X, P = self.x, self.P
        for f, (F, Q) in enumerate(((self.F_pos, self.Q_pos), (self.F_pos, self.Q_pos), (self.F_phi, self.Q_phi))):
            X[f], P[f] = self._predict(X[f], P[f], F, Q)
        zphi = X[2, ..., 0] + wrap_angle(zphi - X[2, ..., 0])  # unwrap against the prediction
        if np.any(fresh):
            for f, z in enumerate((zx, zy, zphi)):
                X[f][fresh] = 0.0
                X[f][fresh, 0] = z[fresh]
            P[:, fresh] = np.diag([0.0, _PRIOR_STD[0] ** 2, _PRIOR_STD[1] ** 2])
            P[0, fresh, 0, 0] = r_pos[fresh]
            P[1, fresh, 0, 0] = r_pos[fresh]
            P[2, fresh, 0, 0] = self.r_phi
        for f, (z, r) in enumerate(((zx, r_pos), (zy, r_pos), (zphi, np.full_like(zx, self.r_phi)))):
            xc, pc = self._correct(X[f], P[f], z, r)
            if valid is None:
                X[f], P[f] = xc, pc
            else:
                xb, pb = X[f].copy(), P[f].copy()  # blind: predicted, accelerations decaying
                xb[..., 2] *= self._decay
                pb[..., 2, :] *= self._decay
                pb[..., :, 2] *= self._decay
                X[f] = np.where(ok[..., None], xc, xb)
                P[f] = np.where(ok[..., None, None], pc, pb)
        X[2, ..., 0] = wrap_angle(X[2, ..., 0])
        self._fresh &= ~ok
        # 4. unicycle velocities
        c, s = np.cos(X[2, ..., 0]), np.sin(X[2, ..., 0])
        out = np.stack(
            [
                X[0, ..., 1] * c + X[1, ..., 1] * s,
                X[2, ..., 1],
                X[0, ..., 2] * c + X[1, ..., 2] * s,
                X[2, ..., 2],
            ],
            axis=-1,
        )
        out[self._fresh] = 0.0  # never measured: no estimate yet
        return np.where(np.isfinite(out), out, 0.0)
