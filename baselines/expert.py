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
  (:meth:`baselines.experts.estimate.TargetEstimate.dead_reckon`);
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
from enclose_env.core import EncloseCore
from enclose_env.target import TARGETS

from baselines.constraints import planning_fov_half_angle
from baselines.experts import PlanTable, TargetEstimate, curvature_bound, formation_command
from baselines.plan import FormationPlan, rigid_plan
from baselines.policies import step_from_observation
from baselines.search import TargetSearch
from baselines.tracking import TrackingGains

def expert_strategies() -> tuple[str, ...]:
    """The strategies an expert can follow: "rigid" (no plan, Fig. 3) and every strategy of the
    planner's registry (:mod:`baselines.strategies.registry`)."""
    from baselines.strategies import STRATEGIES

    return ("rigid",) + STRATEGIES


#: default planning margin on the FOV half-angle, rad (0.25 deg; see the module docstring)
DEFAULT_FOV_MARGIN = math.radians(0.25)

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


def plan_for_env(core: EncloseCore, env: int, strategy: str, fov_margin: float = DEFAULT_FOV_MARGIN, **plan_kw: Any) -> FormationPlan:
    """The plan an expert uses in env ``env`` of ``core`` (raises InfeasiblePlanError)."""
    cfg = core.cfg
    if strategy == "rigid":
        return rigid_plan(core.radii, core.theta0, cfg.fov_half_angle)
    from baselines.strategies import ONLINE, get_strategy, make_plan  # the planner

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
    over dt as exact arcs, see :meth:`baselines.experts.estimate.TargetEstimate.dead_reckon`) by this fixed gain instead of replacing it; the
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
        #: the target as each robot knows it (baselines.experts.estimate)
        self.estimate = TargetEstimate(smoothing, delay_compensation)
        #: the plans on the control grid (baselines.experts.plan_table)
        self.table = PlanTable()
        self._plan_factory = plan_factory
        self._plan_kwargs = dict(plan_kwargs or {})
        self.core: EncloseCore | None = None
        self.plans: list[FormationPlan | None] = []

    # ------------------------------------------------------------------ protocol
    def reset(self, core: EncloseCore, env_mask=None) -> None:
        """(Re)build the plans of the envs in ``env_mask`` (B,) bool (all by default) and restart
        their estimates and searches."""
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
        self.table.update(self.plans, core.horizon, core.dt, core.N)
        self.estimate.reset(core, mask)
        if self.search is not None:
            self.search.reset(core, mask)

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
    def formation_at(self, steps: np.ndarray) -> np.ndarray:
        """Each env's plan at its step k_b: (B, 6, 2, N) fields of FormationState at (k dt, (k + 1/2) dt)."""
        return self.table.at(steps)

    def commands(self, obs: np.ndarray) -> np.ndarray:
        """(v, omega) commands (B, N, 2) in SI units from observations (B, N, OBS_DIM): the estimate of
        the target, the plan's references at the step, the control law, then the search."""
        core = self.core
        k = step_from_observation(obs[:, 0], core.horizon)  # (B,)
        fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd = self.estimate.update(obs, k)
        cmd = formation_command(fx, fy, rel, vt, wt, vdt, wdt, vdd, wdd, self.table.at(k), core.theta0, core.dt,
                                core.speed_scale[:, 0], core.speed_scale[:, 1], self.gains, self.feedback)
        if self.search is not None:
            cmd = self.search.commands(core, obs, k, fx, fy, cmd)
        self.estimate.remember(k, cmd)  # provisional: the next observation reports what was really applied
        return cmd


def make_expert(strategy: str, **kwargs: Any) -> ExpertPolicy:
    """The expert for ``strategy`` ("rigid" or one of baselines.strategies.STRATEGIES); keyword
    arguments go to :class:`ExpertPolicy` (``fov_margin``, ``gains``, ``plan_factory``, ``plan_kwargs``,
    ``feedback``, ``delay_compensation``, ``smoothing``, ``search``)."""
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
