"""FOV constraints on the reference formation (paper Section III): Proposition 1, Cases 1-4, Remark 2.

Everything here is a pure function on arrays; time series are (T,), per-robot series (T, N).

Per-robot cameras: every ``fov_half_angle`` argument may be one number or an (N,) array, one
half-angle per robot (a heterogeneous team); the per-robot quantities then use each robot's own value,
and the team-wide worst cases (kappa_L, kappa_U) the binding robot's.

Sign conventions (derived from eq. 9-11, ``shared/paper/README.md``): in the target frame the
reference velocity of robot i is ``p' = (v_t + ddot cos th - d W sin th, ddot sin th + d W cos th)``
with ``W = omega_t + thdot``; its camera is fixed at ``theta_0i + pi`` from its heading, so the
target's projection is (eq. 15, 17)

    beta_ri = wrap(atan2(v_t sin th - d W, ddot + v_t cos th) - theta_0i).

The ``tan`` forms of the paper lose the quadrant, so the constraints below are written and checked
with this ``atan2`` form; the ``tan`` forms are kept only where a closed-form bound needs them
(Case 2, Case 4), and those bounds are derived with the sign of ``omega_t`` kept (eq. 20 with
``+beta`` and ``-beta`` separately), so they are exact, not merely sufficient.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from enclose_env.geometry import wrap_angle
from enclose_env.sensing import usable_half_angle

REMEDIES = (
    "increase the camera half-angle beta",
    "reduce the formation scale d_0",
    "limit the target's path curvature kappa_t_max",
)


class InfeasiblePlanError(ValueError):
    """No plan of the requested strategy satisfies the constraints (Remark 2, Section IV-F).

    Attributes: ``strategy``, ``robots`` (0-based indices; messages use the paper's 1-based numbers),
    ``times`` (s, where the condition fails; may be empty), ``reason`` and ``remedies``.
    """

    def __init__(
        self,
        strategy: str,
        reason: str,
        robots: Iterable[int] = (),
        times: Iterable[float] = (),
        formation_angles: Sequence[float] | None = None,
        remedies: Sequence[str] = REMEDIES,
    ):
        self.strategy = strategy
        self.reason = reason
        self.robots = sorted({int(r) for r in robots})
        self.times = np.asarray(list(times), dtype=float)
        self.remedies = tuple(remedies)
        parts = [f"strategy {strategy!r} is infeasible: {reason}"]
        if self.robots:
            names = []
            for r in self.robots:
                if formation_angles is not None:
                    names.append(f"robot {r + 1} (theta_0 = {math.degrees(formation_angles[r]):.2f} deg)")
                else:
                    names.append(f"robot {r + 1}")
            parts.append("robots: " + ", ".join(names))
        if self.times.size:
            parts.append(f"at {self.times.size} sample(s), t in {_time_ranges(self.times)} s")
        parts.append("remedies: " + "; ".join(self.remedies))
        super().__init__(". ".join(parts))


def _time_ranges(times: np.ndarray, max_ranges: int = 4) -> str:
    """Compress sorted sample times into 'a-b, c-d' runs for a readable message."""
    t = np.sort(np.asarray(times, dtype=float))
    if t.size == 1:
        return f"[{t[0]:.2f}]"
    gaps = np.diff(t)
    step = np.median(gaps) if gaps.size else 0.0
    breaks = np.flatnonzero(gaps > 1.5 * step + 1e-12)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [t.size - 1]])
    runs = [f"{t[s]:.2f}-{t[e]:.2f}" if e > s else f"{t[s]:.2f}" for s, e in zip(starts, ends)]
    more = "" if len(runs) <= max_ranges else f", ... ({len(runs)} intervals)"
    return "[" + ", ".join(runs[:max_ranges]) + more + "]"


# ---------------------------------------------------------------------- basic quantities
def signed_curvature(v: ArrayLike, omega: ArrayLike) -> np.ndarray:
    """kappa_t = omega_t / v_t (Assumption 1), 0 for a target at rest, +-inf turning on the spot."""
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if np.any(v < 0):
        raise ValueError(f"target speed v_t must be >= 0 for the planner, got min {float(v.min())!r}")
    moving = v > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(moving, omega / np.where(moving, v, 1.0), np.sign(omega) * np.inf)
    return np.where(omega == 0.0, 0.0, k)


def target_size_angle(target_radius: float, d: ArrayLike) -> np.ndarray:
    """beta_R (Section IV-F): tan(beta_R) = R / sqrt(d^2 - R^2), i.e. sin(beta_R) = R / d."""
    d = np.asarray(d, dtype=float)
    return 0.0 - usable_half_angle(0.0, float(target_radius), d)


def effective_fov(fov_half_angle: ArrayLike, target_radius: float, d: ArrayLike, fov_margin: float = 0.0) -> np.ndarray:
    """The usable half-angle beta - beta_R(d) - margin (Section IV-F, eq. 44; margin of Section IV-E):
    :func:`enclose_env.sensing.usable_half_angle` (the one formula) less the planner's margin.
    ``fov_half_angle`` one value or (N,) per robot (broadcast against ``d`` (..., N))."""
    beta = np.asarray(fov_half_angle, dtype=float)
    return usable_half_angle(beta, float(target_radius), np.asarray(d, dtype=float)) - fov_margin


def per_robot_value(value: ArrayLike) -> float | tuple[float, ...]:
    """How plans and their metadata store a per-robot quantity (half-angle, speed limits): one float
    for the whole team, a tuple of N floats when the robots differ (the form of the EnvConfig field)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr)
    return tuple(float(x) for x in arr.ravel())


def planning_fov_half_angle(cfg) -> float | np.ndarray:
    """The half-angle the planner keeps around each robot's paper axis theta_0i + pi for a config:
    ``cfg.fov_half_angle`` for one camera model mounted as in the paper, else the (N,) array
    beta_i - |delta_i| (:attr:`EnvConfig.planning_half_angles`: an offset camera's window
    [delta_i - beta_i, delta_i + beta_i] contains the symmetric one, so Proposition 1 with it is
    sufficient). ValueError naming the robot when a camera's offset leaves it no such window."""
    if not cfg.heterogeneous:
        return float(cfg.fov_half_angle)
    u = cfg.planning_half_angles
    bad = np.flatnonzero(u <= 0)
    if bad.size:
        i = int(bad[0])
        off, beta = float(cfg.camera_offsets[i]), float(cfg.fov_half_angles[i])
        raise ValueError(
            f"camera_offset[{i}] = {off!r} rad must be smaller in magnitude than that robot's fov_half_angle = "
            f"{beta!r} rad for planning (robot {i + 1}'s camera must see the target at its formation slot); "
            f"allowed range ({-beta!r}, {beta!r})"
        )
    return u


def projection_angles(v: ArrayLike, omega: ArrayLike, d: ArrayLike, ddot: ArrayLike, theta: ArrayLike, thetadot: ArrayLike,
                      formation_angles: ArrayLike) -> np.ndarray:
    """beta_ri of Proposition 1 (eq. 15-17) in atan2 form; v, omega (T,), the rest (T, N) -> (T, N)."""
    v = np.asarray(v, dtype=float)[..., None]
    w = np.asarray(omega, dtype=float)[..., None]
    y = v * np.sin(theta) - d * (w + thetadot)
    x = ddot + v * np.cos(theta)
    return wrap_angle(np.arctan2(y, x) - np.asarray(formation_angles, dtype=float))


# ---------------------------------------------------------------------- Cases 1 and 2 (scale)
def case1_projection(v: ArrayLike, omega: ArrayLike, d: ArrayLike, ddot: ArrayLike, formation_angles: ArrayLike) -> np.ndarray:
    """Case 1 (eq. 18-19): beta_ri with theta_i = theta_0i and variable d_r(t); (T, N).

    tan(beta_ri) = (d omega cos th0 + ddot sin th0) / (d omega sin th0 - ddot cos th0 - v)  (eq. 19)
    evaluated with the quadrant from atan2(-(num), v + ddot cos th0 - d omega sin th0).
    """
    th0 = np.asarray(formation_angles, dtype=float)
    v = np.asarray(v, dtype=float)[..., None]
    w = np.asarray(omega, dtype=float)[..., None]
    num = d * w * np.cos(th0) + ddot * np.sin(th0)
    den = v + ddot * np.cos(th0) - d * w * np.sin(th0)
    return np.arctan2(-num, den)


def kappa_robots(v: ArrayLike, omega: ArrayLike, formation_angles: ArrayLike, fov_half_angle: ArrayLike) -> np.ndarray:
    """Case 2, eq. 20 per robot with the sign of omega_t kept: the least 1/d_i keeping robot i in FOV.

    From |beta_ri| <= beta with ddot = 0: kappa >= omega cos(th0 - beta) / (v sin beta) and
    kappa >= -omega cos(th0 + beta) / (v sin beta) (and kappa >= 0); beta one value or (N,) per robot.
    Returns (T, N).
    """
    k = signed_curvature(v, omega)[..., None]
    th0 = np.asarray(formation_angles, dtype=float)
    beta = np.asarray(fov_half_angle, dtype=float)
    sb = np.sin(beta)
    with np.errstate(invalid="ignore"):
        a = np.where(k == 0, 0.0, k * np.cos(th0 - beta) / sb)
        b = np.where(k == 0, 0.0, -k * np.cos(th0 + beta) / sb)
    return np.maximum(0.0, np.maximum(a, b))


def kappa_for_curvature(kappa_t: ArrayLike, fov_half_angle: ArrayLike, target_radius: float = 0.0,
                        fov_margin: float = 0.0) -> np.ndarray:
    """Worst-case inverse scale for a curvature |kappa_t| (eq. 21 with eq. 23; eq. 44 with a size R).

    Without size: kappa = |kappa_t| / sin(beta). With a target of radius R the usable half-angle is
    beta - beta_R with sin(beta_R) = R kappa, so kappa must satisfy kappa sin(beta - asin(R kappa))
    >= |kappa_t|; with u = asin(R kappa) this is sin(u) sin(beta - u) >= R |kappa_t|, whose smallest
    root is u = (beta - acos(2 R |kappa_t| + cos beta)) / 2. No root (2 R |kappa_t| + cos beta > 1):
    inf (no scale works, Remark 2 with a size). ``kappa_t`` and ``fov_half_angle`` broadcast together.
    """
    beta = np.asarray(fov_half_angle, dtype=float) - fov_margin
    if not np.all((0 < beta) & (beta < math.pi)):
        bad = beta[~((0 < beta) & (beta < math.pi))].ravel()[0] if beta.ndim else beta
        raise ValueError(
            f"usable half-angle beta - fov_margin = {float(bad)!r} must be in (0, pi); "
            f"fov_half_angle = {per_robot_value(fov_half_angle)!r}, fov_margin = {fov_margin!r}"
        )
    k = np.abs(np.asarray(kappa_t, dtype=float))
    if target_radius <= 0:
        return k / np.sin(beta)
    arg = 2.0 * target_radius * k + np.cos(beta)
    ok = arg <= 1.0
    u = 0.5 * (beta - np.arccos(np.clip(arg, -1.0, 1.0)))
    out = np.where(ok, np.sin(u) / target_radius, np.inf)
    return np.where(k == 0, 0.0, out)


def kappa_worst_case(v: ArrayLike, omega: ArrayLike, fov_half_angle: ArrayLike, target_radius: float = 0.0,
                     fov_margin: float = 0.0) -> np.ndarray:
    """kappa_wc(t) (eq. 21 in the worst case of eq. 23, as plotted in Fig. 5; eq. 44 with a size); (T,).
    Per-robot half-angles (N,): the largest over robots (the narrowest camera binds)."""
    k = signed_curvature(v, omega)
    beta = np.asarray(fov_half_angle, dtype=float)
    if beta.ndim == 0:
        return kappa_for_curvature(k, beta, target_radius, fov_margin)
    return np.max(kappa_for_curvature(k[..., None], beta, target_radius, fov_margin), axis=-1)


def kappa_wc(v: ArrayLike, omega: ArrayLike, formation_angles: ArrayLike, fov_half_angle: ArrayLike, *, shape: ArrayLike | None = None,
             target_radius: float = 0.0,
             fov_margin: float = 0.0) -> np.ndarray:
    """kappa_wc(t) = max_i kappa_i(t) (eq. 21) for the actual formation angles; (T,).

    ``shape`` s_i = d_0i / max_j d_0j expresses it as the inverse scale of the farthest robot
    (robot i needs 1/d_i = kappa / s_i >= kappa_i). Without a target size this is exact (eq. 20
    with the sign of omega kept, :func:`kappa_robots`); with a size R it uses the worst case over
    angles (eq. 44 with eq. 23), which is conservative. Always <= the eq. 22 worst case. ``fov_half_angle`` one value or (N,).
    """
    th0 = np.asarray(formation_angles, dtype=float)
    s = np.ones_like(th0) if shape is None else np.asarray(shape, dtype=float)
    beta = np.asarray(fov_half_angle, dtype=float)
    if target_radius > 0:
        if beta.ndim == 0:
            return kappa_worst_case(v, omega, beta, target_radius, fov_margin) * float(np.max(s))
        k = signed_curvature(v, omega)[..., None]  # each robot's own worst case, in the farthest's units
        return np.max(kappa_for_curvature(k, beta, target_radius, fov_margin) * s, axis=-1)
    kr = kappa_robots(v, omega, th0, beta - fov_margin)
    return np.max(kr * s, axis=-1)


def kappa_limit(kappa_t_max: float, fov_half_angle: ArrayLike, target_radius: float = 0.0,
                fov_margin: float = 0.0) -> float:
    """kappa_L = max_t kappa_wc = kappa_t_max / sin(beta) (eq. 22; eq. 44 with a target size); with
    per-robot half-angles the largest over robots (the narrowest camera sets the team's scale)."""
    return float(np.max(kappa_for_curvature(kappa_t_max, fov_half_angle, target_radius, fov_margin)))


def kappa_upper(fov_half_angle: ArrayLike, target_radius: float) -> float:
    """kappa_U = sin(beta) / R (Section IV-F): closer than this the target fills the FOV; with
    per-robot half-angles the smallest over robots."""
    beta = np.asarray(fov_half_angle, dtype=float)
    return math.inf if target_radius <= 0 else float(np.min(np.sin(beta))) / target_radius


def scale_collision_limit(formation_radii: ArrayLike, formation_angles: ArrayLike, robot_safety_radius: float,
                          target_safety_radius: float) -> tuple[float, list[tuple[int, int]]]:
    """The least shape factor lambda (d_i = lambda d_0i) that avoids collisions (eq. 45, A/B).

    Target: lambda d_0i >= R_t + R_r. Neighbours j = i + 1 (N -> 1): lambda |p_0i - p_0j| >= 2 R_r,
    which for a circle is eq. 45, d >= 2 R_r / (2 sin(|th_0i - th_0j| / 2)). Returns (lambda_min,
    binding pairs); pairs that coincide in the prescribed shape give lambda_min = inf.
    """
    r = np.asarray(formation_radii, dtype=float)
    th = np.asarray(formation_angles, dtype=float)
    lam = 0.0
    if target_safety_radius + robot_safety_radius > 0:
        lam = (target_safety_radius + robot_safety_radius) / float(np.min(r))
    pairs: list[tuple[int, int]] = []
    n = r.size
    if robot_safety_radius > 0 and n > 1:
        p = np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)
        best = 0.0
        for i in range(n if n > 2 else 1):
            j = (i + 1) % n
            dist = float(np.hypot(*(p[i] - p[j])))
            need = math.inf if dist == 0 else 2.0 * robot_safety_radius / dist
            if need > best * (1 + 1e-12):
                best, pairs = need, [(i, j)]
            elif need >= best * (1 - 1e-12):
                pairs.append((i, j))
        lam = max(lam, best)
    return lam, pairs


# ---------------------------------------------------------------------- Case 4 (angles)
def case4_existence(rho: ArrayLike, formation_angles: ArrayLike, usable_fov: ArrayLike) -> np.ndarray:
    """Remark 2, eq. 32: v^2 >= d0^2 omega^2 cos^2(th0 +- beta), i.e. |rho cos(th0 +- beta)| <= 1
    with rho = d_0 omega_t / v_t. ``rho`` (T, N) or (T, 1); returns a (T, N) boolean mask."""
    th0 = np.asarray(formation_angles, dtype=float)
    rho = np.asarray(rho, dtype=float)
    lo = np.abs(rho * np.cos(th0 - usable_fov))
    hi = np.abs(rho * np.cos(th0 + usable_fov))
    with np.errstate(invalid="ignore"):
        return (np.nan_to_num(lo, nan=0.0, posinf=np.inf) <= 1.0) & (
            np.nan_to_num(hi, nan=0.0, posinf=np.inf) <= 1.0
        )


def theta_bounds(rho: ArrayLike, formation_angles: ArrayLike, usable_fov: ArrayLike,
                 sigma: ArrayLike = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Case 4 (eq. 27-28): the interval [theta_low_i(t), theta_up_i(t)] of constant angles keeping
    robot i's target in view, for rho = d_0i omega_t / v_t.

    Eq. 27 with gamma = th0 +- beta reads sin(theta - gamma) = rho cos(gamma). The branch continuous
    from the straight-line interval [th0 - beta, th0 + beta] at rho = 0 (the paper's "smallest
    interval around theta_0i") is theta = gamma + asin(rho cos gamma). For |rho| < 1 (Remark 1's
    kappa_t < 1/d) theta - phi_r(theta) is strictly increasing in theta, so that interval is exactly
    the feasible set. Bounds are returned unwrapped around theta_0i (theta_low < theta_0i + beta);
    where eq. 32 fails the asin argument is clipped and ``exists`` is False.
    ``sigma`` = ddot / v_t generalises eq. 27 to a varying scale (Proposition 1 with thetadot = 0):
    sin(theta - gamma) = rho cos(gamma) + sigma sin(gamma); 0 gives Case 4.
    Returns (low, up, exists), each (T, N).
    """
    th0 = np.asarray(formation_angles, dtype=float)
    rho = np.asarray(rho, dtype=float)
    beta = np.asarray(usable_fov, dtype=float)
    g_lo, g_hi = th0 - beta, th0 + beta
    sigma = np.asarray(sigma, dtype=float)
    s_lo = rho * np.cos(g_lo) + sigma * np.sin(g_lo)
    s_hi = rho * np.cos(g_hi) + sigma * np.sin(g_hi)
    exists = (np.abs(np.nan_to_num(s_lo, nan=0.0)) <= 1.0) & (np.abs(np.nan_to_num(s_hi, nan=0.0)) <= 1.0)
    with np.errstate(invalid="ignore"):
        low = g_lo + np.arcsin(np.clip(np.nan_to_num(s_lo, nan=0.0), -1.0, 1.0))
        up = g_hi + np.arcsin(np.clip(np.nan_to_num(s_hi, nan=0.0), -1.0, 1.0))
    exists = exists & (low <= up)
    return low, up, exists


def constant_angle_range(low: ArrayLike, up: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 38: theta_ci^min = max_t theta_low_i, theta_ci^max = min_t theta_up_i; each (N,)."""
    return np.max(low, axis=0), np.min(up, axis=0)


def choose_constant_angles(formation_angles: ArrayLike, theta_min: ArrayLike, theta_max: ArrayLike) -> np.ndarray:
    """Eq. 37: the value of [theta_ci^min, theta_ci^max] closest to theta_0i (clip); (N,).
    Robots with an empty range are left at theta_0i (the caller reports them)."""
    th0 = np.asarray(formation_angles, dtype=float)
    # a hair inside the range (1e-9 rad, when it is wider than that) so that rounding cannot put
    # the chosen angle on the wrong side of the exact FOV limit it is meant to touch
    eps = np.minimum(1e-9, 0.5 * np.maximum(theta_max - theta_min, 0.0))
    out = np.clip(th0, theta_min + eps, np.maximum(theta_min, theta_max) - eps)
    return np.where(theta_min <= theta_max, out, th0)


def constant_angle_feasible(theta: ArrayLike, rho_values: ArrayLike, formation_angle: float, usable_fov: float,
                            tol: float = 1e-12) -> np.ndarray:
    """Whether constant angles ``theta`` (K,) keep the target in view for every rho in ``rho_values``
    (Case 4 checked directly: beta = wrap(atan2(sin th - rho, cos th) - theta_0), eq. 17 with
    d_i = d_0, thdot = 0, divided by v_t); (K,) booleans."""
    th = np.asarray(theta, dtype=float)[:, None]
    rho = np.asarray(rho_values, dtype=float)[None, :]
    b = wrap_angle(np.arctan2(np.sin(th) - rho, np.cos(th)) - formation_angle)
    return np.all(np.abs(b) <= usable_fov + tol, axis=1)


def exact_constant_angles(rho_lo: ArrayLike, rho_hi: ArrayLike, formation_angles: ArrayLike,
                          usable_fov: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The constant angle closest to theta_0i that keeps robot i's target in view for every
    rho = d_0i kappa_t in [rho_lo_i, rho_hi_i] (strategy C, eq. 37, solved exactly); (theta_c, ok).

    For a fixed theta, beta is monotone in rho (d beta / d rho has the sign of -cos theta) along an
    arc shorter than pi, so for a usable half-angle below pi/2 a constant angle is feasible for the
    whole range iff it is feasible at both ends. The closest feasible point to an infeasible
    theta_0i is a boundary point, i.e. a root of eq. 27, sin(theta - gamma) = rho cos(gamma),
    gamma = theta_0i +- beta, at rho_lo or rho_hi: both roots of each are candidates. Unlike the
    asin-branch interval of :func:`theta_bounds` (the paper's eq. 28, with eq. 32 as its existence
    condition), this also finds solutions when |rho| > 1, where one side of eq. 27 can have no
    root while the robot still has a valid angle (no bound on that side). Returned angles are
    unwrapped around theta_0i.
    """
    th0 = np.asarray(formation_angles, dtype=float)
    n = th0.size
    lo = np.broadcast_to(np.asarray(rho_lo, dtype=float), th0.shape)
    hi = np.broadcast_to(np.asarray(rho_hi, dtype=float), th0.shape)
    u = np.broadcast_to(np.asarray(usable_fov, dtype=float), th0.shape)
    out = th0.copy()
    ok = np.zeros(n, dtype=bool)
    for i in range(n):
        if u[i] < 0.5 * math.pi:
            rhos = np.array([lo[i], hi[i]])
        else:  # the two-end argument needs beta < pi/2; sample the range instead
            rhos = np.linspace(lo[i], hi[i], 257)
        cands = [th0[i]]
        for r in rhos if rhos.size == 2 else rhos[::16]:
            for g in (th0[i] - u[i], th0[i] + u[i]):
                sv = r * math.cos(g)
                if abs(sv) <= 1.0:
                    a = math.asin(sv)
                    cands += [g + a, g + math.pi - a]
        cands = np.asarray(cands)
        feas = constant_angle_feasible(cands, rhos, th0[i], u[i])
        if not np.any(feas):
            continue
        dev = wrap_angle(cands - th0[i])
        j = int(np.argmin(np.where(feas, np.abs(dev), np.inf)))
        best = th0[i] + dev[j]
        if j > 0:  # on a boundary: step a hair inside so rounding cannot leave the FOV
            inner = best + 1e-9 * np.sign(dev[j])
            if constant_angle_feasible([inner], rhos, th0[i], u[i], tol=0.0)[0]:
                best = inner
        out[i], ok[i] = best, True
    return out, ok


def angle_collision_pairs(theta: ArrayLike, radii: ArrayLike, robot_safety_radius: float) -> tuple[np.ndarray, list[int]]:
    """Eq. 46 generalised to per-robot radii: neighbours (i, i+1 mod N) must stay 2 R_r apart.

    For equal radii d_0 this is |theta_i - theta_j| >= 2 asin(2 R_r / (2 d_0)). ``theta`` (T, N);
    returns (violation mask (T, N) for the pair starting at i, list of such i)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    r = np.broadcast_to(np.asarray(radii, dtype=float), theta.shape)
    n = theta.shape[1]
    if robot_safety_radius <= 0 or n < 2:
        return np.zeros(theta.shape, bool), []
    x, y = r * np.cos(theta), r * np.sin(theta)
    nxt = np.roll(np.arange(n), -1)
    dist = np.hypot(x - x[:, nxt], y - y[:, nxt])
    bad = dist < 2.0 * robot_safety_radius * (1 - 1e-12)
    if n == 2:
        bad[:, 1] = False
    return bad, [int(i) for i in np.flatnonzero(bad.any(axis=0))]
