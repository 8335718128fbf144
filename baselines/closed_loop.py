"""Closed-loop studies of the experts in the env, beyond the paper: measurement latency on positions and
velocities (``enclose robustness latency``).

Latency. The env's ``latency_steps`` delays every measurement (the target's bearing, range and relative
heading, and its velocities) by L steps; the robot's own commands are current. For each strategy and
latency tau = L dt, one 200 s episode of the paper's scenario (ellipse, N = 5, beta = 30 deg, d_0 = 5
m, dt = 0.1 s), the expert planned from the exact data with its default margin and started on its
plan, with and without its delay compensation (:mod:`baselines.prediction`). Reported per run: the time
in FOV (mean over the robots and the worst robot), the time with every robot in view, the largest
|beta_ri| and the largest distance of a robot from its reference slot.

Each (compensation, latency) is one task: one batched core whose env b runs strategy b (the experts'
law is elementwise over the envs, so env b is the run of strategy b alone), seeded only by the
scenario (no noise); results do not depend on the number of worker processes, and progress is
reported from the parent process as tasks complete.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from enclose_env.config import EnvConfig

from baselines.robustness import _check_strategies, _run_tasks, paper_config

#: latencies tau (s) of ``enclose robustness latency`` (0-3 s)
LATENCIES_S = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
#: the two arms of the study
COMPENSATION = ("off", "on")
LATENCY_FIELDS = ("strategy", "compensation", "latency_s", "latency_steps", "time_in_fov", "worst_robot_time_in_fov",
                  "all_in_fov", "max_abs_bearing_deg", "max_slot_distance_m")


def _default_strategies() -> tuple[str, ...]:
    from baselines.strategies import STRATEGIES

    return tuple(STRATEGIES)


def latency_task(strategy: str | Sequence[str], latency_s: float, compensation: str, cfg: EnvConfig | None = None,
                 fov_margin: float | None = None) -> dict[str, Any] | list[dict[str, Any]]:
    """Closed-loop episodes with measurement latency ``latency_s`` (rounded to whole steps): one
    strategy (a name: one row) or several (a sequence: one row each, in order), all in one batched
    core (env b follows strategy b, :func:`baselines.robustness.mixed_expert`)."""
    from enclose_env.core import EncloseCore
    from enclose_env.rollout import rollout

    from baselines.expert import DEFAULT_FOV_MARGIN, start_on_plan
    from baselines.robustness import mixed_expert

    single = isinstance(strategy, str)
    strategies = [strategy] if single else list(strategy)
    cfg = paper_config() if cfg is None else cfg
    steps = round(float(latency_s) / cfg.dt)
    core = EncloseCore(cfg.replace(latency_steps=steps), len(strategies))
    pol = mixed_expert(core, strategies, DEFAULT_FOV_MARGIN if fov_margin is None else fov_margin,
                       delay_compensation=(compensation == "on"))
    rec = rollout(core, pol, 0, start=start_on_plan)
    rows = []
    for b, s in enumerate(strategies):
        in_fov = rec["in_fov"][:, b]  # (T + 1, N)
        per_robot = in_fov.mean(axis=0)
        rows.append({
            "strategy": s, "compensation": compensation, "latency_s": float(latency_s), "latency_steps": steps,
            "time_in_fov": float(per_robot.mean()), "worst_robot_time_in_fov": float(per_robot.min()),
            "all_in_fov": float(in_fov.all(axis=1).mean()),
            "max_abs_bearing_deg": float(np.degrees(np.abs(rec["bearing"][:, b]).max())),
            "max_slot_distance_m": float(rec["slot_distance"][:, b].max()),
        })
    return rows[0] if single else rows


def latency_task_count(strategies: Sequence[str], latencies: Sequence[float], compensation: Sequence[str]) -> int:
    """How many tasks (progress steps) :func:`latency_sweep` runs: one batched core per (compensation,
    latency), every strategy in it."""
    return len(latencies) * len(compensation)


def latency_sweep(strategies: Sequence[str] | None = None, latencies: Sequence[float] = LATENCIES_S,
                  compensation: Sequence[str] = COMPENSATION, workers: int | None = None,
                  progress: Callable[[int], None] | None = None, cfg: EnvConfig | None = None
                  ) -> list[dict[str, Any]]:
    """Every (compensation, strategy, latency) run, rows of :data:`LATENCY_FIELDS` in that order."""
    cfg = paper_config() if cfg is None else cfg
    strategies = _default_strategies() if strategies is None else tuple(strategies)
    _check_strategies(strategies)
    for tau in latencies:
        if not (math.isfinite(float(tau)) and 0 <= float(tau) <= cfg.duration):
            raise ValueError(f"latency = {tau!r} s is outside the allowed range [0, {cfg.duration}]")
    for c in compensation:
        if c not in COMPENSATION:
            raise ValueError(f"compensation = {c!r} is not one of {list(COMPENSATION)}")
    tasks = [(strategies, float(tau), c, cfg) for c in compensation for tau in latencies]
    res = _run_tasks(latency_task, tasks, workers, progress)
    by_key = {(r["compensation"], r["strategy"], r["latency_s"]): r for rows in res for r in rows}
    return [by_key[(c, s, float(tau))] for c in compensation for s in strategies for tau in latencies]


def latency_table(rows: list[dict[str, Any]], key: str = "time_in_fov") -> str:
    """Markdown: time in FOV (%, mean over robots / worst robot) per strategy and latency, one table
    per compensation arm."""
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    lats = sorted({r["latency_s"] for r in rows})
    lines = []
    for c in dict.fromkeys(r["compensation"] for r in rows):
        lines += [f"Delay compensation {c}: time in FOV, % (mean over robots / worst robot)", "",
                  "| latency (s) | " + " | ".join(strategies) + " |",
                  "| --- | " + " | ".join("---" for _ in strategies) + " |"]
        for tau in lats:
            cells = []
            for s in strategies:
                r = next((r for r in rows if r["compensation"] == c and r["strategy"] == s and r["latency_s"] == tau), None)
                cells.append("-" if r is None else f"{100 * r[key]:.2f} / {100 * r['worst_robot_time_in_fov']:.1f}")
            lines.append(f"| {tau:g} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------- noise: the planning margin
#: bearing noise levels (deg) of the closed-loop margin table
NOISE_SIGMAS_DEG = (0.5, 1.0, 2.0, 5.0)
#: planning margins tried, as multiples k of the equivalent noise sigma (margin = 0.25 deg + k sigma)
MARGIN_MULTIPLES = (0.0, 0.5, 1.0, 1.5, 2.0)
#: seeded noise draws per cell (one batched core)
NOISE_SEEDS = 8
NOISE_MARGIN_FIELDS = ("strategy", "sigma_deg", "k", "fov_margin_deg", "feasible", "time_in_fov",
                       "worst_robot_time_in_fov", "min_fov_margin_deg", "scale_change_m", "angle_change_deg")


def noise_margin_task(strategy: str, cfg: EnvConfig, k: float, seeds: int = NOISE_SEEDS) -> dict[str, Any]:
    """Closed loop of ``strategy`` under the noise of ``cfg``, planned with the margin
    0.25 deg + k sigma_eq (:func:`baselines.expert.auto_fov_margin` with multiple k): time in FOV
    over ``seeds`` noise draws (seeds 0..seeds-1, one batched core)."""
    from enclose_env.core import EncloseCore

    from baselines.constraints import InfeasiblePlanError
    from enclose_env.rollout import rollout

    from baselines.expert import auto_fov_margin, make_expert, start_on_plan

    margin = auto_fov_margin(cfg, k=k)
    row = {"strategy": strategy, "sigma_deg": round(math.degrees(cfg.bearing_noise_std), 9), "k": float(k),
           "fov_margin_deg": math.degrees(margin), "feasible": 0, "time_in_fov": "",
           "worst_robot_time_in_fov": "", "min_fov_margin_deg": "", "scale_change_m": "", "angle_change_deg": ""}
    core = EncloseCore(cfg, int(seeds))
    pol = make_expert(strategy, fov_margin=margin)
    try:
        rec = rollout(core, pol, 0, start=start_on_plan)
    except InfeasiblePlanError:
        return row
    per_robot = rec["in_fov"].mean(axis=0)  # (B, N)
    row.update(feasible=1, time_in_fov=float(per_robot.mean()), worst_robot_time_in_fov=float(per_robot.min()),
               min_fov_margin_deg=float(np.degrees(rec["fov_margin"].min())))
    row.update(zip(("scale_change_m", "angle_change_deg"), margin_price(core, pol.plans[0], strategy)))
    return row


def margin_price(core: Any, plan: Any, strategy: str) -> tuple[float, float]:
    """What a plan pays for its margin against the same strategy's plan with the default margin, on
    the control grid: the largest shrink of a robot's distance max_{t,i} (d_i(t; default) - d_i(t))
    (m) and the largest angle change max_{t,i} |theta_i(t) - theta_i(t; default)| (deg)."""
    from enclose_env.geometry import wrap_angle

    from baselines.expert import plan_for_env

    t = np.arange(core.horizon + 1) * core.dt
    ref = plan_for_env(core, 0, strategy).formation(t)
    got = plan.formation(t)
    d0, d1 = np.broadcast_arrays(np.asarray(ref.d, float), np.asarray(got.d, float))
    th0, th1 = np.broadcast_arrays(np.asarray(ref.theta, float), np.asarray(got.theta, float))
    return float(np.max(d0 - d1)), float(np.degrees(np.max(np.abs(wrap_angle(th1 - th0)))))


def noise_margin_sweep(strategies: Sequence[str] | None = None, sigmas_deg: Sequence[float] = NOISE_SIGMAS_DEG,
                       multiples: Sequence[float] = MARGIN_MULTIPLES, seeds: int = NOISE_SEEDS,
                       workers: int | None = None, progress: Callable[[int], None] | None = None,
                       cfg: EnvConfig | None = None) -> list[dict[str, Any]]:
    """The table behind ``--fov-margin auto``: every (strategy, bearing noise, margin multiple) run
    closed loop on the paper scenario; rows of :data:`NOISE_MARGIN_FIELDS`."""
    cfg = paper_config() if cfg is None else cfg
    strategies = _default_strategies() if strategies is None else tuple(strategies)
    _check_strategies(strategies)
    if isinstance(seeds, bool) or int(seeds) != seeds or seeds < 1:
        raise ValueError(f"seeds = {seeds!r} is outside the allowed range [1, inf) (an integer)")
    for k in multiples:
        if not (math.isfinite(float(k)) and float(k) >= 0):
            raise ValueError(f"k = {k!r} is outside the allowed range [0, inf)")
    cfgs = [cfg.replace(bearing_noise_std=math.radians(float(s))) for s in sigmas_deg]
    tasks = [(s, c, float(k), int(seeds)) for s in strategies for c in cfgs for k in multiples]
    return _run_tasks(noise_margin_task, tasks, workers, progress)


def noise_margin_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per strategy and bearing noise, the smallest multiple k whose margin keeps the
    strategy >= 99.9 % time in FOV (mean over robots and draws), with that time; ``-`` when none of
    the table's k does (the best time then, or why)."""
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma_deg"] for r in rows})
    ks = sorted({r["k"] for r in rows})
    lines = ["Smallest k (of " + ", ".join(f"{k:g}" for k in ks) + ") with >= 99.9 % time in FOV, and that "
             "time (%); the last column is k = 0, the default 0.25 deg margin", "",
             "| strategy | " + " | ".join(f"sigma = {s:g} deg" for s in sigmas) + " | at k = 0 |",
             "| --- | " + " | ".join("---" for _ in sigmas) + " | --- |"]
    for st in strategies:
        cells, base = [], []
        for sig in sigmas:
            cell = sorted((r for r in rows if r["strategy"] == st and r["sigma_deg"] == sig), key=lambda r: r["k"])
            ok = [r for r in cell if r["feasible"] and r["time_in_fov"] >= 0.999]
            if ok:
                cells.append(f"{ok[0]['k']:g} ({100 * ok[0]['time_in_fov']:.3f})")
            else:
                feas = [r for r in cell if r["feasible"]]
                best = max(feas, key=lambda r: r["time_in_fov"]) if feas else None
                cells.append("- (infeasible)" if best is None else
                             f"- (best {100 * best['time_in_fov']:.3f} at k = {best['k']:g}"
                             + (", infeasible above)" if len(feas) < len(cell) else ")"))
            zero = next((r for r in cell if r["k"] == 0 and r["feasible"]), None)
            base.append("-" if zero is None else f"{100 * zero['time_in_fov']:.2f}")
        lines.append(f"| {st} | " + " | ".join(cells) + " | " + ", ".join(base) + " |")
    return "\n".join(lines) + "\n"


def noise_price_table(rows: list[dict[str, Any]], k: Callable[[str], float]) -> str:
    """Markdown: per strategy and bearing noise, at the multiple ``k(strategy)``: the margin, the time
    in FOV and the price against the default-margin plan (largest distance shrink, largest angle
    change)."""
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma_deg"] for r in rows})
    lines = ["At the rule's k (`--fov-margin auto`): time in FOV, % (mean / worst robot) and the price against "
             "the plan with the default 0.25 deg margin (largest shrink of a robot's distance, m; largest angle "
             "change, deg)", "",
             "| strategy | k | sigma (deg) | margin (deg) | time in FOV (%) | shrink (m) | angle change (deg) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for s in strategies:
        for sig in sigmas:
            ks = k(s)
            r = next((r for r in rows if r["strategy"] == s and r["sigma_deg"] == sig and r["k"] == ks), None)
            if r is None:
                continue
            if not r["feasible"]:
                lines.append(f"| {s} | {ks:g} | {sig:g} | {r['fov_margin_deg']:.2f} | infeasible | - | - |")
                continue
            lines.append(f"| {s} | {ks:g} | {sig:g} | {r['fov_margin_deg']:.2f} | {100 * r['time_in_fov']:.3f} / "
                         f"{100 * r['worst_robot_time_in_fov']:.2f} | {r['scale_change_m']:.3f} | "
                         f"{r['angle_change_deg']:.2f} |")
    return "\n".join(lines) + "\n"


def run_noise_margin(outdir: Any, *, strategies: Sequence[str] | None = None,
                     sigmas_deg: Sequence[float] = NOISE_SIGMAS_DEG, multiples: Sequence[float] = MARGIN_MULTIPLES,
                     seeds: int = NOISE_SEEDS, workers: int | None = None,
                     progress: Callable[[int], None] | None = None) -> tuple[Any, Any]:
    """The closed-loop margin table end to end: ``noise_margin.csv`` and ``noise_margin.md`` in
    ``outdir`` (the table, the smallest k per noise level, the price at the rule's k)."""
    from pathlib import Path

    from baselines.expert import auto_margin_k
    from baselines.robustness import write_csv, write_text

    rows = noise_margin_sweep(strategies, sigmas_deg, multiples, seeds, workers, progress)
    text = ("# Closed loop under bearing noise: which planning margin keeps the target in view\n\n"
            f"Paper scenario, 200 s, {seeds} seeded noise draws per cell; the bearing noise is on the "
            "bearing and on the relative heading; margin = 0.25 deg + k sigma.\n\n"
            + noise_margin_table(rows) + "\n" + noise_price_table(rows, auto_margin_k))
    out = Path(outdir)
    return write_csv(out / "noise_margin.csv", rows, NOISE_MARGIN_FIELDS), write_text(out / "noise_margin.md", text)
