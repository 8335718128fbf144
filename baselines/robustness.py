"""The paper's robustness study (Section IV-E): noise on the target's velocities (Fig. 9) and latency
of the velocity estimates (Fig. 10), on the paper's scenario (ellipse, N = 5, beta = 30 deg, d_0 = 5 m).

What is computed (the paper prints no code; this is our reading of Section IV-E, stated so it can be
checked):

Fig. 9, noise. For sigma = 0..10 the target's velocity profile is perturbed at every knot by i.i.d.
Gaussian noise, sigma_v = sigma / 1e3 m/s on v_t and sigma_omega = sigma / 1e4 rad/s on omega_t
(``TargetMotion.with_noise``, pose re-integrated), 100 seeded repetitions per sigma, the same noise
draw for every strategy (common random numbers). Two rows:

* ``noisy-plan`` ("the target evolution estimation used in the proposed strategies" is noisy): each
  strategy plans from the noisy data (A and C from its curvature range, B and D from its whole
  profile) while the target moves on the ideal ellipse. Metrics: the minimum FOV margin
  min_{t,i} (beta - |beta_ri|) (paper Fig. 9(a), (c)) and the change of the planned parameter with
  respect to the noise-free plan: max_t (d(t; 0) - d(t; sigma)) of the farthest robot for the scale
  strategies (Fig. 9(b)), max_{t,i} |theta_i(t; 0) - theta_i(t; sigma)| for the angle strategies
  (Fig. 9(d)).
* ``ideal-plan``: each strategy plans from the ideal data and the target moves with the noisy
  profile (Fig. 9(e), (f)); metric: the minimum FOV margin.

In Fig. 9 beta_ri is the projection of eq. 15 with the robot exactly on the reference it follows (as
in the paper's planner figures), so the figure isolates the planner; the closed loop with tracking is
what ``enclose simulate`` and the env's noise options do.

Fig. 10, latency. tau = 0..10 s, simulation 200 s, dt = 0.1 s, in the env (:func:`delay_task`): each
expert plans from the exact data, starts on its plan, and receives the target's velocities (v_t,
omega_t and derivatives) as they were tau seconds earlier (t < tau: the first sample), while its
camera's bearing, range and relative heading are current. Two modes: ``open-loop`` (feed-forward of
eq. 12-13 only, a kinematic simulation as in the paper) and ``closed-loop`` (with the tracking
feedback, which absorbs most of the latency). Box plots over every (t, i) sample of
beta_ri(0) - beta_ri(tau), and the maximum |beta_ri(tau)|. (A camera delay on the positions too is the
env's ``latency_steps`` option.)

Margin search (:func:`margin_search`): the ideal-plan row re-run with each planning margin of a grid
(:data:`MARGIN_GRID_DEG`), same noise draws, to report the smallest margin that keeps every
repetition in view at each sigma (the safety margin the paper recommends, Section IV-E).

``fov_margin`` (rad) plans every
strategy with beta - margin (the paper's safety margin); margins are always reported against the
nominal beta.

Work is split into tasks (chunks of repetitions of one sigma for Fig. 9; one batched core per mode for
Fig. 10, every strategy and tau in it), the noise seeded from (seed, sigma index, repetition) only,
so results are identical whatever the number of worker processes.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import atomic_path, write_text_atomic
from baselines.processes import exit_with_parent
from enclose_env.config import EnvConfig
from enclose_env.geometry import wrap_angle
from enclose_env.references import FormationState, reference_bearing
from enclose_env.target import TargetMotion, TargetState, paper_ellipse

from baselines.constraints import InfeasiblePlanError
from baselines.plan import FormationPlan

#: the four strategies of Fig. 9-10 (Sections IV-A to IV-D)
PAPER_STRATEGIES = ("constant-scale", "variable-scale", "constant-angles", "variable-angles")
SCALE_STRATEGIES = ("constant-scale", "variable-scale")
SIGMAS = tuple(range(11))
TAUS = tuple(float(x) for x in range(11))
ROWS = ("noisy-plan", "ideal-plan")
#: a reference-level margin above -1e-6 deg counts as in view (plans on the edge give -1e-15 by rounding)
IN_VIEW_TOL_DEG = 1e-6
NOISE_FIELDS = ("strategy", "row", "sigma", "rep", "feasible", "min_margin_deg", "change", "change_unit")
DELAY_FIELDS = (
    "mode", "strategy", "tau_s", "n_samples", "diff_min_deg", "diff_q1_deg", "diff_median_deg", "diff_q3_deg",
    "diff_max_deg", "max_abs_beta_deg", "time_in_fov",
)


def paper_config() -> EnvConfig:
    """The scenario of Section IV-E (the defaults of :class:`EnvConfig`)."""
    return EnvConfig()


def _check_margin(fov_margin: float, cfg: EnvConfig) -> float:
    m = float(fov_margin)
    if not (math.isfinite(m) and 0.0 <= m < cfg.fov_half_angle):
        raise ValueError(
            f"fov_margin = {fov_margin!r} rad is outside the allowed range [0, {cfg.fov_half_angle!r}) "
            f"(as fov_margin_deg: [0, {math.degrees(cfg.fov_half_angle):g}))"
        )
    return m


def plan_from_data(strategy: str, motion: TargetMotion, cfg: EnvConfig, fov_margin: float = 0.0) -> FormationPlan:
    """A strategy's plan from a target profile: online ones (A, C) from its signed curvature range
    [min kappa_t, max kappa_t] (measured by the planner on the profile, between the samples too, as
    ``enclose plan`` does; a one-sided profile keeps its one-sided range), offline ones from the whole
    profile. Raises InfeasiblePlanError."""
    from baselines.strategies import make_plan

    kw: dict[str, Any] = {
        "formation_radii": cfg.radii, "formation_angles": cfg.angles, "fov_half_angle": cfg.fov_half_angle,
        "target_radius": cfg.target_radius, "robot_safety_radius": cfg.robot_safety_radius,
        "target_safety_radius": cfg.target_safety_radius, "fov_margin": float(fov_margin),
    }
    return make_plan(strategy, motion, times=motion.t, **kw)


def _stack_state(states: Sequence[TargetState]) -> TargetState:
    return TargetState(*(np.concatenate([np.asarray(getattr(s, f), float) for s in states]) for f in TargetState._fields))


def _rows_state(states: Sequence[TargetState]) -> TargetState:
    """The repetitions' target states as one TargetState of (R, K) fields (one row per repetition)."""
    return TargetState(*(np.stack([np.asarray(getattr(s, f), float) for s in states]) for f in TargetState._fields))


#: repetitions per call of compute_references in :func:`_bearings` (temporaries that fit in cache)
BEARING_CHUNK = 8


def _bearings(states: TargetState, f: FormationState, theta0: np.ndarray) -> np.ndarray:
    """beta_ri (R, K, N), with the robots on their references, of one formation ``f`` ((K, N)
    fields) against R target profiles (``states``: (R, K) fields), or of R formations ((R, K, N))
    against one profile ((K,)): :func:`~enclose_env.references.reference_bearing` on chunks of :data:`BEARING_CHUNK`
    repetitions, the shared side broadcast over them rather than copied. Every operation is
    elementwise, so the values are those of one call on the stacked and tiled arrays, bit for bit."""
    rows_target = np.ndim(states.x) == 2
    R = np.shape(states.x)[0] if rows_target else np.shape(f.d)[0]
    K = np.shape(states.x)[-1]
    out = np.empty((R, K, np.shape(f.d)[-1]))
    for a in range(0, R, BEARING_CHUNK):
        part = slice(a, a + BEARING_CHUNK)
        if rows_target:
            st, fp = TargetState(*(np.asarray(x)[part] for x in states)), f
        else:
            st, fp = states, FormationState(*(np.asarray(x)[part] for x in f))
        out[part] = reference_bearing(st, fp, theta0)
    return out


def _tile_formation(f: FormationState, reps: int) -> FormationState:
    return FormationState(*(np.tile(np.asarray(x, float), (reps, 1)) for x in f))


def _scale(f: FormationState) -> np.ndarray:
    return np.max(f.d, axis=1)  # (T,) the farthest robot's distance: the formation's scale


# ---------------------------------------------------------------------- Fig. 9: noise
def noisy_motions(tm0: TargetMotion, sigma_index: int, sigma: float, reps: int | range, seed: int) -> list[TargetMotion]:
    """The repetitions' noisy profiles of one sigma (``reps``: a count or a range of repetition
    indices): repetition r is seeded by (seed, sigma_index, r) only (sigma = 0: the ideal profile)."""
    reps = range(reps) if isinstance(reps, int) else reps
    if sigma == 0:
        return [tm0] * len(reps)
    out = []
    for r in reps:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(sigma_index), int(r)]))
        out.append(tm0.with_noise(rng, sigma / 1e3, sigma / 1e4))
    return out


def noise_task(strategies: Sequence[str], sigma_index: int, sigma: float, reps: int | range, seed: int,
               fov_margin: float, cfg: EnvConfig | None = None,
               ideal: dict[str, np.ndarray | None] | None = None) -> list[dict[str, Any]]:
    """Repetitions ``reps`` (a count or a range) of one sigma of Fig. 9, every strategy, both rows
    (the noise is drawn once and shared by the strategies). ``ideal``: strategy -> its noise-free
    plan's formation arrays (6, K, N) or None when infeasible, as :func:`_ideal_formation` gives them
    (planned here when not given; :func:`noise_sweep` plans them once for every task). Returns CSV rows."""
    cfg = paper_config() if cfg is None else cfg
    reps = range(reps) if isinstance(reps, int) else reps
    tm0 = paper_ellipse(dt=cfg.dt, duration=cfg.duration)
    motions = noisy_motions(tm0, sigma_index, sigma, reps, seed)
    rows: list[dict[str, Any]] = []
    for strategy in strategies:
        if ideal is not None and strategy in ideal:
            f0 = None if ideal[strategy] is None else FormationState(*ideal[strategy])
        else:
            f0 = _ideal_formation(strategy, fov_margin, cfg)[2]
            f0 = None if f0 is None else FormationState(*f0)
        cell = _noise_cell(strategy, tm0, motions, sigma, cfg, fov_margin, f0)
        for row in cell:  # local index -> repetition index
            row["rep"] = reps[row["rep"]]
        rows.extend(cell)
    return rows


def _noise_cell(strategy, tm0, noisy_motions, sigma, cfg, fov_margin, f0):
    """One strategy's rows of one noise task; ``f0``: the noise-free plan's formation on the knots
    (None when infeasible, e.g. too large a planning margin: reported, the sweep goes on)."""
    reps = len(noisy_motions)
    t = tm0.t
    K, theta0 = t.size, cfg.angles
    beta = cfg.fov_half_angle
    scale_strategy = strategy in SCALE_STRATEGIES
    unit = "m" if scale_strategy else "deg"
    rows: list[dict[str, Any]] = []
    # row 1: plans from the noisy data, target on the ideal ellipse
    forms, feasible = [], []
    done: dict[int, Any] = {}  # sigma = 0 repeats one motion: plan it once
    for m in noisy_motions:
        if id(m) not in done:
            try:
                done[id(m)] = plan_from_data(strategy, m, cfg, fov_margin).formation(t)
            except InfeasiblePlanError:
                done[id(m)] = None
        if done[id(m)] is not None:
            forms.append(done[id(m)])
        feasible.append(done[id(m)] is not None)
    if forms:
        fs = FormationState(*(np.stack([np.broadcast_to(getattr(f, n), (K, theta0.size)) for f in forms])
                              for n in FormationState._fields))  # (R, K, N) fields
        margins = (beta - np.abs(_bearings(tm0.knots_state(), fs, theta0))).min(axis=(1, 2))
        change = None
        if f0 is not None and scale_strategy:
            change = (_scale(f0)[None] - fs.d.max(axis=2)).max(axis=1)
        elif f0 is not None:
            dth = np.abs(wrap_angle(fs.theta - f0.theta[None]))
            change = np.degrees(dth.max(axis=(1, 2)))
    j = 0
    for r in range(reps):
        row = {"strategy": strategy, "row": "noisy-plan", "sigma": sigma, "rep": r, "feasible": int(feasible[r]),
               "min_margin_deg": "", "change": "", "change_unit": unit}
        if feasible[r]:
            row["min_margin_deg"] = float(np.degrees(margins[j]))
            row["change"] = "" if change is None else float(change[j])
            j += 1
        rows.append(row)
    # row 2: ideal plan, target moving with the noise
    if f0 is None:
        rows.extend({"strategy": strategy, "row": "ideal-plan", "sigma": sigma, "rep": r, "feasible": 0,
                     "min_margin_deg": "", "change": "", "change_unit": unit} for r in range(reps))
        return rows
    bearing = _bearings(_rows_state([m.knots_state() for m in noisy_motions]), f0, theta0)
    margins2 = (beta - np.abs(bearing)).min(axis=(1, 2))
    for r in range(reps):
        rows.append({"strategy": strategy, "row": "ideal-plan", "sigma": sigma, "rep": r, "feasible": 1,
                     "min_margin_deg": float(np.degrees(margins2[r])), "change": 0.0, "change_unit": unit})
    return rows


#: repetitions of one sigma are split into this many tasks (load balance over the workers)
NOISE_CHUNKS = 4


def noise_task_count(sigmas: Sequence[float], reps: int, margin_grid_deg: Sequence[float] | None = None,
                     strategies: Sequence[str] = PAPER_STRATEGIES) -> int:
    """How many tasks (progress-bar steps) :func:`noise_sweep` runs, plus those of
    :func:`margin_search` when a margin grid is given."""
    n = sum(1 if float(s) == 0 else min(NOISE_CHUNKS, int(reps)) for s in sigmas)
    if margin_grid_deg:
        n += margin_task_count(strategies, sigmas, margin_grid_deg)
    return n


def margin_task_count(strategies: Sequence[str], sigmas: Sequence[float], grid_deg: Sequence[float]) -> int:
    """How many tasks (progress-bar steps) :func:`margin_search` runs: one plan per (strategy,
    margin), then one task per sigma."""
    return len(strategies) * len(grid_deg) + len(sigmas)

#: planning margins (deg) the margin search tries, for the ideal-plan row
MARGIN_GRID_DEG = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 16.0, 20.0)
MARGIN_FIELDS = ("strategy", "sigma", "fov_margin_deg", "feasible", "worst_margin_deg", "in_view")


def _ideal_formation(strategy: str, fov_margin: float, cfg: EnvConfig):
    """(strategy, margin, formation arrays (6, K, N) or None when infeasible) of the ideal plan."""
    tm0 = paper_ellipse(dt=cfg.dt, duration=cfg.duration)
    try:
        f = plan_from_data(strategy, tm0, cfg, fov_margin).formation(tm0.t)
    except InfeasiblePlanError:
        return strategy, fov_margin, None
    return strategy, fov_margin, np.stack([np.asarray(x, float) for x in f])


def margin_task(plans: list[tuple[str, float, np.ndarray | None]], sigma_index: int, sigma: float, reps: int,
                seed: int, cfg: EnvConfig) -> list[dict[str, Any]]:
    """The ideal-plan row of one sigma for every (strategy, margin) plan: worst margin over the
    repetitions (same noise draws as :func:`noise_task`)."""
    tm0 = paper_ellipse(dt=cfg.dt, duration=cfg.duration)
    motions = noisy_motions(tm0, sigma_index, sigma, reps, seed)
    st = _rows_state([m.knots_state() for m in motions])
    rows = []
    for strategy, margin, f in plans:
        row = {"strategy": strategy, "sigma": sigma, "fov_margin_deg": round(math.degrees(margin), 9),
               "feasible": int(f is not None), "worst_margin_deg": "", "in_view": ""}
        if f is not None:
            bearing = _bearings(st, FormationState(*f), cfg.angles)
            worst = (cfg.fov_half_angle - np.abs(bearing)).min(axis=(1, 2))
            row["worst_margin_deg"] = float(np.degrees(worst.min()))
            row["in_view"] = float(np.mean(np.degrees(worst) >= -IN_VIEW_TOL_DEG))
        rows.append(row)
    return rows


def margin_search(
    strategies: Sequence[str] = PAPER_STRATEGIES,
    sigmas: Sequence[float] = SIGMAS,
    reps: int = 100,
    seed: int = 0,
    grid_deg: Sequence[float] = MARGIN_GRID_DEG,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    cfg: EnvConfig | None = None,
) -> list[dict[str, Any]]:
    """Which planning margin keeps the target in view at each noise level: the ideal-plan row of
    Fig. 9 re-run with every margin of ``grid_deg`` (rows of :data:`MARGIN_FIELDS`)."""
    cfg = paper_config() if cfg is None else cfg
    _check_strategies(strategies)
    margins = [_check_margin(math.radians(m), cfg) for m in grid_deg]
    plans = _run_tasks(_ideal_formation, [(s, m, cfg) for s in strategies for m in margins], workers, progress)
    tasks = [(plans, k, float(sig), int(reps), int(seed), cfg) for k, sig in enumerate(sigmas)]
    res = _run_tasks(margin_task, tasks, workers, progress)
    return [r for task_rows in res for r in task_rows]


def required_margin_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: per sigma and strategy, the smallest searched margin (deg) with every
    repetition in view (and the worst margin it leaves), or why none did."""
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma"] for r in rows})
    grid = sorted({r["fov_margin_deg"] for r in rows})
    lines = ["| sigma | " + " | ".join(strategies) + " |", "| --- | " + " | ".join("---" for _ in strategies) + " |"]
    for sig in sigmas:
        cells = []
        for s in strategies:
            cand = sorted((r for r in rows if r["strategy"] == s and r["sigma"] == sig), key=lambda r: r["fov_margin_deg"])
            ok = [r for r in cand if r["feasible"] and r["in_view"] == 1.0]
            if ok:
                cells.append(f"{ok[0]['fov_margin_deg']:g} ({ok[0]['worst_margin_deg']:+.2f})")
            else:
                feas = [r for r in cand if r["feasible"]]
                top = max(r["fov_margin_deg"] for r in feas) if feas else None
                cells.append("none: infeasible" if top is None else f"> {top:g} (infeasible above)"
                             if top < grid[-1] else f"> {top:g}")
        lines.append(f"| {sig:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _run_tasks(fn: Callable, tasks: list[tuple], workers: int | None, progress: Callable[[int], None] | None):
    """Run ``fn(*task)`` for every task, in processes when workers > 1; results in task order."""
    n = len(tasks)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers = {workers!r} is outside the allowed range [1, inf)")
    results: list[Any] = [None] * n
    if workers == 1 or n == 1:
        for k, task in enumerate(tasks):
            results[k] = fn(*task)
            if progress:
                progress(1)
        return results
    # workers end when this process dies (kill -9 included): no orphans waiting on a dead queue
    with ProcessPoolExecutor(max_workers=min(workers, n), initializer=exit_with_parent,
                             initargs=(os.getpid(),)) as ex:
        futs = {ex.submit(fn, *task): k for k, task in enumerate(tasks)}
        for fut in as_completed(futs):
            results[futs[fut]] = fut.result()
            if progress:
                progress(1)
    return results


def noise_sweep(
    strategies: Sequence[str] = PAPER_STRATEGIES,
    sigmas: Sequence[float] = SIGMAS,
    reps: int = 100,
    seed: int = 0,
    fov_margin: float = 0.0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    cfg: EnvConfig | None = None,
) -> list[dict[str, Any]]:
    """Fig. 9: every (strategy, sigma, repetition, row); rows of :data:`NOISE_FIELDS`.

    One task per sigma (all strategies, so each noise draw is made once); the output order is fixed
    (strategy, sigma, row, rep)."""
    cfg = paper_config() if cfg is None else cfg
    fov_margin = _check_margin(fov_margin, cfg)
    if isinstance(reps, bool) or int(reps) != reps or reps < 1:
        raise ValueError(f"reps = {reps!r} is outside the allowed range [1, inf) (an integer)")
    for s in sigmas:
        if not (math.isfinite(float(s)) and float(s) >= 0):
            raise ValueError(f"sigma = {s!r} is outside the allowed range [0, inf)")
    _check_strategies(strategies)
    # the noise-free plans, once for every task (they do not depend on sigma)
    ideal = {s: f for s, _, f in (_ideal_formation(s, fov_margin, cfg) for s in strategies)}
    # chunks of repetitions (noise is seeded per repetition, so chunking changes nothing) balance
    # the load: sigma = 0 is cheap (one plan), every other sigma is split in NOISE_CHUNKS tasks
    tasks = []
    for k, sig in enumerate(sigmas):
        n_chunks = 1 if float(sig) == 0 else min(NOISE_CHUNKS, int(reps))
        bounds = np.linspace(0, int(reps), n_chunks + 1).round().astype(int)
        tasks += [(tuple(strategies), k, float(sig), range(int(a), int(b)), int(seed), fov_margin, cfg, ideal)
                  for a, b in itertools.pairwise(bounds)]
    res = _run_tasks(noise_task, tasks, workers, progress)
    rows = [r for task_rows in res for r in task_rows]
    order = {s: j for j, s in enumerate(strategies)}
    rows.sort(key=lambda r: (order[r["strategy"]], r["sigma"], ROWS.index(r["row"]), r["rep"]))
    return rows


def _check_strategies(strategies: Iterable[str]) -> None:
    from baselines.strategies import STRATEGIES

    for s in strategies:
        if s not in STRATEGIES:
            raise ValueError(f"strategy = {s!r} is not one of {list(STRATEGIES)}")


# ---------------------------------------------------------------------- Fig. 10: latency
DELAY_MODES = ("closed-loop", "open-loop")
_VEL_COLS = slice(7, 11)  # target_v, target_omega, target_vdot, target_omegadot in OBS_FIELDS


class DelayedVelocityPolicy:
    """Wraps a policy so that env b sees the target-velocity fields of its observations as they were
    ``lags[b]`` steps earlier (the first observation before that); everything else is current."""

    def __init__(self, policy: Any, lags: Sequence[int]) -> None:
        self.policy = policy
        self.lags = np.asarray(lags, dtype=np.int64)
        self._hist: list[np.ndarray] = []

    def reset(self, core: Any, env_mask: np.ndarray | None = None) -> None:
        if self.lags.shape != (core.B,):
            raise ValueError(f"lags must have {core.B} entries (one per env), got {self.lags.shape}")
        self._hist = []
        self._N = core.N
        self.policy.reset(core, env_mask)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.array(observation, dtype=np.float32).reshape(self.lags.size, self._N, -1)
        self._hist.append(obs[..., _VEL_COLS].copy())
        k = len(self._hist) - 1
        for b, lag in enumerate(self.lags):
            obs[b, :, _VEL_COLS] = self._hist[max(k - int(lag), 0)][b]
        return self.policy.predict(obs.reshape(-1, obs.shape[-1]), state, episode_start, deterministic)


def mixed_expert(core: Any, strategies: Sequence[str], fov_margin: float, **kwargs: Any) -> Any:
    """One expert for a core whose env b follows ``strategies[b]``: each distinct strategy is planned
    once (``plan_for_env`` on env 0: the envs share one target motion) and handed to the envs that
    follow it. The law is elementwise over the envs, so env b runs exactly as the expert of
    ``strategies[b]`` alone would; one batched call per step serves every strategy. ``kwargs`` go to
    :class:`~baselines.expert.ExpertPolicy` (``feedback``, ``delay_compensation``, ...)."""
    from baselines.expert import make_expert, plan_for_env

    strategies = list(strategies)
    if len(strategies) != core.B:
        raise ValueError(f"strategies must have {core.B} entries (one per env), got {len(strategies)}")
    if not core.shared_target:
        raise ValueError("mixed_expert needs envs that share one target motion")
    plans: dict[str, FormationPlan] = {}
    for s in dict.fromkeys(strategies):
        plans[s] = plan_for_env(core, 0, s, fov_margin)
    # the name only decides what is not plan-specific (no strategy here is "rigid")
    return make_expert(strategies[0], fov_margin=fov_margin, plan_factory=lambda _core, b: plans[strategies[b]],
                       **kwargs)


def delay_task(strategy: str | Sequence[str], taus: Sequence[float], fov_margin: float, cfg: EnvConfig | None = None,
               mode: str = "closed-loop") -> dict[str, Any] | list[dict[str, Any]]:
    """Fig. 10 for one strategy (a name: one result) or several (a sequence: one result each, in
    order), simulated in the env through :func:`enclose_env.rollout.rollout` on one batched core:
    env (s, b) runs strategy s with tau_b.

    The expert plans from the exact data and starts on its plan; its target-velocity inputs are
    delayed by tau (bearing, range and relative heading are current). ``mode`` "closed-loop" tracks
    with the Kanayama feedback, "open-loop" commands the feed-forward (v_ri, omega_ri) alone, as a
    kinematic simulation of eq. 12-13 would. Returns per tau the samples beta_ri(0) - beta_ri(tau)
    (deg, over every step and robot) and max |beta_ri(tau)| (deg)."""
    from enclose_env.core import EncloseCore
    from enclose_env.rollout import rollout

    from baselines.expert import start_on_plan

    if mode not in DELAY_MODES:
        raise ValueError(f"mode = {mode!r} is not one of {list(DELAY_MODES)}")
    single = isinstance(strategy, str)
    strategies = [strategy] if single else list(strategy)
    cfg = paper_config() if cfg is None else cfg
    taus = [float(x) for x in taus]
    lags = [round(tau / cfg.dt) for tau in taus]
    all_lags = lags if 0 in lags else [0] + lags  # tau = 0 is the reference run
    L = len(all_lags)
    core = EncloseCore(cfg, len(strategies) * L)
    expert = mixed_expert(core, [s for s in strategies for _ in all_lags], fov_margin, feedback=(mode == "closed-loop"))
    pol = DelayedVelocityPolicy(expert, all_lags * len(strategies))
    rec = rollout(core, pol, 0, start=lambda c, p: start_on_plan(c, p.policy))
    beta = rec["bearing"]  # (T + 1, B, N)
    out = []
    for j, s in enumerate(strategies):
        col = {lag: j * L + k for k, lag in enumerate(all_lags)}
        ref = beta[:, col[0]]
        diffs, maxabs, in_fov = [], [], []
        for lag in lags:
            b = beta[:, col[lag]]
            diffs.append(np.degrees(wrap_angle(ref - b)).ravel())
            maxabs.append(float(np.degrees(np.abs(b).max())))
            in_fov.append(float(np.mean(np.abs(b) <= cfg.fov_half_angle)))
        out.append({"strategy": s, "mode": mode, "taus": taus, "diffs": diffs, "max_abs_beta_deg": maxabs,
                    "time_in_fov": in_fov})
    return out[0] if single else out


def delay_task_count(strategies: Sequence[str], modes: Sequence[str] = DELAY_MODES) -> int:
    """How many tasks (progress steps) :func:`delay_sweep` runs: one batched core per mode."""
    return len(modes)


def delay_sweep(
    strategies: Sequence[str] = PAPER_STRATEGIES,
    taus: Sequence[float] = TAUS,
    fov_margin: float = 0.0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    cfg: EnvConfig | None = None,
    modes: Sequence[str] = DELAY_MODES,
) -> list[dict[str, Any]]:
    """Fig. 10 for every mode and strategy (see :func:`delay_task`), in that order."""
    cfg = paper_config() if cfg is None else cfg
    fov_margin = _check_margin(fov_margin, cfg)
    for tau in taus:
        if not (math.isfinite(float(tau)) and 0 <= float(tau) <= cfg.duration):
            raise ValueError(f"tau = {tau!r} s is outside the allowed range [0, {cfg.duration}]")
    _check_strategies(strategies)
    for m in modes:
        if m not in DELAY_MODES:
            raise ValueError(f"mode = {m!r} is not one of {list(DELAY_MODES)}")
    # one task per mode, every strategy and tau in one batched core (one expert call per step)
    tasks = [(tuple(strategies), tuple(taus), fov_margin, cfg, m) for m in modes]
    return [r for res in _run_tasks(delay_task, tasks, workers, progress) for r in res]


def delay_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Summary rows (:data:`DELAY_FIELDS`) of a delay sweep."""
    rows = []
    for res in results:
        for k, tau in enumerate(res["taus"]):
            d = res["diffs"][k]
            q = np.percentile(d, [0, 25, 50, 75, 100])
            rows.append(dict(zip(DELAY_FIELDS, (res["mode"], res["strategy"], tau, d.size, *map(float, q),
                                                res["max_abs_beta_deg"][k], res["time_in_fov"][k]))))
    return rows


# ---------------------------------------------------------------------- outputs
def write_csv(path: str | Path, rows: list[dict[str, Any]], fields: Sequence[str]) -> Path:
    """Write rows atomically (temporary file in the same folder, then os.replace)."""
    with atomic_path(path, suffix=".csv") as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(fields))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_text_atomic(path, text)


def noise_values(rows: list[dict[str, Any]], strategy: str, row: str, sigma: float, key: str) -> np.ndarray:
    """The feasible repetitions' ``key`` values of one (strategy, row, sigma) cell of the noise rows."""
    return np.array([r[key] for r in rows if r["strategy"] == strategy and r["row"] == row
                     and r["sigma"] == sigma and r["feasible"] and r[key] != ""], dtype=float)


def summarize_noise(rows: list[dict[str, Any]]) -> dict[tuple[str, str, float], dict[str, float]]:
    """Per (strategy, row, sigma): median and minimum of the min margin (deg), median change,
    fraction of repetitions that kept the target in view, feasible count."""
    out: dict[tuple[str, str, float], dict[str, float]] = {}
    keys = sorted({(r["strategy"], r["row"], r["sigma"]) for r in rows}, key=lambda k: (k[0], ROWS.index(k[1]), k[2]))
    for s, row, sig in keys:
        m = noise_values(rows, s, row, sig, "min_margin_deg")
        c = noise_values(rows, s, row, sig, "change")
        n = sum(1 for r in rows if r["strategy"] == s and r["row"] == row and r["sigma"] == sig)
        out[(s, row, sig)] = {
            "median_margin_deg": float(np.median(m)) if m.size else float("nan"),
            "worst_margin_deg": float(m.min()) if m.size else float("nan"),
            "median_change": float(np.median(c)) if c.size else float("nan"),
            "in_view": float(np.mean(m >= -IN_VIEW_TOL_DEG)) if m.size else 0.0,
            "feasible": float(m.size) / n,
        }
    return out


def margin_report(rows: list[dict[str, Any]], fov_margin_deg: float,
                  search_rows: list[dict[str, Any]] | None = None) -> str:
    """Markdown: for each row, strategy and sigma, the worst FOV margin over the repetitions at the
    planning margin used and whether every repetition kept the target in view; with ``search_rows``
    (:func:`margin_search`) also the smallest planning margin that keeps every repetition in view."""
    summ = summarize_noise(rows)
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma"] for r in rows})
    lines = [f"# Fig. 9 margin report (planning FOV margin {fov_margin_deg:g} deg)", ""]
    if search_rows:
        grid = ", ".join(f"{g:g}" for g in sorted({r["fov_margin_deg"] for r in search_rows}))
        lines += ["## Planning margin that keeps the target in view (ideal-plan row)", "",
                  (f"Smallest margin (deg) of the searched grid ({grid}) with every repetition in view, and "
                   "the worst beta - |beta_ri| (deg) it leaves; `>` when none of the grid did."), "",
                  required_margin_table(search_rows).rstrip("\n"), ""]
    lines.append("Worst min_t,i (beta - |beta_ri|) over the repetitions, deg, at the planning margin above; "
                 "`ok` = every repetition kept the target in view.")
    for row in ROWS:
        lines += ["", f"## {row}", "", "| sigma | " + " | ".join(strategies) + " |",
                  "| --- | " + " | ".join("---" for _ in strategies) + " |"]
        for sig in sigmas:
            cells = []
            for s in strategies:
                d = summ.get((s, row, sig))
                if d is None or not math.isfinite(d["worst_margin_deg"]):
                    cells.append("infeasible")
                    continue
                ok = "ok" if d["in_view"] == 1.0 else f"{100 * d['in_view']:.0f}% in view"
                cells.append(f"{d['worst_margin_deg']:+.3f} ({ok})")
            lines.append(f"| {sig:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
