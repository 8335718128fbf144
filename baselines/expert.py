"""Expert policies: a formation plan (Section IV) plus the Kanayama tracking law, run from each
robot's own observation.

What an expert uses, per robot and step (nothing else):

* from its observation (``enclose_env.core.OBS_FIELDS``): the target's position in its own frame
  (``target_fx``, ``target_fy``), the target's heading relative to its own (``target_cos_heading``,
  ``target_sin_heading``), the target's velocities as the robot knows them (``target_v``,
  ``target_omega``, ``target_vdot``, ``target_omegadot``: told exactly, noisy, delayed or estimated,
  whatever the env's ``velocity_source`` gives) and the step (``time_fraction``); under camera
  sensing also ``target_visible``, ``target_age`` and its own last command (``last_v``,
  ``last_omega``), to dead-reckon the target while it holds a stale measurement
  (:meth:`ExpertPolicy._dead_reckon`);
* the plan: d_i(t), theta_i(t) and their derivatives, built at reset. Offline strategies (B, D,
  combined) are planned from the target's known future (``core.target_motion(b)``), online ones
  (A, C) from the curvature bound alone (``cfg.random_kappa_max`` for random targets, the scenario's
  own signed curvature range [min kappa_t, max kappa_t] otherwise, see :func:`curvature_bound`), as
  Section IV-A/C allow.

The reference is computed in the target's frame from eq. 9-13 with the *observed* target velocities,
so the true robot or target state never enters: with the target at the origin heading along x, the
reference position is q = d (cos theta, sin theta) and the reference heading psi_r = atan2(p'_y, p'_x)
(eq. 10-11). With rel = phi_t - phi (observed) and f the target's position in the robot's frame, the
pose error in the robot's frame is ``e = f + R(rel) q`` and ``e_phi = wrap(psi_r + rel)``; the
feed-forward (v_ri, omega_ri) is sampled at t + dt/2 with the observed velocities extrapolated to the
middle of the step by their derivatives (see :class:`baselines.policies.FeedForwardPolicy`).

FOV edge. Strategies A and C put some robot exactly on |beta_ri| = beta at the curvature peak, and
time-stepping can cross it by a hair. The expert therefore plans with a default safety margin
:data:`DEFAULT_FOV_MARGIN` = 0.25 deg (the planner's ``fov_margin``); ``tests/test_expert.py`` checks
100 % time-in-FOV with it closed loop. Pass ``fov_margin=0`` to plan on the edge itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import OBS_FIELDS, TARGET_AGE_SCALE, EncloseCore
from enclose_env.geometry import wrap_angle
from enclose_env.references import (
    V_EPS,
    FormationState,
    reference_velocity_target_frame,
)
from enclose_env.target import TARGETS, TargetState

from .constraints import planning_fov_half_angle
from .plan import FormationPlan, rigid_plan
from .policies import step_from_observation
from .prediction import compensate
from .search import TargetSearch
from .tracking import TrackingGains, tracking_command

def expert_strategies() -> tuple[str, ...]:
    """The strategies an expert can follow: "rigid" (no plan, Fig. 3) and every strategy of the
    planner's registry (:mod:`baselines.strategies.registry`)."""
    from .strategies import STRATEGIES

    return ("rigid",) + STRATEGIES


#: default planning margin on the FOV half-angle, rad (0.25 deg; see the module docstring)
DEFAULT_FOV_MARGIN = math.radians(0.25)

_COL = {name: k for k, name in enumerate(OBS_FIELDS)}

#: the multiple k of the ``--fov-margin auto`` rule (:func:`auto_fov_margin`): for each strategy the
#: smallest k of the closed-loop table of ``enclose robustness noise --closed-loop`` that keeps it
#: >= 99.9 % time in FOV at every bearing noise level of the table (0.5-5 deg; docs/experts.md gives
#: the table). reachable-angles follows the FOV edge for long stretches, so it needs twice the margin.
AUTO_MARGIN_K = 1.0
AUTO_MARGIN_K_BY_STRATEGY = {"reachable-angles": 2.0}


def noise_sigma(cfg: EnvConfig) -> float:
    """The equivalent bearing noise sigma_eq (rad) of a configuration's measurement noise: what the
    closed loop turns into jitter of the target's true image angle.

    sigma_eq^2 = sigma_b^2 + (sigma_r / d_min)^2 + sigma_omega^2 dt / (2 k_phi) + (sigma_v / d_min)^2 dt / (2 k_x)

    with sigma_b the bearing noise (it is also on the relative heading, which the heading feedback
    turns 1:1 into a turn of the camera), a range error sigma_r seen across the nearest slot d_min,
    and the told velocity noise integrated by the tracking loop over its time constants 1/k_phi and
    1/k_x (a white rate error of std s held for dt in a loop of gain g leaves a state error of std
    s sqrt(dt / (2 g))). With ``velocity_source = "estimated"`` the velocities come from each robot's
    filter of the same noisy bearings and ranges; the rule does not cover that case (measured in
    docs/experts.md: the estimate lags at the curvature peaks and no margin up to 5 deg restores
    99.9 %)."""
    g = TrackingGains()
    d = float(np.min(cfg.radii))
    sv, sw = cfg.velocity_noise_std
    s2 = (cfg.bearing_noise_std ** 2 + (cfg.range_noise_std / d) ** 2
          + sw * sw * cfg.dt / (2 * g.k_phi) + (sv / d) ** 2 * cfg.dt / (2 * g.k_x))
    return math.sqrt(s2)


def resolve_fov_margin(value: str | float, cfg: EnvConfig, strategy: str | None = None) -> float:
    """A planning margin given as degrees or ``"auto"`` (:func:`auto_fov_margin` for ``strategy``),
    in rad; ValueError naming the value and the allowed range otherwise."""
    beta = math.degrees(float(np.min(planning_fov_half_angle(cfg))))  # the narrowest camera bounds it
    if isinstance(value, str) and value.strip().lower() == "auto":
        return auto_fov_margin(cfg, strategy=strategy)
    try:
        deg = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"fov_margin = {value!r} must be 'auto' or degrees in [0, {beta:g})") from None
    if not (math.isfinite(deg) and 0 <= deg < beta):
        raise ValueError(f"fov_margin = {value!r} deg is outside the allowed range [0, {beta:g}) (or 'auto')")
    return math.radians(deg)


def auto_margin_k(strategy: str | None = None) -> float:
    """The rule's multiple k for ``strategy`` (:data:`AUTO_MARGIN_K_BY_STRATEGY`, else
    :data:`AUTO_MARGIN_K`)."""
    return AUTO_MARGIN_K_BY_STRATEGY.get(strategy, AUTO_MARGIN_K) if strategy else AUTO_MARGIN_K


def auto_fov_margin(cfg: EnvConfig, k: float | None = None, strategy: str | None = None) -> float:
    """The planning margin (rad) of ``--fov-margin auto`` for a configuration's noise:
    :data:`DEFAULT_FOV_MARGIN` + k sigma_eq (:func:`noise_sigma`), capped at half the FOV half-angle;
    k is :func:`auto_margin_k` of ``strategy`` unless given.

    Latency adds nothing: the experts' delay compensation (on by default) keeps every strategy at
    100 % time in FOV up to 2 s of latency on the paper's scenario (``enclose robustness latency``);
    without compensation no margin saves the loop past about 0.7 s."""
    k = auto_margin_k(strategy) if k is None else k
    if not (math.isfinite(float(k)) and float(k) >= 0):
        raise ValueError(f"k = {k!r} is outside the allowed range [0, inf)")
    return min(DEFAULT_FOV_MARGIN + float(k) * noise_sigma(cfg), 0.5 * float(np.min(planning_fov_half_angle(cfg))))


def curvature_bound(core: EncloseCore, env: int = 0) -> tuple[float, float] | None:
    """The a-priori signed curvature range (kappa_min, kappa_max) an online strategy is given for env
    ``env`` when the target is random: +-``cfg.random_kappa_max`` (such targets may turn either way).
    None for a designed path (scenario or CSV): its online plan is made from the path's own signed
    range [min kappa_t, max kappa_t], measured by the planner exactly as ``enclose plan`` measures it
    (knots and the interpolation between them). A target that turns one way only therefore keeps
    its one-sided range: a symmetric [-max |kappa|, max |kappa|] would ask the constant angles of
    strategy C to cover turns the target never makes, and can call a feasible plan infeasible."""
    source = TARGETS[core.cfg.target]
    if source.seeded or source.reactive:  # random, or evasive (its curvature is bounded by construction)
        k = float(core.cfg.random_kappa_max)
        return -k, k
    return None


def plan_for_env(core: EncloseCore, env: int, strategy: str, fov_margin: float = DEFAULT_FOV_MARGIN, **plan_kw: Any) -> FormationPlan:
    """The plan an expert uses in env ``env`` of ``core`` (raises InfeasiblePlanError)."""
    cfg = core.cfg
    if strategy == "rigid":
        return rigid_plan(core.radii, core.theta0, cfg.fov_half_angle)
    from .strategies import ONLINE, get_strategy, make_plan  # the planner

    kw: dict[str, Any] = {
        "formation_radii": core.radii,
        "formation_angles": core.theta0,
        "fov_half_angle": planning_fov_half_angle(cfg),  # per robot for mixed cameras
        "target_radius": cfg.target_radius,
        "robot_safety_radius": cfg.robot_safety_radius,
        "target_safety_radius": cfg.target_safety_radius,
        "fov_margin": fov_margin,
        "max_speed": cfg.max_speed,
        "max_turn_rate": cfg.max_turn_rate,
    }
    if cfg.obstacles and "obstacles" in get_strategy(strategy).options:
        kw["obstacles"] = cfg.obstacles  # the scene's walls bound the plan (the others ignore them)
    kw.update(plan_kw)
    online = ONLINE.get(strategy, False) if isinstance(ONLINE, dict) else strategy in ONLINE
    if not online and TARGETS[cfg.target].reactive:
        raise ValueError(
            f"strategy = {strategy!r} plans from the target's known future, which target = {cfg.target!r} "
            f"(evasive) does not have; use an online strategy ({[s for s, on in ONLINE.items() if on]}) or 'rigid'"
        )
    bound = curvature_bound(core, env)
    if online and ("kappa_max" in kw or bound is not None):
        if "kappa_max" not in kw:
            kw["kappa_min"], kw["kappa_max"] = bound
        return make_plan(strategy, None, **kw)
    tm = core.target_motion(env)
    if online:  # a designed path: the planner measures its signed curvature range
        return make_plan(strategy, tm, **kw)
    kw.setdefault("times", tm.t)
    return make_plan(strategy, tm, **kw)


class ExpertPolicy:
    """Plan + tracking from observations; SB3-style ``predict`` (see :mod:`baselines.policies`).

    ``strategy``: "rigid" or one of ``baselines.strategies.STRATEGIES``. ``fov_margin`` (rad, >= 0)
    is the planning margin on the FOV. ``gains``: :class:`~baselines.tracking.TrackingGains`.
    ``plan_factory(core, b) -> FormationPlan`` overrides how plans are made (tests, custom plans).
    ``plan_kwargs`` go to ``make_plan`` (e.g. ``alpha``). ``feedback=False`` drops the tracking
    feedback: pure feed-forward of (v_ri, omega_ri) from the observed target velocities (the paper's
    kinematic simulations; used by the latency study). ``delay_compensation`` (on by default): with a
    measurement latency (``cfg.latency_steps`` > 0) the expert moves each measurement to the present
    before tracking, through the commands it applied since and the target's estimated motion
    (:mod:`baselines.prediction`); off, it tracks the stale measurement as if it were current (the
    loop then destabilises between 6 and 7 steps of latency at dt = 0.1 s). No effect without latency.
    ``smoothing`` (0, 1]: with measurement noise (and no latency) each fresh measurement of the
    target's relative pose corrects the estimate propagated from the previous step (both motions
    over dt as exact arcs, see :meth:`_dead_reckon`) by this fixed gain instead of replacing it; the
    propagation is exact up to the told velocities' errors, so the default 0.1 averages about 19
    measurements (noise std x 0.23) at no visible lag. 1 takes every measurement as it is. Without
    noise the measurements are always taken as they are.
    ``search`` (on by default): a robot without a fresh measurement whose estimate is contradicted by
    its camera, or that has been blind too long, turns to find the target (:mod:`baselines.search`);
    never for ``rigid``, the formation that ignores the FOV by definition (Fig. 3).
    """

    def __init__(
        self,
        strategy: str = "rigid",
        *,
        fov_margin: float = DEFAULT_FOV_MARGIN,
        gains: TrackingGains | None = None,
        plan_factory: Callable[[EncloseCore, int], FormationPlan] | None = None,
        plan_kwargs: dict[str, Any] | None = None,
        feedback: bool = True,
        delay_compensation: bool = True,
        smoothing: float = 0.1,
        search: bool = True,
    ):
        if plan_factory is None and strategy not in expert_strategies():
            raise ValueError(f"strategy = {strategy!r} is not one of {list(expert_strategies())}")
        if not (math.isfinite(fov_margin) and fov_margin >= 0):
            raise ValueError(f"fov_margin = {fov_margin!r} rad is outside the allowed range [0, beta)")
        self.strategy = strategy
        self.fov_margin = float(fov_margin)
        self.gains = TrackingGains() if gains is None else gains
        self.feedback = bool(feedback)
        self.delay_compensation = bool(delay_compensation)
        if not (math.isfinite(smoothing) and 0 < smoothing <= 1):
            raise ValueError(f"smoothing = {smoothing!r} is outside the allowed range (0, 1]")
        self.smoothing = float(smoothing)
        self.search = TargetSearch() if search and strategy != "rigid" else None  # rigid ignores the FOV
        self._cmd: np.ndarray | None = None  # (B, L + 1, N, 2) applied commands, ring over steps
        self._cmd_step: np.ndarray | None = None  # (B, L + 1) the step each ring slot holds
        self._plan_factory = plan_factory
        self._plan_kwargs = dict(plan_kwargs or {})
        self.core: EncloseCore | None = None
        self.plans: list[FormationPlan | None] = []

    # ------------------------------------------------------------------ protocol
    def reset(self, core: EncloseCore, env_mask=None) -> None:
        """(Re)build the plans of the envs in ``env_mask`` (B,) bool (all by default)."""
        if self.core is not core:
            self.core = core
            self.plans = [None] * core.B
        # the half-angle the plans keep (the narrowest camera, offsets taken off); the rigid formation
        # plans nothing, so its cameras may be mounted anyhow
        beta_min = float(np.min(core.cfg.fov_half_angles if self.strategy == "rigid"
                                else planning_fov_half_angle(core.cfg)))
        if self.fov_margin >= beta_min:
            raise ValueError(
                f"fov_margin = {self.fov_margin!r} rad is outside the allowed range [0, {beta_min!r})"
            )
        mask = np.ones(core.B, dtype=bool) if env_mask is None else np.asarray(env_mask, dtype=bool)
        shared: FormationPlan | None = None
        for b in np.flatnonzero(mask):
            if self._plan_factory is not None:
                self.plans[b] = self._plan_factory(core, int(b))
            elif core.shared_target and shared is not None:
                self.plans[b] = shared  # same target, same config: same plan
            else:
                self.plans[b] = plan_for_env(core, int(b), self.strategy, self.fov_margin, **self._plan_kwargs)
                shared = self.plans[b]
        if any(p is None for p in self.plans):
            missing = [b for b, p in enumerate(self.plans) if p is None]
            raise RuntimeError(f"envs {missing} have no plan yet: reset(core) once with every env")
        self._tabulate()
        if core.cfg.velocity_source == "estimated":
            self._set_motion_bounds(mask)
        if getattr(self, "_k_last", None) is not None and self._k_last.shape == (core.B,):
            self._k_last[mask] = -10  # a reset env has no previous step
            self._k_prev[mask] = -10
        if self._cmd_step is not None and self._cmd_step.shape[0] == core.B:
            self._cmd_step[mask] = -(2**62)  # a reset env has applied no command yet

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions (B * N, 2) float32 in [-1, 1] for observations (B * N, OBS_DIM)."""
        core = self.core
        if core is None:
            raise RuntimeError("call reset(core) before predict()")
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape != (core.B * core.N, core.obs_dim):
            raise ValueError(f"observation must have shape ({core.B * core.N}, {core.obs_dim}), got {obs.shape}")
        obs = obs.reshape(core.B, core.N, core.obs_dim)
        cmd = self.commands(obs)  # (B, N, 2) SI
        act = np.clip(cmd / core.speed_scale, -1.0, 1.0)
        return act.reshape(core.B * core.N, 2).astype(np.float32), state

    # ------------------------------------------------------------------ the law
    def _tabulate(self) -> None:
        """Each plan on the control grid: d, ddot, ..., thetaddot at k dt and (k + 1/2) dt,
        k = 0..horizon, so that predict() is a lookup (the observation's time is always k dt).
        One table when every env shares a plan, else one per env; only new plans are tabulated, so
        a partial reset costs one plan's table per reset env."""
        core = self.core
        k = np.arange(core.horizon + 1) * core.dt
        times = np.concatenate([k, k + 0.5 * core.dt])
        shared = all(p is self.plans[0] for p in self.plans)
        rows = 1 if shared else core.B
        tables = getattr(self, "_tables", None)
        if tables is None or tables.shape != (rows, 6, 2, k.size, core.N):
            self._tables = np.empty((rows, 6, 2, k.size, core.N))  # (P, 6, 2, K + 1, N)
            self._table_plans: list[FormationPlan | None] = [None] * rows
        for r in range(rows):
            plan = self.plans[r]
            if self._table_plans[r] is not plan:
                f = plan.formation(times)
                arr = np.stack([np.broadcast_to(np.asarray(x, float), (times.size, core.N)) for x in f])
                self._tables[r] = arr.reshape(6, 2, k.size, core.N)
                self._table_plans[r] = plan
        self._table_index = np.zeros(core.B, dtype=np.int64) if shared else np.arange(core.B)

    #: relative widening of the a-priori ranges of the target's motion (see _set_motion_bounds)
    BOUND_SLACK = 0.1

    def _set_motion_bounds(self, mask: np.ndarray) -> None:
        """The a-priori ranges of the target's motion in the envs of ``mask``, for estimated
        velocities: the curvature range the plans assume (Assumption 1: +-``random_kappa_max`` for
        random targets, the path's own signed range [min kappa_t, max kappa_t] otherwise), and
        max v_t, max |vdot_t|, max |omegadot_t| of the target's profile, each widened by
        ``BOUND_SLACK`` (for an evasive target only the curvature bound, since its future is not
        known). Rows (B, 5): kappa_min, kappa_max, v_max, vdot_max, omegadot_max."""
        core = self.core
        if getattr(self, "_bounds", None) is None or self._bounds.shape != (core.B, 5):
            self._bounds = np.zeros((core.B, 5))
        if TARGETS[core.cfg.target].reactive:  # an evasive target's future is unknown: its curvature bound only
            lo, hi = curvature_bound(core, 0)
            pad = self.BOUND_SLACK * max(abs(lo), abs(hi), 1e-3)
            self._bounds[mask] = (lo - pad, hi + pad, np.inf, np.inf, np.inf)
            return
        for b in np.flatnonzero(mask):
            tm = core.target_motion(int(b))
            v = np.asarray(tm.v, dtype=float)
            kap = np.where(v > V_EPS, np.asarray(tm.omega, dtype=float) / np.where(v > V_EPS, v, 1.0), 0.0)
            bound = curvature_bound(core, int(b))
            lo, hi = (float(kap.min()), float(kap.max())) if bound is None else bound
            pad = self.BOUND_SLACK * max(abs(lo), abs(hi), 1e-3)
            self._bounds[b] = (lo - pad, hi + pad, (1 + self.BOUND_SLACK) * float(np.max(np.abs(v))),
                               (1 + self.BOUND_SLACK) * float(np.max(np.abs(tm.vdot))) + 1e-3,
                               (1 + self.BOUND_SLACK) * float(np.max(np.abs(tm.omegadot))) + 1e-3)

    def _gate_estimates(self, vt, wt, vdt, wdt):
        """Estimated velocities held inside the a-priori ranges of :meth:`_set_motion_bounds`: a
        filter that has not settled yet (it starts from zero velocities) or that predicts blind
        through a dropout can report a turn rate the target cannot have, and the feed-forward
        follows it straight out of view (with camera sensing the robot then never measures again).
        omega_t is held in [kappa_min v_t, kappa_max v_t]; where it had to be moved, omegadot_t is
        not trusted either and is set to 0."""
        bd = self._bounds[:, None, :]  # (B, 1, 5)
        vt = np.clip(vt, 0.0, bd[..., 2])
        lo, hi = np.minimum(bd[..., 0] * vt, bd[..., 1] * vt), np.maximum(bd[..., 0] * vt, bd[..., 1] * vt)
        w_c = np.clip(wt, lo, hi)
        wdt = np.where(w_c != wt, 0.0, np.clip(wdt, -bd[..., 4], bd[..., 4]))
        return vt, w_c, np.clip(vdt, -bd[..., 3], bd[..., 3]), wdt

    def _hold_blind(self, obs, k, vt, wt, vdt, wdt):
        """Estimated velocities through a camera dropout: the estimate of the last step the robot saw
        the target, held (rates zero), instead of the filter's blind prediction, which extrapolates
        a lagging turn-rate estimate (the dropouts start where the target turns hardest)."""
        seen = obs[..., _COL["target_visible"]] > 0.5
        held = getattr(self, "_blind", None)
        if held is None or held.shape != (4,) + vt.shape:
            self._blind = held = np.stack([vt, wt, vdt, wdt])
        cur = np.stack([vt, wt, np.zeros_like(vdt), np.zeros_like(wdt)])
        now = np.stack([vt, wt, vdt, wdt])
        out = np.where(seen[None], now, held)
        out[2:] = np.where(seen[None], out[2:], 0.0)
        self._blind = np.where(seen[None], cur, held)
        return out[0], out[1], out[2], out[3]

    def formation_at(self, steps: np.ndarray) -> np.ndarray:
        """Each env's plan at its step k_b: (B, 6, 2, N) fields of FormationState at (k dt, (k + 1/2) dt)."""
        k = np.clip(np.asarray(steps, dtype=np.int64), 0, self.core.horizon)
        return self._tables[self._table_index, :, :, k]

    def _second_derivatives(self, k: np.ndarray, vdt: np.ndarray, wdt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backward differences of the observed vdot_t, omegadot_t over the last step (B, N) each;
        zero where the previous step was not seen. The feed-forward needs omegadot_t at t + dt/2:
        near a slow reference (small |p'|) omega_ri is about 50 times more sensitive to it than to
        omega_t, so holding it at its value at t makes an open-loop run drift (a closed loop absorbs
        it either way). Calling predict twice on the same step reuses the same difference."""
        B = k.shape[0]
        cur = np.stack([vdt, wdt])  # (2, B, N)
        if getattr(self, "_k_last", None) is None or self._k_last.shape != (B,):
            self._k_last = np.full(B, -10, dtype=np.int64)
            self._k_prev = np.full(B, -10, dtype=np.int64)
            self._d_last = np.zeros_like(cur)
            self._d_prev = np.zeros_like(cur)
        new = k != self._k_last
        self._k_prev[new], self._d_prev[:, new] = self._k_last[new], self._d_last[:, new]
        self._k_last[new], self._d_last[:, new] = k[new], cur[:, new]
        ok = (self._k_prev == k - 1)[None, :, None]
        d2 = np.where(ok, (cur - self._d_prev) / self.core.dt, 0.0)
        return d2[0], d2[1]

    def _smoothing_gain(self) -> float:
        """Gain of the measurement correction in :meth:`_dead_reckon`: 1 (take each measurement as it
        is) without measurement noise or with latency, else ``self.smoothing``."""
        cfg = self.core.cfg
        noisy = cfg.bearing_noise_std > 0 or cfg.range_noise_std > 0
        return float(self.smoothing) if noisy and cfg.latency_steps == 0 else 1.0

    def _dead_reckon(self, obs, k, fx, fy, rel, vt, wt, latency: int = 0):
        """The target's position and heading in each robot's frame, (B, N) each. With camera sensing
        a robot that does not see the target holds its last measurement, which goes stale as both
        move; so where the observation is not fresh (neither ``target_visible`` nor a measurement
        taken this step), carry the previous step's estimate forward: the target along its arc with
        the observed (v_t, omega_t), the robot along its own command of that step, both exact arcs
        over dt (eq. 1-2). With ``sensing='full'`` every observation is fresh.

        ``latency`` (the compensated latency L, 0 without compensation): the estimate then stands for
        the measurement's frame, step k - L (:meth:`_compensate` replays the commands k - L .. k - 1
        on top of it), so one step forward replays the command of step k - 1 - L from the ring, not
        the last one; before step L + 1 the measurement's step stays 0 and nothing moves."""
        core, cfg, dt = self.core, self.core.cfg, self.core.dt
        age = obs[..., _COL["target_age"]] * TARGET_AGE_SCALE
        fresh = (obs[..., _COL["target_visible"]] > 0.5) | (age <= cfg.latency_steps * dt + 1e-6)
        st = getattr(self, "_dr", None)
        if st is None or st.shape != (core.B, core.N, 5):
            self._dr = st = np.stack([fx, fy, rel, vt, wt], axis=-1)
            self._dr_k = np.full(core.B, -10, dtype=np.int64)
        same = (k == self._dr_k)[:, None]  # predict() again on the same step: same answer
        follow = (k == self._dr_k + 1)[:, None] & ~fresh  # propagate the previous estimate
        if latency > 0:
            v, w, moved = self._window_command(k - 1 - latency, latency)
        else:
            v = obs[..., _COL["last_v"]] * core.speed_scale[:, 0]  # (B, N): each robot's own limits
            w = obs[..., _COL["last_omega"]] * core.speed_scale[:, 1]
            moved = np.ones(core.B, dtype=bool)
        # the frame stays where the measurement's step does not advance (k <= L): no motion at all
        v, w = np.where(moved[:, None], v, 0.0), np.where(moved[:, None], w, 0.0)
        vt_s, wt_s = np.where(moved[:, None], vt, 0.0), np.where(moved[:, None], wt, 0.0)
        st = st.copy()
        st[..., 3], st[..., 4] = np.where(moved[:, None], st[..., 3], 0.0), np.where(moved[:, None], st[..., 4], 0.0)
        h, ht = 0.5 * w * dt, 0.5 * 0.5 * (st[..., 4] + wt_s) * dt
        cr = v * dt * np.sinc(h / np.pi)  # robot's chord and the target's (mean told velocities)
        ct = 0.5 * (st[..., 3] + vt_s) * dt * np.sinc(ht / np.pi)
        px = st[..., 0] + ct * np.cos(st[..., 2] + ht) - cr * np.cos(h)
        py = st[..., 1] + ct * np.sin(st[..., 2] + ht) - cr * np.sin(h)
        c2, s2 = np.cos(2 * h), np.sin(2 * h)
        prop = np.stack([c2 * px + s2 * py, c2 * py - s2 * px, wrap_angle(st[..., 2] + 2 * ht - 2 * h)], axis=-1)
        cur = np.stack([fx, fy, rel], axis=-1)
        gain = self._smoothing_gain()
        if gain < 1.0:  # a noisy fresh measurement corrects the propagated estimate by a fixed gain
            blend = (k == self._dr_k + 1)[:, None] & fresh
            inno = cur - prop
            inno[..., 2] = wrap_angle(inno[..., 2])
            smooth = prop + gain * inno
            smooth[..., 2] = wrap_angle(smooth[..., 2])
            cur = np.where(blend[..., None], smooth, cur)
        est = np.where(same[..., None], st[..., :3], np.where(follow[..., None], prop, cur))
        self._dr = np.concatenate([est, np.stack([vt, wt], axis=-1)], axis=-1)
        self._dr_k = k.copy()
        return est[..., 0], est[..., 1], est[..., 2]

    def commands(self, obs: np.ndarray) -> np.ndarray:
        """(v, omega) commands (B, N, 2) in SI units from observations (B, N, OBS_DIM)."""
        core = self.core
        cfg = core.cfg
        dt = core.dt
        sc = cfg.observation_scale
        fx, fy = obs[..., _COL["target_fx"]] * sc, obs[..., _COL["target_fy"]] * sc  # (B, N)
        rel = np.arctan2(obs[..., _COL["target_sin_heading"]], obs[..., _COL["target_cos_heading"]])
        vmax, wmax = core.speed_scale[:, 0], core.speed_scale[:, 1]  # (N,): the observation is per robot
        vt = obs[..., _COL["target_v"]] * vmax
        wt = obs[..., _COL["target_omega"]] * wmax
        vdt = obs[..., _COL["target_vdot"]] * vmax
        wdt = obs[..., _COL["target_omegadot"]] * wmax
        k = step_from_observation(obs[:, 0], core.horizon)  # (B,)
        if cfg.velocity_source == "estimated":
            vt, wt, vdt, wdt = self._gate_estimates(vt, wt, vdt, wdt)
            if cfg.sensing == "camera":
                vt, wt, vdt, wdt = self._hold_blind(obs, k, vt, wt, vdt, wdt)
        latency = cfg.latency_steps if self.delay_compensation else 0
        fx, fy, rel = self._dead_reckon(obs, k, fx, fy, rel, vt, wt, latency)
        vdd, wdd = self._second_derivatives(k, vdt, wdt)
        if latency > 0:
            last = obs[..., [_COL["last_v"], _COL["last_omega"]]] * core.speed_scale  # applied at k - 1
            fx, fy, rel, vt, wt, vdt, wdt = self._compensate(k, latency, last, fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd)
        f = self.formation_at(k)  # (B, 6, 2, N)
        # eq. 10 and its derivative in the target's frame at (t, t + dt/2), per robot (each has its own
        # velocity estimate): target fields (2, B, N), formation fields (2, B, N, 1)
        h = np.array([0.0, 0.5 * dt])[:, None, None]  # (2, 1, 1)
        w_s = wt + h * wdt + 0.5 * h * h * wdd  # (2, B, N)
        tgt = TargetState(None, None, None, vt + h * vdt + 0.5 * h * h * vdd, w_s, vdt + h * vdd, wdt + h * wdd)
        fs = FormationState(*np.moveaxis(f, (1, 2), (0, 1))[..., None])  # fields (2, B, N, 1)
        px, py, pxd, pyd = (x[..., 0] for x in reference_velocity_target_frame(tgt, fs))  # (2, B, N)
        d0, th0 = fs.d[0, ..., 0], fs.theta[0, ..., 0]  # (B, N) at t
        qx, qy = d0 * np.cos(th0), d0 * np.sin(th0)  # reference position, target frame (eq. 9)
        # heading (eq. 11) at t; Remark 1 (v_ri = 0): the heading that centres the target, as in references.py
        moving0 = np.hypot(px[0], py[0]) > V_EPS
        psi = np.where(moving0, np.arctan2(py[0], px[0]), th0 - core.theta0)
        # feed-forward (eq. 12-13) at t + dt/2
        v2 = px[1] * px[1] + py[1] * py[1]
        v_ff = np.sqrt(v2)
        moving1 = v_ff > V_EPS
        w_ff = np.where(moving1, w_s[1] + (px[1] * pyd[1] - py[1] * pxd[1]) / np.where(moving1, v2, 1.0), w_s[1])
        c, s = np.cos(rel), np.sin(rel)
        ex = fx + c * qx - s * qy
        ey = fy + s * qx + c * qy
        ephi = wrap_angle(psi + rel)
        if not self.feedback:
            ex, ey, ephi = np.zeros_like(ex), np.zeros_like(ey), np.zeros_like(ephi)
        cmd = tracking_command(ex, ey, ephi, v_ff, w_ff, vmax, wmax, self.gains)
        if self.search is not None:
            cmd = self.search.commands(core, obs, k, fx, fy, cmd)
        if latency > 0:  # provisional: the next observation reports what was really applied
            self._remember(k, latency, cmd)
        return cmd

    def _remember(self, steps: np.ndarray, latency: int, cmd: np.ndarray) -> None:
        """Store the commands (B, N, 2) applied at ``steps`` (B,) in the ring of the last latency + 1."""
        B = steps.shape[0]
        size = latency + 1
        if self._cmd is None or self._cmd.shape[:2] != (B, size):
            self._cmd = np.zeros((B, size, self.core.N, 2))
            self._cmd_step = np.full((B, size), -(2**62), dtype=np.int64)
        ok = steps >= 0
        b, slot = np.flatnonzero(ok), steps[ok] % size
        self._cmd[b, slot] = cmd[ok]
        self._cmd_step[b, slot] = steps[ok]

    def _window_command(self, steps: np.ndarray, latency: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commands (v, omega) (B, N) applied at ``steps`` (B,) from the ring, and (B,) whether
        the step is >= 0 (zeros where it is negative or the ring does not hold it)."""
        B, N = self.core.B, self.core.N
        moved = steps >= 0
        if self._cmd is None or self._cmd.shape[:2] != (B, latency + 1):
            return np.zeros((B, N)), np.zeros((B, N)), moved
        b = np.arange(B)
        slot = np.where(moved, steps, 0) % (latency + 1)
        held = moved & (self._cmd_step[b, slot] == steps)
        cmd = np.where(held[:, None, None], self._cmd[b, slot], 0.0)
        return cmd[..., 0], cmd[..., 1], moved

    def _compensate(self, k, latency, last, fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd):
        """The delayed measurement of step k - min(k, latency) moved to step k (baselines.prediction).
        The commands of the window come from the observations' last_v/last_omega (whoever drove the
        robot, e.g. a learner under DAgger), or the expert's own where a step was not observed."""
        self._remember(k - 1, latency, last)
        d = np.minimum(k, latency)  # (B,): the env repeats the first measurement before step `latency`
        j = np.arange(latency)[:, None]  # window row j holds step k - d + j
        steps_w = k[None, :] - d[None, :] + j  # (L, B)
        slot = steps_w % (latency + 1)
        b = np.arange(k.shape[0])[None, :]
        active = (j < d[None, :]) & (self._cmd_step[b, slot] == steps_w)  # (L, B)
        cmds = self._cmd[b, slot]  # (L, B, N, 2)
        return compensate(fx, fy, rel, vt, wt, vdt, wdt, cmds, active[..., None], d[:, None], self.core.dt, vdd, wdd)


def make_expert(strategy: str, **kwargs: Any) -> ExpertPolicy:
    """The expert for ``strategy`` ("rigid" or one of baselines.strategies.STRATEGIES); keyword
    arguments go to :class:`ExpertPolicy` (``fov_margin``, ``gains``, ``plan_factory``, ``plan_kwargs``,
    ``feedback``, ``delay_compensation``).
    ``fov_margin_deg`` is accepted as a CLI convenience."""
    if "fov_margin_deg" in kwargs:
        kwargs["fov_margin"] = math.radians(float(kwargs.pop("fov_margin_deg")))
    return ExpertPolicy(strategy, **kwargs)


def expert_action(core: EncloseCore, policy, obs) -> np.ndarray:
    """Normalised actions (B, N, 2) of ``policy`` (already reset on ``core``) for observations
    (B, N, OBS_DIM): what the env puts in ``info["expert_action"]``."""
    flat = np.asarray(obs).reshape(core.B * core.N, -1)
    act, _ = policy.predict(flat, deterministic=True)
    return np.asarray(act, dtype=np.float64).reshape(core.B, core.N, 2)


def start_on_plan(core: EncloseCore, policy: ExpertPolicy,
                  perturbation: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Move every env's robots onto their plan's reference poses at t = 0 (the paper's assumption
    that the robots start on the formation; ``EncloseCore.reset`` starts them on the rigid d_0i,
    theta_0i instead), optionally plus a perturbation (B, N, 3). Call right after ``core.reset`` and
    ``policy.reset(core)``; returns the fresh (observations, info) from ``core.set_poses``."""
    if policy.core is not core:
        raise ValueError("policy must be reset on this core first: policy.reset(core)")
    poses = core.robots.copy()
    for b in range(core.B):
        ref = policy.plans[b].references(core.target_motion(b), np.array([0.0]))
        poses[b] = ref.pose[0]
    if perturbation is not None:
        poses += np.asarray(perturbation, dtype=float)
    return core.set_poses(poses)
