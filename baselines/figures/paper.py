"""The paper's Fig. 3 (the rigid formation, from an env rollout) and ``reproduce_all``: every paper
figure the project can make (Fig. 3-10) into one folder with an ``index.md``."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout

from baselines import robustness as R
from baselines.policies import rigid_formation_policy
from baselines.figures.planner import draw_planner_figures, motion_panel
from baselines.figures.robustness import DELAY_MARGIN_DEG, run_delay, run_noise


def _all_strategies() -> tuple[str, ...]:
    from baselines.strategies import STRATEGIES

    return tuple(STRATEGIES)


def draw_fig3(outdir: str | Path) -> Path:
    """Fig. 3: the rigid formation (d_0 = 5 m, no FOV handling) on the paper's ellipse, from an env
    rollout of the rigid feed-forward policy: motion; kappa_0 and beta_ti; velocities of robots and
    target."""
    cfg = R.paper_config()
    core = EncloseCore(cfg, 1)
    rec = rollout(core, rigid_formation_policy(), 0)
    t = np.arange(rec["bearing"].shape[0]) * cfg.dt
    robots, target = rec["poses"][:, 0], rec["target"][:, 0]  # (T + 1, N, 3), (T + 1, 7)
    vel = rec["actions"][:, 0] * core.speed_scale  # (T, N, 2)
    beta_deg = math.degrees(cfg.fov_half_angle)
    d0 = float(np.max(core.radii))
    frac = rec["in_fov"][:, 0].mean(axis=0)
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 8.2)
        gs = fig.add_gridspec(3, 2, height_ratios=(1.5, 1, 1))
        motion_panel(fig.add_subplot(gs[0, :]), target[:, :2], robots[:, :, :2],
                     rf"motion (rigid pentagon, $d_0$ = {d0:g} m, no FOV constraint)", snapshot_every=250)
        a = fig.add_subplot(gs[1, 0])
        a.plot(t, np.full_like(t, 1.0 / d0), color=ps.TARGET_COLOR, lw=1.3)
        a.set_ylim(0, 2.0 / d0)
        a.set_ylabel(r"$\kappa_0 = 1/d_0$ (m$^{-1}$)")
        a.set_xlabel(ps.label("t"))
        a = fig.add_subplot(gs[1, 1])
        for i in range(cfg.n_robots):
            a.plot(t, np.degrees(rec["bearing"][:, 0, i]), color=ps.robot_color(i + 1), lw=0.9)
        for sgn in (-1, 1):
            a.axhline(sgn * beta_deg, color=ps.LIMIT_COLOR, ls="--", lw=0.8)
        a.set_ylabel(ps.label("bearing"))
        a.set_xlabel(ps.label("t"))
        av, aw = fig.add_subplot(gs[2, 0]), fig.add_subplot(gs[2, 1])
        for i in range(cfg.n_robots):
            av.plot(t[:-1], vel[:, i, 0], color=ps.robot_color(i + 1), lw=0.8)
            aw.plot(t[:-1], np.degrees(vel[:, i, 1]), color=ps.robot_color(i + 1), lw=0.8)
        av.plot(t, target[:, 3], color=ps.TARGET_COLOR, lw=1.8)
        aw.plot(t, np.degrees(target[:, 4]), color=ps.TARGET_COLOR, lw=1.8)
        av.set_ylabel(r"$v_{ri}$, $v_t$ (m/s)")
        aw.set_ylabel(r"$\omega_{ri}$, $\omega_t$ (deg/s)")
        for x in (av, aw):
            x.set_xlabel(ps.label("t"))
        from matplotlib.lines import Line2D

        handles, labels = ps.robot_handles(cfg.n_robots)
        labels = [f"{lab} ({100 * f:.0f}% in FOV)" for lab, f in zip(labels, frac, strict=False)] + labels[cfg.n_robots:]
        handles.append(Line2D([], [], color=ps.LIMIT_COLOR, ls="--", lw=0.8))
        labels.append(r"$\pm\beta$ = " f"{beta_deg:g}" r"$^\circ$")
        fig.legend(handles, labels, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(r"Fig. 3: enclosing the ellipse with a rigid pentagon, $\beta$ = " f"{beta_deg:g}" r"$^\circ$")
        return ps.save_figure(fig, Path(outdir) / "fig3_rigid.png")


#: per figure file: (figure, what the paper's figure shows, what ours shows), for index.md
CAPTIONS: dict[str, tuple[str, str, str]] = {
    "latency.png": (
        "Latency",
        "Not in the paper (Section IV-E delays only the velocity estimates, Fig. 10).",
        "Every measurement (bearing, range, relative heading and the target's velocities) arrives tau "
        "seconds late; each strategy's expert runs the 200 s closed loop from its plan, (a) tracking the "
        "stale measurement as if it were current, (b) with its delay compensation (the measurement "
        "moved to the present through the robot's own commands and the target's extrapolated motion). "
        "Solid: time in FOV averaged over the robots; dashed: the worst robot.",
    ),
    "fig3_rigid.png": (
        "Fig. 3",
        "Five robots in a rigid regular pentagon (d_0 = 5 m, no FOV handling) enclose a target on an "
        "ellipse: motion; kappa_0 = 1/d_0 and the target's image angle beta_ti per camera; velocities "
        "(v_ri, omega_ri) and the target's (thicker). The target leaves some cameras' FOV (beta = 30 deg) "
        "around t = 50 s and t = 150 s.",
        "The same scenario simulated in the env (rigid feed-forward policy, seed 0): robot paths with the "
        "pentagon drawn every 25 s, kappa_0, beta_ti with the +-beta limits, and the velocities of robots "
        "and target (thick black). The key gives each robot's time in FOV; the robots whose beta_ti "
        "crosses +-beta near the curvature peaks lose the target there, as in the paper.",
    ),
    "fig4_fov_time_vs_d0.png": (
        "Fig. 4",
        "Percentage of time each robot of the rigid formation keeps the target in its FOV against the "
        "formation scale d_0 in (0, 80] m: 100 % for small d_0, falling with d_0 at a rate that depends "
        "on the robot's place theta_i; the robot at -108 deg keeps 100 %, the one at 36 deg reaches 0 % first.",
        "The same sweep (d_0 from 0.5 to 80 m, robots exactly on their references), one curve per robot "
        "in the shared colours with its theta_0i in the key (our robot 1 sits at -108 deg).",
    ),
    "fig5_kappa.png": (
        "Fig. 5",
        "Inverse scale kappa = 1/d: the varying FOV limit kappa_wc (18) (dashed), the prescribed "
        "kappa_0 = 0.2 1/m (d_0 = 5 m, dashed) that violates it around t = 50 s and 150 s, and the "
        "constant kappa_L = 0.31 1/m (d_c = 3.2 m, solid, eq. 22) that never does.",
        "kappa_wc (eq. 21) for the pentagon (dashed) and for the worst-case angles of eq. 23 (thick, light): "
        "the pentagon's is cos 6 deg = 0.995 times the worst case here, so the two nearly coincide and are "
        "drawn in different styles; kappa_L from eq. 22 and kappa_0; the shaded intervals are where kappa_0 < kappa_wc, "
        "i.e. where d_0 = 5 m violates the FOV constraint. The key sits outside the axes.",
    ),
    "fig6_theta_bounds.png": (
        "Fig. 6",
        "Case 4 FOV constraints on the formation angles: per robot (one colour each) the upper bound "
        "(dashed), the lower bound (dotted) and the constant theta_0i used (solid); some robots leave "
        "their interval around t = 50 s and 150 s.",
        "The same bounds (eq. 27-28, d_0 = 5 m) and theta_0i in the shared robot colours, with a key per "
        "robot and per line style; a solid line outside its own dotted-dashed pair marks a violation.",
    ),
    "fig7_scale_strategies.png": (
        "Fig. 7",
        "The constant-scale strategy (IV-A, kappa_L = 0.31 1/m, d_c = 3.2 m; left and second row) and the "
        "variable-scale strategy (IV-B, kappa_r of eq. 34; right and third row): motion, kappa with the "
        "FOV limit kappa_wc (dashed), beta_ti, v_ri and omega_ri with the target's velocities (thicker).",
        "The same two plans from our planner, same layout: kappa of the plan (solid black) above "
        "kappa_wc (dashed); every beta_ti stays within +-30 deg and touches the limit at the curvature "
        "peaks, where the strategies are tight by design.",
    ),
    "fig8_angle_strategies.png": (
        "Fig. 8",
        "The constant-angles strategy (IV-C, theta_ci = (-108, -36, 57.36, 102.29, 167.14) deg; left and "
        "second row) and the variable-angles strategy (IV-D; right and third row): motion; theta_ci or "
        "theta_ri inside the Case 4 bounds (dotted lower, dashed upper); beta_ti; v_ri; omega_ri.",
        "The same two plans from our planner, same layout, with the robot colour key (each robot's "
        "angle and its bounds in its colour) and every beta_ti within +-30 deg.",
    ),
    "fig9_noise.png": (
        "Fig. 9",
        "Noise on the target's velocities, 100 repetitions per sigma: (a), (c) the minimum of "
        "beta - |beta_ri| when the strategies plan from noisy data (positive: FOV kept); (b), (d) the "
        "largest reduction of d_c or change of theta_ci against the noise-free plan; (e), (f) the minimum "
        "margin when the plan ignores the noise (negative: the target leaves the FOV).",
        "The same panels and letters, scale strategies left, angle strategies right, one box colour per "
        "strategy: boxes are quartiles, whiskers the 1st-99th percentiles, crosses the extremes of the "
        "repetitions (the number of repetitions and the sigmas are those of the mode above).",
    ),
    "fig10_delay.png": (
        "Fig. 10",
        "Latency tau = 0..10 s of the velocity estimates, one panel (a)-(d) per strategy: box plots of "
        "beta_ri(0) - beta_ri(tau) over the 200 s run and, dotted line, the maximum |beta_ri| per tau; "
        "for tau > 0 the target leaves the 30 deg FOV at some instants.",
        "The same per strategy (a)-(d), in two modes: closed loop with the experts' tracking feedback "
        "(top) and feed-forward only (bottom, the paper's kinematic setting). One y scale per row, named in "
        "its label: a row where some strategy loses the target (differences beyond 3 beta, up to +-180 deg; "
        "open loop always, closed loop for the scale strategies at large tau) uses a symmetric log axis, "
        "linear within +-5 deg, for every panel; whiskers are the 1st-99th percentiles and crosses the "
        "extremes over every (t, i) sample.",
    ),
    "scenario_corridor.png": (
        "Corridor",
        "Not among the paper's figures: its accompanying video shows the team passing a narrow corridor.",
        "The corridor scene (enclose_env.scenarios: the line target through walls narrowing from 18 m to "
        "8 m) with the variable-scale expert planned around the walls (d(t) <= d_max(t), one more bound "
        "in eq. 36), seed 0: (a) the motion with the pentagon every 20 s; (b) d_i(t) (all five "
        "coincide), the plan and the walls' bound d_max(t); (c) each camera's bearing recomputed from "
        "the poses, inside +-beta; (d) each robot's distance to the nearest wall from the poses (robots 1 "
        "and 4 coincide, as do 2 and 3), above the safety radius; shaded, the steps on which the rigid "
        "formation collides with the walls.",
    ),
}


def index_markdown(entries: list[tuple[str, str, str]], timings: dict[str, float], quick: bool,
                   missing: list[str]) -> str:
    """index.md: the file table, then one caption per figure (the paper's figure and ours)."""
    lines = ["# Paper figures reproduced by `enclose reproduce`", "",
             f"Mode: {'quick (5 repetitions, sigma and tau in {0, 5, 10})' if quick else 'full (100 repetitions, sigma and tau in 0..10)'}.",
             "", "| figure | file | note |", "| --- | --- | --- |"]
    for fig, name, note in entries:
        link = f"[{name}]({name})" if name else "-"
        lines.append(f"| {fig} | {link} | {note} |")
    lines += ["", "## Captions"]
    for _, name, _ in entries:
        if name in CAPTIONS:
            fig, paper, ours = CAPTIONS[name]
            lines += ["", f"### {fig}: `{name}`", "", f"![{fig}]({name})", "", f"**Paper.** {paper}", "",
                      f"**Here.** {ours}"]
    lines += ["", "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items())]
    if missing:
        lines += ["", f"Strategies not available in this build (left out of Fig. 9-10): {', '.join(missing)}"]
    return "\n".join(lines) + "\n"


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``fn()``, its wall time and this process's CPU time (s)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def draw_single_runs(outdir: str | Path) -> tuple[list[tuple[str, str, str]], dict[str, float], dict[str, float]]:
    """The figures drawn from single runs and plans: Fig. 3, Fig. 4-8 and the corridor. Returns
    (index entries, wall times, CPU times of this process), keyed fig3, fig4_8, corridor."""
    from baselines.figures.scenarios import draw_corridor

    out = Path(outdir)
    entries: list[tuple[str, str, str]] = []
    wall: dict[str, float] = {}
    cpu: dict[str, float] = {}
    p, wall["fig3"], cpu["fig3"] = _timed(lambda: draw_fig3(out))
    entries.append(("Fig. 3", p.name, "rigid formation, env rollout"))
    ps_, wall["fig4_8"], cpu["fig4_8"] = _timed(lambda: draw_planner_figures(out, progress=False))
    entries += [(CAPTIONS[Path(x).name][0], Path(x).name, "planner (Section IV)") for x in ps_]
    p, wall["corridor"], cpu["corridor"] = _timed(lambda: draw_corridor(out))
    entries.append(("Corridor", p.name, "beyond the paper: variable-scale through a corridor"))
    return entries, wall, cpu


def _children_cpu() -> float:
    """CPU time (s) of this process's finished and collected children (the pools' workers)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


#: the stages of :func:`reproduce_all`, in the order their results are reported
STAGES = ("fig3", "fig4_8", "fig9", "fig10", "latency", "corridor")
_STAGE_NAMES = {"fig3": "Fig. 3", "fig4_8": "Fig. 4-8", "fig9": "Fig. 9", "fig10": "Fig. 10", "latency": "latency",
                "corridor": "corridor"}


def reproduce_all(outdir: str | Path, *, quick: bool = False, workers: int | None = None,
                  progress: Callable[[str], None] | None = None, inner_bars: bool = False) -> dict[str, Any]:
    """Every paper figure the project can make (Fig. 3-10) into ``outdir`` plus ``index.md``.

    ``quick`` uses 5 repetitions per sigma for Fig. 9 (instead of 100) and sigma, tau in {0, 5, 10};
    the latency study then runs two strategies at 2 s only.
    ``workers`` (default: every core) processes run the sweeps' tasks (Fig. 9, Fig. 10, latency);
    with more than one, the figures drawn from single runs (Fig. 3, 4-8, corridor) are made in one
    more process meanwhile. Results do not depend on it.
    ``progress(name)`` is called after each stage (:data:`STAGES`); ``inner_bars`` reports progress
    inside each sweep (:func:`enclose_env.util.progress.progress_bar`: a bar on a terminal, plain
    lines elsewhere).

    Returns ``entries`` (figure, file, note), ``timings`` (wall time per stage, s), ``cpu_times``
    (CPU time per stage, s, its worker processes included) and ``index`` (the path of index.md)."""
    from concurrent.futures import ProcessPoolExecutor

    from enclose_env.util.progress import progress_bar

    from baselines.closed_loop import COMPENSATION, LATENCIES_S, latency_task_count
    from baselines.figures.latency import run_latency
    from baselines.processes import exit_with_parent

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    step = progress or (lambda name: None)
    n_workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if n_workers < 1:
        raise ValueError(f"workers = {workers!r} is outside the allowed range [1, inf)")

    def bar(total: int, desc: str):
        return progress_bar(total, desc, "task", enabled=inner_bars, prefix="reproduce")

    def sweep(name: str, fn: Callable[[Callable[[int], None] | None], Any], total: int, desc: str) -> Any:
        c0 = _children_cpu()
        with bar(total, desc) as b:
            res, timings[name], own = _timed(lambda: fn(b.update))
        cpu[name] = own + _children_cpu() - c0
        step(_STAGE_NAMES[name])
        return res

    side = None
    if n_workers > 1:  # Fig. 3, 4-8 and the corridor in a process of their own, during the sweeps
        side = ProcessPoolExecutor(max_workers=1, initializer=exit_with_parent, initargs=(os.getpid(),))
        single = side.submit(draw_single_runs, out)
    try:
        strategies = R.PAPER_STRATEGIES
        sigmas = (0, 5, 10) if quick else R.SIGMAS
        taus = (0.0, 5.0, 10.0) if quick else R.TAUS
        n_reps = 5 if quick else 100
        grid = (0.0, 1.0, 2.0) if quick else R.MARGIN_GRID_DEG
        noise_out = sweep("fig9", lambda upd: run_noise(out, reps=n_reps, workers=n_workers, strategies=strategies,
                                                        sigmas=sigmas, progress=upd, margin_grid_deg=grid),
                          R.noise_task_count(sigmas, n_reps, grid, strategies), "Fig. 9 noise")
        csv_path, png = sweep("fig10", lambda upd: run_delay(out, fov_margin_deg=DELAY_MARGIN_DEG, workers=n_workers,
                                                             strategies=strategies, taus=taus, progress=upd,
                                                             modes=R.DELAY_MODES),
                              R.delay_task_count(strategies, R.DELAY_MODES), "Fig. 10 delay")
        # beyond the paper: latency on positions and velocities, with and without delay compensation
        lat_strategies = ("constant-scale", "constant-angles") if quick else None
        lats = (2.0,) if quick else LATENCIES_S
        lat_out = sweep("latency", lambda upd: run_latency(out, strategies=lat_strategies, latencies=lats,
                                                           workers=n_workers, progress=upd),
                        latency_task_count(lat_strategies or _all_strategies(), lats, COMPENSATION), "latency")
        if side is None:
            single_entries, single_wall, single_cpu = draw_single_runs(out)
        else:
            single_entries, single_wall, single_cpu = single.result()
        for k in ("fig3", "fig4_8", "corridor"):
            step(_STAGE_NAMES[k])
    finally:
        if side is not None:
            side.shutdown(cancel_futures=True)
    timings.update(single_wall)
    cpu.update(single_cpu)
    timings = {k: timings[k] for k in STAGES}
    cpu = {k: cpu[k] for k in STAGES}

    entries = [e for e in single_entries if e[0] in ("Fig. 3",) or e[2] == "planner (Section IV)"]
    entries += [("Fig. 9", noise_out.png.name, "noise"), ("Fig. 9", noise_out.csv.name, "every repetition"),
                ("Fig. 9", noise_out.report.name, "margin report: which planning margin keeps the target in view")]
    if noise_out.margins_csv is not None:
        entries.append(("Fig. 9", noise_out.margins_csv.name, "margin search (ideal-plan row)"))
    entries += [("Fig. 10", png.name, "latency"), ("Fig. 10", csv_path.name, "summary")]
    entries += [("latency", lat_out.png.name, "closed loop under measurement latency, delay compensation off/on"),
                ("latency", lat_out.csv.name, "every run"), ("latency", lat_out.report.name, "time-in-FOV tables")]
    entries += [e for e in single_entries if e[0] == "Corridor"]

    missing = [s for s in R.PAPER_STRATEGIES if s not in strategies]
    R.write_text(out / "index.md", index_markdown(entries, timings, quick, missing))
    return {"entries": entries, "timings": timings, "cpu_times": cpu, "index": out / "index.md"}
