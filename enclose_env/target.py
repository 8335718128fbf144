"""Target motion (paper eq. 1): a C1 velocity profile and the pose it integrates to.

A :class:`TargetMotion` holds knots ``t`` (K,) with the target's forward speed ``v``, turn rate
``omega`` and their time derivatives ``vdot``, ``omegadot``. Between knots the velocities are the
cubic Hermite interpolants of (value, derivative), so the profile is C1 as Assumption 1 asks. The pose
(x, y, phi) is the exact integral of eq. 1 for that profile: phi is the closed-form integral of the
cubic, and x, y use 8-point Gauss-Legendre quadrature per knot interval, which is exact to rounding for
these smooth integrands (checked against the analytic ellipse in the tests).

Generators: :func:`paper_ellipse` (the scenario of ``shared/paper/README.md``), :func:`straight_line`,
:func:`circle`, :func:`figure_eight`, :func:`smooth_random` (seeded, bounded curvature) and
:func:`from_csv` (header ``t,v,omega``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from enclose_env.util.compiled import njit_cached
from enclose_env.geometry import check_finite
from enclose_env.target_csv import (  # noqa: F401 (re-exported: the profile limits are part of this module's API)
    PROFILE_MAX_SAMPLES, PROFILE_MAX_SPAN, PROFILE_MIN_STEP, PROFILE_RANGES, check_profile_range,
)
from enclose_env.target_csv import csv_where, load_columns

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_GL_NODES01 = 0.5 * (_GL_NODES + 1.0)  # nodes on [0, 1]
_GL_WEIGHTS01 = 0.5 * _GL_WEIGHTS


class TargetState(NamedTuple):
    """Target pose and velocities at some times; every field has the shape of the query times."""

    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    vdot: np.ndarray
    omegadot: np.ndarray


def _hermite(s, h, p0, m0, p1, m1):
    """Cubic Hermite value and derivative at local time s in [0, h]."""
    u = s / h
    u2, u3 = u * u, u * u * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    val = h00 * p0 + h10 * h * m0 + h01 * p1 + h11 * h * m1
    d00 = (6 * u2 - 6 * u) / h
    d10 = 3 * u2 - 4 * u + 1
    d01 = (-6 * u2 + 6 * u) / h
    d11 = 3 * u2 - 2 * u
    der = d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1
    return val, der


def _hermite_integral(s, h, p0, m0, p1, m1):
    """Closed-form integral of the cubic Hermite from 0 to s."""
    u = s / h
    u2, u3, u4 = u * u, u**3, u**4
    i00 = u4 / 2 - u3 + u
    i10 = u4 / 4 - 2 * u3 / 3 + u2 / 2
    i01 = -u4 / 2 + u3
    i11 = u4 / 4 - u3 / 3
    return h * (i00 * p0 + i10 * h * m0 + i01 * p1 + i11 * h * m1)


@dataclass(frozen=True, eq=False)
class TargetMotion:
    """A unicycle target's C1 velocity profile on knots ``t`` and its pose (eq. 1).

    Build it with :meth:`from_velocity_profile` or a generator; the constructor expects consistent
    arrays and is what they call. All arrays are (K,).
    """

    t: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    vdot: np.ndarray
    omegadot: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    name: str = "custom"

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_velocity_profile(
        cls,
        t,
        v,
        omega,
        vdot=None,
        omegadot=None,
        *,
        x0: float = 0.0,
        y0: float = 0.0,
        phi0: float = 0.0,
        name: str = "custom",
        pose=None,
    ) -> "TargetMotion":
        """Validate a sampled profile and integrate its pose.

        ``vdot``/``omegadot`` default to second-order finite differences of ``v``/``omega``. ``pose``
        optionally gives the exact (x, y, phi) at the knots (analytic generators do); otherwise it is
        integrated from (x0, y0, phi0).
        """
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float)
        omega = np.asarray(omega, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
        for nm, arr in (("v", v), ("omega", omega)):
            if arr.shape != t.shape:
                raise ValueError(f"{nm} must have the shape of t {t.shape}, got {arr.shape}")
        for nm, arr in (("t", t), ("v", v), ("omega", omega)):
            if not np.all(np.isfinite(arr)):
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ValueError(f"{nm}[{k}] must be finite, got {arr[k]!r}")
        dts = np.diff(t)
        if np.any(dts <= 0):
            k = int(np.flatnonzero(dts <= 0)[0]) + 1
            raise ValueError(
                f"t must be strictly increasing: t[{k}] = {t[k]!r} <= t[{k - 1}] = {t[k - 1]!r}"
            )
        edge = 2 if t.size >= 3 else 1  # second-order one-sided differences need 3 samples
        vdot = np.gradient(v, t, edge_order=edge) if vdot is None else np.asarray(vdot, float)
        omegadot = (
            np.gradient(omega, t, edge_order=edge) if omegadot is None else np.asarray(omegadot, float)
        )
        check_finite("vdot", vdot)
        check_finite("omegadot", omegadot)
        for nm, val in (("x0", x0), ("y0", y0), ("phi0", phi0)):
            if not math.isfinite(float(val)):
                raise ValueError(f"{nm} must be finite, got {val!r}")
        if pose is None:
            x, y, phi = _integrate_pose(t, v, omega, vdot, omegadot, x0, y0, phi0)
        else:
            x, y, phi = (np.asarray(p, dtype=float) for p in pose)
        return cls(t, v, omega, vdot, omegadot, x, y, phi, name)

    # ------------------------------------------------------------------ queries
    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def curvature(self) -> np.ndarray:
        """kappa_t = |omega_t / v_t| at the knots (T,). Target at rest (v = omega = 0): 0.
        Turning on the spot (v = 0, omega != 0): inf, which violates any finite bound."""
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.abs(self.omega) / np.abs(self.v)
        k = np.where(np.abs(self.omega) == 0.0, 0.0, k)
        return k

    @property
    def max_curvature(self) -> float:
        """kappa_t_max of Assumption 1, measured on the knots."""
        return float(np.max(self.curvature()))

    def check_curvature_bound(self, kappa_max: float) -> None:
        """Raise ValueError naming the first knot where kappa_t exceeds ``kappa_max`` (Assumption 1)."""
        if not (kappa_max > 0 and math.isfinite(kappa_max)):
            raise ValueError(f"kappa_max must be finite and > 0, got {kappa_max!r}")
        k = self.curvature()
        bad = np.flatnonzero(k > kappa_max * (1 + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise ValueError(
                f"target curvature {k[j]:.6g} 1/m at t = {self.t[j]:.6g} s exceeds the bound "
                f"kappa_max = {kappa_max:.6g} 1/m (Assumption 1); {bad.size} knots violate it"
            )

    def velocities(self, times) -> tuple[np.ndarray, np.ndarray]:
        """(v_t, omega_t) at arbitrary ``times`` (clipped to the knots' span): the interpolation of
        :meth:`evaluate` without its pose quadrature, for callers that need only the velocities
        (the planner's curvature search)."""
        times = np.clip(np.asarray(times, dtype=float), self.t[0], self.t[-1])
        j = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        h = self.t[j + 1] - self.t[j]
        s = times - self.t[j]
        v, _ = _hermite(s, h, self.v[j], self.vdot[j], self.v[j + 1], self.vdot[j + 1])
        w, _ = _hermite(s, h, self.omega[j], self.omegadot[j], self.omega[j + 1], self.omegadot[j + 1])
        return v, w

    def evaluate(self, times) -> TargetState:
        """Pose and velocities at arbitrary ``times`` within [t0, tK] (clipped to it)."""
        times = np.clip(np.asarray(times, dtype=float), self.t[0], self.t[-1])
        j = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        h = self.t[j + 1] - self.t[j]
        s = times - self.t[j]
        v0, v1, a0, a1 = self.v[j], self.v[j + 1], self.vdot[j], self.vdot[j + 1]
        w0, w1, b0, b1 = self.omega[j], self.omega[j + 1], self.omegadot[j], self.omegadot[j + 1]
        v, vdot = _hermite(s, h, v0, a0, v1, a1)
        omega, omegadot = _hermite(s, h, w0, b0, w1, b1)
        phi = self.phi[j] + _hermite_integral(s, h, w0, b0, w1, b1)
        # Gauss-Legendre on [0, s] of v(r) (cos, sin)(phi(r))
        r = s[..., None] * _GL_NODES01  # (..., 8)
        hh = h[..., None]
        vr, _ = _hermite(r, hh, v0[..., None], a0[..., None], v1[..., None], a1[..., None])
        pr = self.phi[j][..., None] + _hermite_integral(
            r, hh, w0[..., None], b0[..., None], w1[..., None], b1[..., None]
        )
        x = self.x[j] + s * np.sum(_GL_WEIGHTS01 * vr * np.cos(pr), axis=-1)
        y = self.y[j] + s * np.sum(_GL_WEIGHTS01 * vr * np.sin(pr), axis=-1)
        return TargetState(x, y, phi, v, omega, vdot, omegadot)

    def knots_state(self) -> TargetState:
        """The state at the knots themselves, without interpolation."""
        return TargetState(self.x, self.y, self.phi, self.v, self.omega, self.vdot, self.omegadot)

    def resample(self, dt: float, duration: float | None = None) -> "TargetMotion":
        """The same motion on a uniform grid t0 + k dt (poses evaluated, not re-integrated)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        end = self.duration if duration is None else min(duration, self.duration)
        n = int(math.floor(end / dt + 1e-9)) + 1
        times = self.t[0] + dt * np.arange(n)
        st = self.evaluate(times)
        return TargetMotion(times, st.v, st.omega, st.vdot, st.omegadot, st.x, st.y, st.phi, self.name)

    def with_noise(self, rng: np.random.Generator, sigma_v: float, sigma_omega: float) -> "TargetMotion":
        """The profile with i.i.d. Gaussian noise on v and omega at the knots, pose re-integrated
        from the same start (the perturbation model of Section IV-E)."""
        v = self.v + rng.normal(0.0, sigma_v, self.v.shape) if sigma_v > 0 else self.v
        w = self.omega + rng.normal(0.0, sigma_omega, self.omega.shape) if sigma_omega > 0 else self.omega
        return TargetMotion.from_velocity_profile(
            self.t, v, w, x0=self.x[0], y0=self.y[0], phi0=self.phi[0], name=f"{self.name}+noise"
        )


@njit_cached(nogil=True)
def _heading(h, omega, omegadot, phi0, phi):  # pragma: no cover - compiled
    """phi at the knots: phi0 plus the running sum of the exact Hermite integrals of omega over each
    interval (the closed form of :func:`_hermite_integral` at s = h), with no (K,) temporaries."""
    acc = 0.0
    phi[0] = phi0
    for k in range(h.size):
        hk = h[k]
        acc += hk * (0.5 * omega[k] + hk * omegadot[k] / 12.0 + 0.5 * omega[k + 1] - hk * omegadot[k + 1] / 12.0)
        phi[k + 1] = phi0 + acc


@njit_cached(nogil=True)
def _pose_increments(h, v, vdot, omega, omegadot, phi, nodes, weights, dx, dy):  # pragma: no cover - compiled
    """Gauss-Legendre quadrature of v cos(phi), v sin(phi) over each knot interval (K - 1,), with v and
    phi the cubic Hermite profile and its exact integral. Compiled because the numpy version needed
    (K, 8) temporaries of sin/cos and dominated the load of long CSV profiles."""
    for k in range(h.size):
        hk = h[k]
        sx = 0.0
        sy = 0.0
        for j in range(nodes.size):
            u = nodes[j]
            u2 = u * u
            u3 = u2 * u
            u4 = u3 * u
            vr = ((2 * u3 - 3 * u2 + 1) * v[k] + (u3 - 2 * u2 + u) * hk * vdot[k]
                  + (-2 * u3 + 3 * u2) * v[k + 1] + (u3 - u2) * hk * vdot[k + 1])
            pr = phi[k] + hk * ((u4 / 2 - u3 + u) * omega[k] + (u4 / 4 - 2 * u3 / 3 + u2 / 2) * hk * omegadot[k]
                                + (-u4 / 2 + u3) * omega[k + 1] + (u4 / 4 - u3 / 3) * hk * omegadot[k + 1])
            sx += weights[j] * vr * math.cos(pr)
            sy += weights[j] * vr * math.sin(pr)
        dx[k] = hk * sx
        dy[k] = hk * sy


def _integrate_pose(t, v, omega, vdot, omegadot, x0, y0, phi0):
    h = np.diff(t)  # (K-1,)
    phi = np.empty(h.size + 1)  # (K,)
    _heading(h, omega, omegadot, phi0, phi)
    dx = np.empty_like(h)
    dy = np.empty_like(h)
    _pose_increments(h, v, vdot, omega, omegadot, phi, _GL_NODES01, _GL_WEIGHTS01, dx, dy)
    return _start_plus_cumsum(x0, dx), _start_plus_cumsum(y0, dy), phi


def _start_plus_cumsum(start: float, steps: np.ndarray) -> np.ndarray:
    """start + [0, cumsum(steps)] (K,) without the temporaries of concatenate (same values bit for bit)."""
    out = np.empty(steps.size + 1)
    out[0] = 0.0
    np.cumsum(steps, out=out[1:])
    out += start
    return out


# ---------------------------------------------------------------------- generators
def _grid(duration: float, dt: float) -> np.ndarray:
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be finite and > 0, got {duration!r}")
    n = int(math.floor(duration / dt + 1e-9)) + 1
    return dt * np.arange(n)  # (K,)


def _from_planar_curve(t, x, y, xd, yd, xdd, ydd, xddd, yddd, name):
    """Unicycle profile of a parametrised planar curve, with analytic derivatives."""
    v = np.hypot(xd, yd)
    cross = xd * ydd - yd * xdd
    omega = cross / v**2
    vdot = (xd * xdd + yd * ydd) / v
    crossdot = xd * yddd - yd * xddd
    omegadot = crossdot / v**2 - 2.0 * cross * (xd * xdd + yd * ydd) / v**4
    phi = np.unwrap(np.arctan2(yd, xd))
    return TargetMotion.from_velocity_profile(
        t, v, omega, vdot, omegadot, name=name, pose=(x, y, phi)
    )


def paper_ellipse(dt: float = 0.1, duration: float = 200.0) -> TargetMotion:
    """The paper's scenario: x = (80/pi) sin(pi t/100), y = -(40/pi) cos(pi t/100), counter-clockwise.

    Top speed 0.8 m/s, top turn rate pi/50 rad/s (3.6 deg/s), largest curvature pi/20 1/m at
    t = 50 s and t = 150 s.
    """
    t = _grid(duration, dt)
    w = np.pi / 100.0
    a, b = 80.0 / np.pi, 40.0 / np.pi
    s, c = np.sin(w * t), np.cos(w * t)
    return _from_planar_curve(
        t,
        a * s,
        -b * c,
        a * w * c,
        b * w * s,
        -a * w**2 * s,
        b * w**2 * c,
        -a * w**3 * c,
        -b * w**3 * s,
        "paper-ellipse",
    )


def straight_line(speed: float = 0.5, duration: float = 200.0, dt: float = 0.1, heading: float = 0.0) -> TargetMotion:
    """Constant speed along a straight line (zero curvature)."""
    if not (speed >= 0 and math.isfinite(speed)):
        raise ValueError(f"speed must be finite and >= 0, got {speed!r}")
    t = _grid(duration, dt)
    z = np.zeros_like(t)
    return TargetMotion.from_velocity_profile(t, np.full_like(t, speed), z, z, z, phi0=heading, name="line")


def circle(speed: float = 0.5, radius: float = 20.0, duration: float = 200.0, dt: float = 0.1) -> TargetMotion:
    """Constant speed on a circle of ``radius`` (counter-clockwise; curvature 1/radius)."""
    if not (speed > 0 and math.isfinite(speed)):
        raise ValueError(f"speed must be finite and > 0, got {speed!r}")
    if not (radius > 0 and math.isfinite(radius)):
        raise ValueError(f"radius must be finite and > 0, got {radius!r}")
    t = _grid(duration, dt)
    z = np.zeros_like(t)
    w = speed / radius
    x, y, phi = radius * np.sin(w * t), radius * (1 - np.cos(w * t)), w * t
    return TargetMotion.from_velocity_profile(
        t, np.full_like(t, speed), np.full_like(t, w), z, z, name="circle", pose=(x, y, phi)
    )


def figure_eight(size: float = 30.0, period: float = 200.0, duration: float = 200.0, dt: float = 0.1) -> TargetMotion:
    """Lemniscate of Gerono x = A sin(w t), y = (A/2) sin(2 w t), w = 2 pi / period."""
    if not (size > 0 and math.isfinite(size)):
        raise ValueError(f"size must be finite and > 0, got {size!r}")
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"period must be finite and > 0, got {period!r}")
    t = _grid(duration, dt)
    w = 2 * np.pi / period
    A = size
    s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
    return _from_planar_curve(
        t,
        A * s1,
        A / 2 * s2,
        A * w * c1,
        A * w * c2,
        -A * w**2 * s1,
        -2 * A * w**2 * s2,
        -A * w**3 * c1,
        -4 * A * w**3 * c2,
        "figure-eight",
    )


def smooth_random(
    rng: np.random.Generator,
    duration: float = 200.0,
    dt: float = 0.1,
    speed_range: tuple[float, float] = (0.3, 0.8),
    kappa_max: float = np.pi / 20,
    n_modes: int = 4,
    min_period: float = 40.0,
) -> TargetMotion:
    """Seeded smooth random target: sums of sinusoids for v and for the signed curvature.

    v stays in ``speed_range`` and |omega / v| <= 0.95 ``kappa_max`` everywhere (Assumption 1 with
    margin); the profile is C-infinity, so its derivatives are analytic.
    """
    lo, hi = speed_range
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"speed_range must satisfy 0 < low <= high < inf, got {speed_range!r}")
    if not (kappa_max > 0 and math.isfinite(kappa_max)):
        raise ValueError(f"kappa_max must be finite and > 0, got {kappa_max!r}")
    t = _grid(duration, dt)
    periods = rng.uniform(min_period, max(min_period * 4, duration), size=(2, n_modes))
    freqs = 2 * np.pi / periods  # (2, M)
    phases = rng.uniform(0, 2 * np.pi, size=(2, n_modes))
    amps = rng.uniform(0.2, 1.0, size=(2, n_modes))
    amps /= amps.sum(axis=1, keepdims=True)  # each sum in [-1, 1]
    arg = freqs[:, None, :] * t[None, :, None] + phases[:, None, :]  # (2, K, M)
    sig = np.sum(amps[:, None, :] * np.sin(arg), axis=2)  # (2, K)
    dsig = np.sum(amps[:, None, :] * freqs[:, None, :] * np.cos(arg), axis=2)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    v = mid + half * sig[0]
    vdot = half * dsig[0]
    kscale = 0.95 * kappa_max
    k = kscale * sig[1]
    kdot = kscale * dsig[1]
    omega = k * v
    omegadot = kdot * v + k * vdot
    phi0 = rng.uniform(-np.pi, np.pi)
    return TargetMotion.from_velocity_profile(t, v, omega, vdot, omegadot, phi0=phi0, name="random")


def from_csv(path: str | Path) -> TargetMotion:
    """Load a profile from a UTF-8 CSV file with header ``t,v,omega`` (a byte-order mark is accepted,
    extra columns are ignored, blank lines skipped).

    Bad rows raise ValueError with their 1-based line number in the file; values outside
    :data:`PROFILE_RANGES` (and spans, steps and sizes outside :func:`check_profile_range`) too.
    """
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:  # load_columns says what is wrong with the path
        key = None
    if key is None:
        return _read_csv(path)
    return _read_csv_once(key, path)


def _read_csv(path: Path) -> TargetMotion:
    t, v, w = load_columns(path)
    if t.size < 2:
        raise ValueError(f"{csv_where(path)} needs at least 2 data rows, got {t.size}")
    check_profile_range(t, v, w, f"{csv_where(path)}: ")
    motion = TargetMotion.from_velocity_profile(t, v, w, name=path.stem)
    for name in ("t", "v", "omega", "vdot", "omegadot", "x", "y", "phi"):
        getattr(motion, name).setflags(write=False)  # shared by every reader of the same file
    return motion


@functools.lru_cache(maxsize=8)
def _read_csv_once(key: tuple, path: Path) -> TargetMotion:
    """A file is read and checked once while it is unchanged (same inode, size and mtime): the command
    line sizes the episode from it, the core then builds the target from the same motion."""
    return _read_csv(path)


# ---------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class TargetSource:
    """One kind of target motion a config can name (``EnvConfig.target``).

    ``make(dt, duration, rng, options)`` returns the motion on a grid of step ``dt`` over ``duration``
    s; ``rng`` is the env's generator (used only when ``seeded``), ``options`` the config's
    ``random_speed_range``, ``random_kappa_max`` and ``target_csv``. ``scenario``: a fixed built-in
    motion (needs neither a generator nor a file), offered by ``enclose plan --target``.
    ``evasion``: a reactive target that steers itself away from the robots in the core's step by
    this scripted law (``enclose_env.evader.EVASION_LAWS``); ``make`` then gives its start (the
    straight continuation of its start pose at full speed), not its motion."""

    name: str
    make: Callable[[float, float, "np.random.Generator | None", Mapping[str, Any]], TargetMotion]
    description: str
    seeded: bool = False
    from_file: bool = False
    evasion: str | None = None

    @property
    def reactive(self) -> bool:
        """True when the target reacts to the robots (its motion is made step by step, not in advance)."""
        return self.evasion is not None

    @property
    def per_env(self) -> bool:
        """True when each env of a batch gets a motion of its own (seeded, or reacting to its robots);
        False when every env shares one motion (the built-in scenarios, a CSV)."""
        return self.seeded or self.reactive

    @property
    def scenario(self) -> bool:
        return not (self.seeded or self.from_file or self.reactive)


def _random(dt, duration, rng, options):
    if rng is None:
        raise ValueError("a random target needs a generator (seeded through reset)")
    return smooth_random(rng, duration=duration, dt=dt, speed_range=tuple(options.get("random_speed_range", (0.3, 0.8))),
                         kappa_max=float(options.get("random_kappa_max", np.pi / 20)))


def _evader_start(dt, duration, rng, options):
    v_max = float(tuple(options.get("random_speed_range", (0.3, 0.8)))[1])
    return straight_line(speed=v_max, duration=duration, dt=dt)


def _csv(dt, duration, rng, options):
    path = options.get("target_csv")
    if not path:
        raise ValueError("target_csv must name a CSV file (header t,v,omega) when target = 'csv'")
    return from_csv(path)


#: every target source by name: the one list that the config's validation, the core and the CLI read
TARGETS: dict[str, TargetSource] = {
    s.name: s
    for s in (
        TargetSource("paper-ellipse", lambda dt, dur, rng, o: paper_ellipse(dt=dt, duration=dur),
                     "the paper's ellipse (a 200 s lap)"),
        TargetSource("line", lambda dt, dur, rng, o: straight_line(duration=dur, dt=dt), "a straight line at 0.5 m/s"),
        TargetSource("circle", lambda dt, dur, rng, o: circle(duration=dur, dt=dt), "a circle of radius 20 m at 0.5 m/s"),
        TargetSource("figure-eight", lambda dt, dur, rng, o: figure_eight(duration=dur, dt=dt),
                     "a figure eight of size 30 m"),
        TargetSource("random", _random, "a seeded smooth random motion of bounded curvature", seeded=True),
        TargetSource("csv", _csv, "a velocity profile from a CSV file (header t,v,omega)", from_file=True),
        TargetSource("evader", _evader_start, "an evasive unicycle that turns away from the nearest robot",
                     evasion="flee"),
        TargetSource("evader-gap", _evader_start,
                     "an evasive unicycle that heads for the largest gap of the formation", evasion="gap"),
    )
}
TARGET_NAMES = tuple(TARGETS)  #: the names a config may give as ``target``
FIXED_TARGETS = tuple(n for n, s in TARGETS.items() if s.scenario)  #: the fixed built-in motions


def make_target(name: str, dt: float = 0.1, duration: float = 200.0, rng: np.random.Generator | None = None,
                **options: Any) -> TargetMotion:
    """The motion of target source ``name`` (see :data:`TARGETS`) on a grid of step ``dt`` over
    ``duration`` s (a CSV keeps its own grid); ``options`` as in :class:`TargetSource`."""
    source = TARGETS.get(name)
    if source is None:
        raise ValueError(f"target = {name!r} is not one of {list(TARGETS)}")
    return source.make(dt, duration, rng, options)
