"""What every strategy shares: the target sampled once (:class:`SampledTarget`), input checks, the
signed curvature range, the plan's base meta and the final check of a plan on its samples."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from enclose_env.config import MAX_LENGTH, MIN_FOV_HALF_ANGLE
from enclose_env.geometry import wrap_angle
from enclose_env.references import FormationState, compute_references
from enclose_env.target import PROFILE_MAX_SAMPLES, TargetMotion, TargetState, check_profile_range

from baselines import constraints as C
from baselines.constraints import InfeasiblePlanError
from baselines.plan import FormationPlan
from baselines.strategies import registry

_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


# ---------------------------------------------------------------------- the target, sampled once
@dataclass(frozen=True, eq=False)
class SampledTarget:
    """The target of one planning call, evaluated once on the planning grid ``t`` and passed down
    to every strategy (the combined strategy asks for the same samples, curvatures and Gaussian
    centres many times). ``states`` are the target's pose and velocities at ``t``; :meth:`at` gives
    them at other times (the Gaussian centres) and remembers them for this object only, so a target
    changed in place is never served stale values by a later call."""

    motion: TargetMotion
    t: np.ndarray
    states: TargetState
    _memo: dict = field(default_factory=dict, repr=False)

    @classmethod
    def sample(cls, motion: TargetMotion, times=None) -> "SampledTarget":
        """Sample ``motion`` on ``times`` (default: its knots); ValueError on a bad grid or v_t < 0."""
        # the profile and the grid in a physically meaningful range (finite, bounded results)
        check_profile_range(motion.t, motion.v, motion.omega, "target: ")
        t = motion.t if times is None else np.asarray(times, dtype=float).ravel()
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("times must be a finite, strictly increasing array of at least 2 samples")
        if t.size > 2 * PROFILE_MAX_SAMPLES:
            raise ValueError(f"times holds {t.size} samples, more than the allowed {2 * PROFILE_MAX_SAMPLES}")
        if t[0] < motion.t[0] - 1e-9 * max(1.0, abs(motion.t[0])) or t[-1] > motion.t[-1] + 1e-9 * max(1.0, abs(motion.t[-1])):
            raise ValueError(f"times = [{t[0]!r}, {t[-1]!r}] s must lie within the target's span "
                             f"[{motion.t[0]!r}, {motion.t[-1]!r}] s")
        t = np.ascontiguousarray(t, dtype=float)
        st = motion.evaluate(t)
        if np.any(st.v < 0):
            k = int(np.flatnonzero(st.v < 0)[0])
            raise ValueError(f"target speed v_t = {st.v[k]!r} < 0 at t = {t[k]!r}: the planner needs v_t >= 0")
        return cls(motion, t, st)

    @property
    def v(self) -> np.ndarray:
        return self.states.v

    @property
    def omega(self) -> np.ndarray:
        return self.states.omega

    @cached_property
    def spin(self) -> np.ndarray:
        """Samples where the target turns on the spot (v_t = 0, omega_t != 0): unbounded curvature."""
        return (self.states.v <= 0) & (self.states.omega != 0)

    @cached_property
    def curvature(self) -> np.ndarray:
        """Signed kappa_t = omega_t / v_t at the samples (T,)."""
        return C.signed_curvature(self.states.v, self.states.omega)

    @cached_property
    def curvature_between(self) -> np.ndarray:
        """Candidate extreme curvatures inside the sample intervals (see :func:`_curvature_between`)."""
        return _curvature_between(self.motion, self.t)

    def at(self, times: np.ndarray) -> TargetState:
        """The target's state at ``times``, computed once per distinct grid for this object."""
        times = np.ascontiguousarray(times, dtype=float)
        key = (times.size, hash(times.tobytes()))
        st = self._memo.get(key)
        if st is None:
            st = self._memo[key] = self.motion.evaluate(times)
        return st

    def every(self, q: int) -> tuple[np.ndarray, TargetState]:
        """Every q-th sample and its states."""
        return self.t[::q], TargetState(*(np.asarray(x)[::q] for x in self.states))


def with_midpoints(t: np.ndarray) -> np.ndarray:
    """``t`` with the midpoint of every interval inserted (offline plans are checked there too,
    since controllers evaluate references between samples, e.g. at t + dt/2)."""
    out = np.empty(2 * t.size - 1)
    out[::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


# ---------------------------------------------------------------------- input checks
def check_inputs(strategy, target, radii, angles, beta, kappa_max, target_radius, rr, rt, alpha, margin):
    """Validate make_plan's arguments; returns (radii (N,), angles (N,)). ValueError naming the
    parameter, the value and the allowed range."""
    spec = registry.get(strategy)
    angles = np.asarray(angles, dtype=float).ravel()
    if angles.size < 1:
        raise ValueError("formation_angles must hold at least one angle")
    if not np.all(np.isfinite(angles)) or np.any(np.abs(angles) > math.pi + 1e-12):
        raise ValueError(f"formation_angles must be finite and in [-pi, pi], got {angles.tolist()!r}")
    radii = np.broadcast_to(np.asarray(radii, dtype=float), angles.shape).astype(float)
    if not np.all(np.isfinite(radii)) or np.any(radii <= 0) or np.any(radii > MAX_LENGTH):
        bad = radii[~(np.isfinite(radii) & (radii > 0) & (radii <= MAX_LENGTH))]
        raise ValueError(f"formation_radii holds d_0 = {float(bad[0])!r}, outside the allowed range (0, {MAX_LENGTH:g}] m")
    beta = fov_array(beta, angles.size)
    bmin = float(np.min(beta))
    if not (0 <= float(margin) < bmin):
        raise ValueError(f"fov_margin = {margin!r} is outside the allowed range [0, fov_half_angle = {C.per_robot_value(bmin)!r})")
    for name, val in (("target_radius", target_radius), ("robot_safety_radius", rr),
                      ("target_safety_radius", rt)):
        if not (math.isfinite(float(val)) and 0 <= float(val) <= MAX_LENGTH):
            raise ValueError(f"{name} = {val!r} is outside the allowed range [0, {MAX_LENGTH:g}] m")
    if target_radius > 0 and target_radius >= float(radii.min()):
        raise ValueError(
            f"target_radius = {target_radius!r} must be smaller than every formation radius (min {float(radii.min())!r})"
        )
    if not (0.0 <= float(alpha) <= 1.0):
        raise ValueError(f"alpha = {alpha!r} is outside the allowed range [0, 1]")
    if kappa_max is not None and not (math.isfinite(float(kappa_max)) and float(kappa_max) >= 0):
        raise ValueError(f"kappa_max = {kappa_max!r} is outside the allowed range [0, inf)")
    if target is None:
        if not spec.online:
            online = [s.name for s in registry.strategies() if s.online]
            raise ValueError(
                f"strategy {strategy!r} is offline: it needs the target's whole future motion (Section IV-G); "
                f"pass target (online strategies: {online})"
            )
        if kappa_max is None:
            raise ValueError(f"strategy {strategy!r} without a target needs kappa_max (the curvature bound)")
    return radii, angles


def fov_array(beta, n: int) -> float | np.ndarray:
    """A half-angle argument as the planner uses it: a float for one camera model, an (n,) array of
    per-robot half-angles otherwise; ValueError naming the value and the allowed range."""
    arr = np.asarray(beta, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size != n):
        raise ValueError(f"fov_half_angle must be one number or {n} (one per robot), got {np.shape(beta)} values")
    bad = ~((arr >= MIN_FOV_HALF_ANGLE) & (arr < math.pi))
    if np.any(bad):
        where = "" if arr.ndim == 0 else f"[{int(np.flatnonzero(bad)[0])}]"
        value = float(arr) if arr.ndim == 0 else float(arr[bad][0])
        raise ValueError(f"fov_half_angle{where} = {value!r} is outside the allowed range [{MIN_FOV_HALF_ANGLE:g}, pi) rad")
    return float(arr) if arr.ndim == 0 else arr.copy()


def base_meta(strategy, radii, angles, beta, margin, target_radius, rr, rt, kappa_max) -> dict:
    return {
        "strategy": strategy,
        "online": registry.get(strategy).online,
        "fov_half_angle": C.per_robot_value(beta),
        "fov_margin": float(margin),
        "d0": float(np.max(radii)),
        "formation_radii": [float(x) for x in radii],
        "n_robots": int(angles.size),
        "theta0": [float(x) for x in angles],
        "camera_angle": [float(x) for x in wrap_angle(angles + math.pi)],
        "target_radius": float(target_radius),
        "robot_safety_radius": float(rr),
        "target_safety_radius": float(rt),
        "kappa_t_max": None if kappa_max is None else float(kappa_max),
    }


# ---------------------------------------------------------------------- curvature range
def _curvature_between(target: TargetMotion, t: np.ndarray) -> np.ndarray:
    """The extreme signed curvatures of the target inside every interval of ``t`` (its C1
    interpolation can turn more sharply between samples than at them): 5 points per interval, then a
    vectorised golden-section refinement around the best one, in the intervals that can hold the
    global maximum or minimum. Returns candidate extremes (their max and min are the range)."""
    h = np.diff(t)  # (T-1,)
    f = np.linspace(0.0, 1.0, 5)
    tt = t[:-1, None] + f * h[:, None]  # (T-1, 5)

    def kap(x):
        v, w = target.velocities(x)
        spin = (v <= 0) & (w != 0)
        if np.any(spin):
            raise InfeasiblePlanError("planner", "the target turns on the spot (v_t = 0, omega_t != 0) "
                                      "between samples: unbounded curvature", times=x[spin])
        return C.signed_curvature(np.maximum(v, 0.0), w)

    k = kap(tt)
    out = []
    for sign in (1.0, -1.0):
        best = np.max(sign * k, axis=1)  # (T-1,)
        top = float(np.max(best))
        # only the global extremes matter: refine the intervals whose samples come within 1 % of it
        rows = np.flatnonzero(best >= top - 0.01 * abs(top) - 1e-12)
        kr, tr = k[rows], tt[rows]
        j = np.argmax(sign * kr, axis=1)
        r = np.arange(rows.size)
        a = tr[r, np.maximum(j - 1, 0)]
        b = tr[r, np.minimum(j + 1, 4)]
        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        f1, f2 = sign * kap(x1), sign * kap(x2)
        for _ in range(12):
            left = f1 >= f2  # the maximum lies in [a, x2]
            b = np.where(left, x2, b)
            a = np.where(left, a, x1)
            x1n = np.where(left, b - _GOLDEN * (b - a), x2)
            x2n = np.where(left, x1, a + _GOLDEN * (b - a))
            fn = sign * kap(np.where(left, x1n, x2n))
            f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
            x1, x2 = x1n, x2n
        out.append(sign * np.maximum(np.maximum(f1, f2), sign * kr[r, j]))
    return np.concatenate(out)


def curvature_range(target: SampledTarget | None, kappa_max, kappa_min, strategy) -> tuple[float, float]:
    """Signed curvature bounds (lo, hi): measured on the target (samples and between them, widened to
    the given bound) or, without a target, [kappa_min (default -kappa_max), kappa_max]."""
    if target is not None:
        if np.any(target.spin):
            raise InfeasiblePlanError(
                strategy, "the target turns on the spot (v_t = 0, omega_t != 0): unbounded curvature",
                times=target.t[target.spin],
            )
        k = target.curvature
        # the range also covers the curvature between the samples, where the target's C1
        # interpolation can turn slightly more sharply than at the samples
        kd = target.curvature_between
        lo, hi = float(min(np.min(k), np.min(kd))), float(max(np.max(k), np.max(kd)))
        if kappa_max is not None:
            kmax = float(kappa_max)
            ks = float(np.max(np.abs(k)))
            if ks > kmax * (1 + 1e-9):
                raise ValueError(
                    f"target curvature {ks:.6g} 1/m exceeds kappa_max = {kmax:.6g} 1/m (Assumption 1)"
                )
            # the bound, widened only by what the interpolation adds between the samples
            lo = min(-kmax if kappa_min is None else float(kappa_min), lo)
            hi = max(kmax, hi)
        return lo, hi
    kmax = float(kappa_max)
    lo = -kmax if kappa_min is None else float(kappa_min)
    if not lo <= kmax:
        raise ValueError(f"kappa_min = {kappa_min!r} must be <= kappa_max = {kappa_max!r}")
    return lo, kmax


def require_target(target: SampledTarget | None, strategy: str) -> SampledTarget:
    if target is None:
        raise ValueError(f"strategy {strategy!r} is offline: it needs the target's whole future motion")
    return target


# ---------------------------------------------------------------------- final check
def check_plan(plan: FormationPlan, strategy, t, st, radii, beta, target_radius, fov_margin,
               robot_safety_radius, target_safety_radius, angles, f: FormationState | None = None) -> float:
    """Final check of the whole plan on every sample: FOV (Proposition 1, all robots together) and
    collisions (eq. 46 for angle changes, d_i >= R_t + R_r). ``f`` is the plan's formation on the
    samples when already computed (by the FFT sums, the same functions as the plan's Gaussian sums
    to ~1e-14); otherwise the plan is evaluated. Returns the least FOV margin (rad); raises
    InfeasiblePlanError."""
    f = plan.formation(t) if f is None else f
    b = C.projection_angles(st.v, st.omega, f.d, f.ddot, f.theta, f.thetadot, angles)
    usable = C.effective_fov(beta, target_radius, f.d, fov_margin)
    over = ~(np.abs(b) <= usable + 1e-9)  # NaN counts as outside
    if np.any(over):
        raise InfeasiblePlanError(strategy, "the optimised plan leaves the usable FOV (numerical failure)",
                                  robots=np.flatnonzero(over.any(axis=0)), times=t[over.any(axis=1)],
                                  formation_angles=angles)
    near = f.d < target_safety_radius + robot_safety_radius
    if np.any(near):
        raise InfeasiblePlanError(strategy, "robots come closer to the target than R_t + R_r",
                                  robots=np.flatnonzero(near.any(axis=0)), times=t[near.any(axis=1)],
                                  formation_angles=angles)
    bad, pairs = C.angle_collision_pairs(f.theta, f.d, robot_safety_radius)
    if pairs:
        n = angles.size
        raise InfeasiblePlanError(
            strategy, "neighbouring robots come closer than 2 R_r (eq. 45/46)",
            robots=sorted(set(pairs) | {(i + 1) % n for i in pairs}), times=t[bad.any(axis=1)],
            formation_angles=angles)
    return float(np.min(usable - np.abs(b)))


def guard_plan(plan: FormationPlan, target: SampledTarget, strategy: str, target_radius: float,
               fov_margin: float) -> float:
    """The last word on every plan made from a target: its references on the planning grid are
    finite and keep every robot's target inside the usable FOV (to 1e-9 rad), whatever the strategy;
    otherwise InfeasiblePlanError. Returns the least FOV margin (rad)."""
    f = plan.formation(target.t)
    r = compute_references(target.states, f, plan.formation_angles)
    for name, arr in (("d", f.d), ("theta", f.theta), ("pose", r.pose), ("velocity", r.velocity),
                      ("bearing", r.bearing)):
        if not np.all(np.isfinite(arr)):
            raise InfeasiblePlanError(strategy, f"the plan's reference {name} is not finite (numerical failure)",
                                      formation_angles=plan.formation_angles)
    usable = C.effective_fov(plan.fov_half_angle, target_radius, f.d, fov_margin)
    slack = usable - np.abs(r.bearing)
    margin = float(np.min(slack))
    if not margin >= -1e-9:
        over = slack < -1e-9
        raise InfeasiblePlanError(
            strategy, f"the plan's references leave the usable FOV by {math.degrees(-margin):.3g} deg (numerical failure)",
            robots=np.flatnonzero(over.any(axis=0)), times=target.t[over.any(axis=1)],
            formation_angles=plan.formation_angles)
    return margin
