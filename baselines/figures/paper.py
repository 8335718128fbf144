"""The paper's Fig. 3 (the rigid formation, from an env rollout) and ``reproduce_all``: every paper
figure the project can make (Fig. 3-10) into one folder with an ``index.md``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env import plotstyle as ps
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout

from .. import robustness as R
from ..policies import rigid_formation_policy
from .planner import draw_planner_figures, motion_panel
from .robustness import DELAY_MARGIN_DEG, run_delay, run_noise


def _all_strategies() -> tuple[str, ...]:
    from ..strategies import STRATEGIES

    return tuple(STRATEGIES)


def _progress_bar(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False)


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
        "kappa_wc for the pentagon (eq. 21) and in the worst case (eq. 23; the two coincide on this "
        "scenario), kappa_L from eq. 22 and kappa_0; the shaded intervals are where kappa_0 < kappa_wc, "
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
        "(top) and feed-forward only (bottom, the paper's kinematic setting). Open loop the robots lose "
        "the target and the differences reach +-180 deg, so that row uses a symmetric log axis; whiskers "
        "are the 1st-99th percentiles and crosses the extremes over every (t, i) sample.",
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


def reproduce_all(outdir: str | Path, *, quick: bool = False, workers: int | None = None,
                  progress: Callable[[str], None] | None = None, inner_bars: bool = False) -> dict[str, Any]:
    """Every paper figure the project can make (Fig. 3-10) into ``outdir`` plus ``index.md``.

    ``quick`` uses 5 repetitions per sigma for Fig. 9 (instead of 100) and sigma, tau in {0, 5, 10};
    the latency study then runs two strategies at 2 s only.
    ``progress(name)`` is called after each figure group; ``inner_bars`` shows a bar per sweep."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    entries: list[tuple[str, str, str]] = []  # (figure, file, note)
    timings: dict[str, float] = {}
    step = progress or (lambda name: None)

    t0 = time.perf_counter()
    entries.append(("Fig. 3", draw_fig3(out).name, "rigid formation, env rollout"))
    timings["fig3"] = time.perf_counter() - t0
    step("Fig. 3")

    t0 = time.perf_counter()
    for p in draw_planner_figures(out, progress=inner_bars):
        entries.append((CAPTIONS[Path(p).name][0], Path(p).name, "planner (Section IV)"))
    timings["fig4_8"] = time.perf_counter() - t0
    step("Fig. 4-8")

    strategies = R.PAPER_STRATEGIES
    sigmas = (0, 5, 10) if quick else R.SIGMAS
    taus = (0.0, 5.0, 10.0) if quick else R.TAUS
    n_reps = 5 if quick else 100
    t0 = time.perf_counter()
    grid = (0.0, 1.0, 2.0) if quick else R.MARGIN_GRID_DEG
    bar = _progress_bar(R.noise_task_count(sigmas, n_reps, grid, strategies), "Fig. 9 noise") if inner_bars else None
    try:
        noise_out = run_noise(out, reps=n_reps, workers=workers, strategies=strategies, sigmas=sigmas,
                                progress=bar.update if bar else None, margin_grid_deg=grid)
    finally:
        if bar:
            bar.close()
    timings["fig9"] = time.perf_counter() - t0
    entries += [("Fig. 9", noise_out.png.name, "noise"), ("Fig. 9", noise_out.csv.name, "every repetition"),
                ("Fig. 9", noise_out.report.name, "margin report: which planning margin keeps the target in view")]
    if noise_out.margins_csv is not None:
        entries.append(("Fig. 9", noise_out.margins_csv.name, "margin search (ideal-plan row)"))
    step("Fig. 9")
    t0 = time.perf_counter()
    bar = _progress_bar(len(strategies) * len(R.DELAY_MODES), "Fig. 10 delay") if inner_bars else None
    try:
        csv_path, png = run_delay(out, fov_margin_deg=DELAY_MARGIN_DEG, workers=workers, strategies=strategies, taus=taus,
                                   progress=bar.update if bar else None, modes=R.DELAY_MODES)
    finally:
        if bar:
            bar.close()
    timings["fig10"] = time.perf_counter() - t0
    entries += [("Fig. 10", png.name, "latency"), ("Fig. 10", csv_path.name, "summary")]
    step("Fig. 10")

    # beyond the paper: latency on positions and velocities, with and without delay compensation
    from ..closed_loop import COMPENSATION, LATENCIES_S, latency_task_count
    from .latency import run_latency

    lat_strategies = ("constant-scale", "constant-angles") if quick else None
    lats = (2.0,) if quick else LATENCIES_S
    t0 = time.perf_counter()
    n_lat = latency_task_count(lat_strategies or _all_strategies(), lats, COMPENSATION)
    bar = _progress_bar(n_lat, "latency") if inner_bars else None
    try:
        lat_out = run_latency(out, strategies=lat_strategies, latencies=lats, workers=workers,
                              progress=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    timings["latency"] = time.perf_counter() - t0
    entries += [("latency", lat_out.png.name, "closed loop under measurement latency, delay compensation off/on"),
                ("latency", lat_out.csv.name, "every run"), ("latency", lat_out.report.name, "time-in-FOV tables")]
    step("latency")

    # beyond the paper: the corridor of its video, planned around the walls
    from .scenarios import draw_corridor

    t0 = time.perf_counter()
    entries.append(("Corridor", draw_corridor(out).name, "beyond the paper: variable-scale through a corridor"))
    timings["corridor"] = time.perf_counter() - t0
    step("corridor")

    missing = [s for s in R.PAPER_STRATEGIES if s not in strategies]
    R.write_text(out / "index.md", index_markdown(entries, timings, quick, missing))
    return {"entries": entries, "timings": timings, "index": out / "index.md"}
