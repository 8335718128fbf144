"""``enclose robustness noise|delay`` (paper Fig. 9-10) and ``enclose reproduce OUTDIR`` (Fig. 3-10)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
import numpy as np

from baselines import robustness as R
from baselines.expert import DEFAULT_FOV_MARGIN

#: Fig. 10 runs the experts closed loop, so it plans with their default margin (0.25 deg): with 0 the
#: angle strategies graze the edge by a hair even without delay (see baselines.expert)
DELAY_MARGIN_DEG = round(math.degrees(DEFAULT_FOV_MARGIN), 6)


def _progress_bar(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="task", leave=False)


def _strategies_option(f):
    return click.option(
        "--strategy", "strategies", multiple=True, default=R.PAPER_STRATEGIES, show_default=True,
        help="strategy to include (repeat the option); the paper's four by default",
    )(f)


def _common_options(f, margin_default: float = 0.0):
    f = click.option("--fov-margin-deg", type=float, default=margin_default, show_default=True,
                     help="plan every strategy with the FOV half-angle reduced by this margin (deg)")(f)
    f = click.option("--workers", type=click.IntRange(min=1), default=None,
                     help="worker processes (default: every core); results do not depend on it")(f)
    f = click.option("--out", "outdir", type=click.Path(file_okay=False), default="robustness", show_default=True,
                     help="output folder (CSV, PNG, report)")(f)
    return f


def _bad(exc: ValueError):
    raise click.BadParameter(str(exc))


def _parse_grid(text: str) -> tuple[float, ...] | None:
    if text.strip().lower() in ("", "none"):
        return None
    try:
        grid = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise click.BadParameter(f"margin_grid = {text!r} must be comma-separated degrees, e.g. 0,0.5,1") from None
    return grid


@click.group()
def robustness():
    """The paper's robustness study (Section IV-E): noise (Fig. 9) and latency (Fig. 10)."""


@robustness.command()
@_common_options
@_strategies_option
@click.option("--reps", type=click.IntRange(min=1), default=100, show_default=True, help="repetitions per sigma")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--sigma-max", type=click.IntRange(min=0), default=10, show_default=True, help="sigma = 0..sigma_max")
@click.option("--margin-grid", default=",".join(f"{g:g}" for g in R.MARGIN_GRID_DEG), show_default=True,
              help="planning margins (deg, comma-separated) searched for the one that keeps the target in view; "
                   "'none' skips the search")
def noise(outdir, workers, fov_margin_deg, strategies, reps, seed, sigma_max, margin_grid):
    """Fig. 9: noise sigma_v = sigma/1e3 m/s, sigma_omega = sigma/1e4 rad/s on the target's velocities.

    Writes fig9_noise.csv (every repetition), fig9_noise.png, fig9_margin_search.csv and
    fig9_margins.md (which planning margin keeps the target in view at each noise level)."""
    sigmas = tuple(range(sigma_max + 1))
    grid = _parse_grid(margin_grid)
    t0 = time.perf_counter()
    bar = _progress_bar(R.noise_task_count(sigmas, reps), "Fig. 9 noise")
    try:
        out = R.run_noise(outdir, reps=reps, seed=seed, fov_margin_deg=fov_margin_deg, workers=workers,
                          strategies=strategies, sigmas=sigmas, progress=bar.update, margin_grid_deg=grid)
    except ValueError as exc:
        _bad(exc)
    finally:
        bar.close()
    click.echo(f"Fig. 9 in {time.perf_counter() - t0:.1f} s: {out.csv}, {out.png}, {out.report}")
    click.echo(Path(out.report).read_text())


@robustness.command()
@(lambda f: _common_options(f, DELAY_MARGIN_DEG))
@_strategies_option
@click.option("--tau-max", type=click.IntRange(min=0), default=10, show_default=True, help="tau = 0..tau_max s")
@click.option("--mode", "modes", multiple=True, type=click.Choice(R.DELAY_MODES), default=R.DELAY_MODES,
              show_default=True, help="closed-loop (tracking feedback) and/or open-loop (feed-forward only)")
def delay(outdir, workers, fov_margin_deg, strategies, tau_max, modes):
    """Fig. 10: latency tau of the target velocity estimates, 200 s at dt = 0.1 s.

    Writes fig10_delay.csv (quartiles of beta_ri(0) - beta_ri(tau), max |beta_ri|, time in FOV) and
    fig10_delay.png."""
    taus = tuple(float(x) for x in range(tau_max + 1))
    t0 = time.perf_counter()
    bar = _progress_bar(len(strategies) * len(modes), "Fig. 10 delay")
    try:
        csv_path, png = _run_delay(outdir, fov_margin_deg, workers, strategies, taus, modes, bar.update)
    except ValueError as exc:
        _bad(exc)
    finally:
        bar.close()
    click.echo(f"Fig. 10 in {time.perf_counter() - t0:.1f} s: {csv_path}, {png}")


def _run_delay(outdir, fov_margin_deg, workers, strategies, taus, modes, progress):
    if not (math.isfinite(fov_margin_deg) and fov_margin_deg >= 0):
        raise ValueError(f"fov_margin_deg = {fov_margin_deg!r} is outside the allowed range [0, 30)")
    res = R.delay_sweep(strategies, taus, math.radians(fov_margin_deg), workers, progress, modes=modes)
    out = Path(outdir)
    return (R.write_csv(out / "fig10_delay.csv", R.delay_rows(res), R.DELAY_FIELDS),
            R.plot_delay(res, out / "fig10_delay.png", math.degrees(R.paper_config().fov_half_angle)))


# ---------------------------------------------------------------------- Fig. 3 and reproduce
def draw_fig3(outdir: str | Path) -> Path:
    """Fig. 3: the rigid formation (d_0 = 5 m, no FOV handling) on the paper's ellipse, from an env
    rollout of the rigid feed-forward policy: motion, beta_ti, velocities of robots and target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from enclose_env.core import EncloseCore

    from baselines.expert import rollout
    from baselines.policies import rigid_formation_policy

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
    out = R._save_fig(fig, Path(outdir) / "fig3_rigid.png")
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
    from enclose_cli.plan import draw_planner_figures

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
        noise_out = R.run_noise(out, reps=n_reps, workers=workers, strategies=strategies, sigmas=sigmas,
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
        csv_path, png = _run_delay(out, DELAY_MARGIN_DEG, workers, strategies, taus, R.DELAY_MODES,
                                   bar.update if bar else None)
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


@click.command()
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--quick", is_flag=True, help="5 repetitions per sigma and sigma, tau in {0, 5, 10} (for tests)")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="worker processes (default: every core)")
def reproduce(outdir, quick, workers):
    """Regenerate the paper's figures (Fig. 3-10) into OUTDIR, with an index.md."""
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    with tqdm(total=4, desc="reproduce", unit="fig") as bar:
        def step(name):
            bar.set_postfix_str(name)
            bar.update(1)

        res = reproduce_all(outdir, quick=quick, workers=workers, progress=step, inner_bars=True)
    click.echo(f"done in {time.perf_counter() - t0:.1f} s; index: {res['index']}")
    for fig, name, note in res["entries"]:
        click.echo(f"  {fig:8s} {name or '-':28s} {note}")
