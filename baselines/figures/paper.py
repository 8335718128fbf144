"""The paper's Fig. 3 (the rigid formation, from an env rollout) and ``reproduce_all``: every paper
figure the project can make (Fig. 3-10) into one folder with an ``index.md``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.atomic import save_figure_atomic
from enclose_env.core import EncloseCore

from .. import robustness as R
from ..expert import rollout
from ..policies import rigid_formation_policy
from .planner import draw_planner_figures
from .robustness import DELAY_MARGIN_DEG, run_delay, run_noise


def _save_fig(fig, path: Path) -> Path:
    return save_figure_atomic(fig, path, dpi=110)


def _progress_bar(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False)


def draw_fig3(outdir: str | Path) -> Path:
    """Fig. 3: the rigid formation (d_0 = 5 m, no FOV handling) on the paper's ellipse, from an env
    rollout of the rigid feed-forward policy: motion, beta_ti, velocities of robots and target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = R.paper_config()
    core = EncloseCore(cfg, 1)
    rec = rollout(core, rigid_formation_policy(), seed=0)
    t = np.arange(rec["bearing"].shape[0]) * cfg.dt
    robots, target = rec["robots"][:, 0], rec["target"][:, 0]  # (T + 1, N, 3), (T + 1, 7)
    vel = rec["actions"][:, 0] * core.speed_scale  # (T, N, 2)
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    a = ax[0, 0]
    a.plot(target[:, 0], target[:, 1], "k", lw=2, label="target")
    for i in range(cfg.n_robots):
        a.plot(robots[:, i, 0], robots[:, i, 1], lw=0.8, label=f"robot {i + 1}")
    for k in range(0, t.size, 250):  # the pentagon every 25 s
        p = robots[k, :, :2]
        a.plot(np.r_[p[:, 0], p[0, 0]], np.r_[p[:, 1], p[0, 1]], color="0.6", lw=0.5)
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.legend(fontsize=7)
    a.set_title("motion (rigid formation, d_0 = 5 m)")
    a = ax[0, 1]
    a.plot(t, np.degrees(rec["bearing"][:, 0]), lw=0.8)
    for s in (-1, 1):
        a.axhline(s * math.degrees(cfg.fov_half_angle), color="k", ls="--", lw=0.7)
    a.set_xlabel("t (s)")
    a.set_ylabel("beta_ti (deg)")
    frac = rec["in_fov"][:, 0].mean(axis=0)
    a.set_title("target in each image; time in FOV " + ", ".join(f"{100 * f:.0f}%" for f in frac), fontsize=9)
    a = ax[1, 0]
    a.plot(t[:-1], vel[..., 0], lw=0.8)
    a.plot(t, target[:, 3], "k", lw=2, label="v_t")
    a.set_xlabel("t (s)")
    a.set_ylabel("v (m/s)")
    a.legend(fontsize=7)
    a = ax[1, 1]
    a.plot(t[:-1], np.degrees(vel[..., 1]), lw=0.8)
    a.plot(t, np.degrees(target[:, 4]), "k", lw=2, label="omega_t")
    a.set_xlabel("t (s)")
    a.set_ylabel("omega (deg/s)")
    a.legend(fontsize=7)
    fig.suptitle("Fig. 3: enclosing the ellipse with a rigid pentagon, beta = 30 deg", fontsize=10)
    fig.tight_layout()
    out = _save_fig(fig, Path(outdir) / "fig3_rigid.png")
    plt.close(fig)
    return out


def reproduce_all(outdir: str | Path, *, quick: bool = False, workers: int | None = None,
                  progress: Callable[[str], None] | None = None, inner_bars: bool = False) -> dict[str, Any]:
    """Every paper figure the project can make (Fig. 3-10) into ``outdir`` plus ``index.md``.

    ``quick`` uses 5 repetitions per sigma for Fig. 9 (instead of 100) and sigma, tau in {0, 5, 10}.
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
        entries.append(("Fig. 4-8", Path(p).name, "planner (Section IV)"))
    timings["fig4_8"] = time.perf_counter() - t0
    step("Fig. 4-8")

    strategies = R.PAPER_STRATEGIES
    sigmas = (0, 5, 10) if quick else R.SIGMAS
    taus = (0.0, 5.0, 10.0) if quick else R.TAUS
    n_reps = 5 if quick else 100
    t0 = time.perf_counter()
    bar = _progress_bar(R.noise_task_count(sigmas, n_reps), "Fig. 9 noise") if inner_bars else None
    try:
        noise_out = run_noise(out, reps=n_reps, workers=workers, strategies=strategies, sigmas=sigmas,
                                progress=bar.update if bar else None,
                                margin_grid_deg=(0.0, 1.0, 2.0) if quick else R.MARGIN_GRID_DEG)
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

    missing = [s for s in R.PAPER_STRATEGIES if s not in strategies]
    lines = ["# Paper figures reproduced by `enclose reproduce`", "",
             f"Mode: {'quick (5 repetitions, sigma and tau in {0, 5, 10})' if quick else 'full'}.", "",
             "| figure | file | note |", "| --- | --- | --- |"]
    for fig, name, note in entries:
        link = f"[{name}]({name})" if name else "-"
        lines.append(f"| {fig} | {link} | {note} |")
    lines += ["", "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items())]
    if missing:
        lines += ["", f"Strategies not available in this build (left out of Fig. 9-10): {', '.join(missing)}"]
    R.write_text(out / "index.md", "\n".join(lines) + "\n")
    return {"entries": entries, "timings": timings, "index": out / "index.md"}
