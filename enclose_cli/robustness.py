"""``enclose robustness noise|delay|latency`` (paper Fig. 9-10, latency beyond the paper) and ``enclose reproduce OUTDIR`` (Fig. 3-10)."""

from __future__ import annotations

import time
from pathlib import Path

import click

from baselines import robustness as R
from baselines.figures.paper import reproduce_all
from baselines.closed_loop import COMPENSATION, LATENCIES_S, latency_task_count
from baselines.figures.latency import run_latency
from baselines.figures.robustness import DELAY_MARGIN_DEG, run_delay, run_noise
from baselines.strategies import STRATEGIES

from enclose_cli.errors import GuardedCommand, GuardedGroup, check_writable
from enclose_cli.options import workers_option


def _progress_bar(total: int, desc: str, enabled: bool = True):
    from enclose_env.util.progress import progress_bar

    return progress_bar(total, desc, "task", enabled=enabled)


def _no_progress_option(f):
    return click.option("--no-progress", is_flag=True,
                        help="No progress output (on a terminal a bar, in a log plain lines otherwise).")(f)


def _strategies_option(f):
    return click.option(
        "--strategy", "strategies", multiple=True, default=R.PAPER_STRATEGIES, show_default=True,
        help="strategy to include (repeat the option); the paper's four by default",
    )(f)


def _common_options(f, margin_default: float = 0.0):
    f = click.option("--fov-margin-deg", type=float, default=margin_default, show_default=True,
                     help="plan every strategy with the FOV half-angle reduced by this margin (deg)")(f)
    f = workers_option()(f)
    f = click.option("--out", "outdir", type=click.Path(file_okay=False), default="robustness", show_default=True,
                     help="output folder (CSV, PNG, report)")(f)
    return f


def _parse_grid(text: str) -> tuple[float, ...] | None:
    if text.strip().lower() in ("", "none"):
        return None
    try:
        grid = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise click.BadParameter(f"margin_grid = {text!r} must be comma-separated degrees, e.g. 0,0.5,1") from None
    return grid


@click.group(cls=GuardedGroup, short_help="Robustness studies: noise (Fig. 9), delay (Fig. 10), latency.")
def robustness():
    """The paper's robustness study (Section IV-E): noise (Fig. 9) and latency (Fig. 10)."""


@robustness.command(short_help="Fig. 9: planning under noisy target velocities.")
@_common_options
@_strategies_option
@click.option("--reps", type=click.IntRange(min=1), default=100, show_default=True, help="repetitions per sigma")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--sigma-max", type=click.IntRange(min=0), default=10, show_default=True, help="sigma = 0..sigma_max")
@click.option("--margin-grid", default=",".join(f"{g:g}" for g in R.MARGIN_GRID_DEG), show_default=True,
              help="planning margins (deg, comma-separated) searched for the one that keeps the target in view; "
                   "'none' skips the search")
@click.option("--closed-loop", is_flag=True,
              help="instead of Fig. 9: the experts closed loop under bearing noise (0.5-5 deg), planning margin "
                   "0.25 deg + k sigma for k = 0..2 (every strategy unless --strategy): the table behind "
                   "--fov-margin auto; writes noise_margin.csv and noise_margin.md")
@_no_progress_option
@click.pass_context
def noise(ctx, outdir, workers, fov_margin_deg, strategies, reps, seed, sigma_max, margin_grid, closed_loop, no_progress):
    """Fig. 9: noise sigma_v = sigma/1e3 m/s, sigma_omega = sigma/1e4 rad/s on the target's velocities.

    Writes fig9_noise.csv (every repetition), fig9_noise.png, fig9_margin_search.csv and
    fig9_margins.md (which planning margin keeps the target in view at each noise level).
    With --closed-loop, the closed-loop margin table instead (see the option)."""
    if closed_loop:
        _noise_closed_loop(ctx, outdir, workers, strategies, not no_progress)
        return
    sigmas = tuple(range(sigma_max + 1))
    grid = _parse_grid(margin_grid)
    check_writable(outdir, "--out", folder=True)
    t0 = time.perf_counter()
    bar = _progress_bar(R.noise_task_count(sigmas, reps, grid, strategies), "Fig. 9 noise", not no_progress)
    try:
        out = run_noise(outdir, reps=reps, seed=seed, fov_margin_deg=fov_margin_deg, workers=workers,
                        strategies=strategies, sigmas=sigmas, progress=bar.update, margin_grid_deg=grid)
    finally:
        bar.close()
    click.echo(f"Fig. 9 in {time.perf_counter() - t0:.1f} s: {out.csv}, {out.png}, {out.report}")
    click.echo(Path(out.report).read_text())


def _noise_closed_loop(ctx, outdir, workers, strategies, progress=True):
    from baselines.closed_loop import MARGIN_MULTIPLES, NOISE_SIGMAS_DEG, run_noise_margin

    given = ctx.get_parameter_source("strategies") != click.core.ParameterSource.DEFAULT
    chosen = tuple(strategies) if given else tuple(STRATEGIES)
    check_writable(outdir, "--out", folder=True)
    t0 = time.perf_counter()
    bar = _progress_bar(len(chosen) * len(NOISE_SIGMAS_DEG) * len(MARGIN_MULTIPLES), "noise, closed loop", progress)
    try:
        csv_path, report = run_noise_margin(outdir, strategies=chosen, workers=workers, progress=bar.update)
    finally:
        bar.close()
    click.echo(f"closed-loop noise table in {time.perf_counter() - t0:.1f} s: {csv_path}, {report}")
    click.echo(Path(report).read_text())


@robustness.command(short_help="Fig. 10: latency of the target velocity estimates.")
@(lambda f: _common_options(f, DELAY_MARGIN_DEG))
@_strategies_option
@click.option("--tau-max", type=click.IntRange(min=0), default=10, show_default=True, help="tau = 0..tau_max s")
@click.option("--mode", "modes", multiple=True, type=click.Choice(R.DELAY_MODES), default=R.DELAY_MODES,
              show_default=True, help="closed-loop (tracking feedback) and/or open-loop (feed-forward only)")
@_no_progress_option
def delay(outdir, workers, fov_margin_deg, strategies, tau_max, modes, no_progress):
    """Fig. 10: latency tau of the target velocity estimates, 200 s at dt = 0.1 s.

    Writes fig10_delay.csv (quartiles of beta_ri(0) - beta_ri(tau), max |beta_ri|, time in FOV) and
    fig10_delay.png."""
    taus = tuple(float(x) for x in range(tau_max + 1))
    check_writable(outdir, "--out", folder=True)
    t0 = time.perf_counter()
    bar = _progress_bar(R.delay_task_count(strategies, modes), "Fig. 10 delay", not no_progress)
    try:
        csv_path, png = run_delay(outdir, fov_margin_deg=fov_margin_deg, workers=workers, strategies=strategies,
                                  taus=taus, progress=bar.update, modes=modes)
    finally:
        bar.close()
    click.echo(f"Fig. 10 in {time.perf_counter() - t0:.1f} s: {csv_path}, {png}")


@robustness.command(short_help="Closed loop under measurement latency, every strategy.")
@workers_option()
@click.option("--out", "outdir", type=click.Path(file_okay=False), default="robustness", show_default=True,
              help="output folder (CSV, PNG, report)")
@click.option("--strategy", "strategies", multiple=True, default=None,
              help="strategy to include (repeat the option); every strategy by default")
@click.option("--latency", "latencies", default=",".join(f"{x:g}" for x in LATENCIES_S), show_default=True,
              help="latencies tau (s, comma-separated) on positions and velocities")
@click.option("--compensation", "arms", multiple=True, type=click.Choice(COMPENSATION), default=COMPENSATION,
              show_default=True, help="the experts' delay compensation off and/or on")
@_no_progress_option
def latency(workers, outdir, strategies, latencies, arms, no_progress):
    """Closed loop under measurement latency (0-3 s), every strategy, with and without the experts'
    delay compensation.

    Writes latency.csv, latency.png and latency.md (time in FOV per strategy and latency)."""
    try:
        taus = tuple(float(x) for x in latencies.split(","))
    except ValueError:
        raise click.BadParameter(f"latency = {latencies!r} must be comma-separated seconds, e.g. 0,1,2") from None
    strategies = tuple(strategies) or None
    check_writable(outdir, "--out", folder=True)
    t0 = time.perf_counter()
    n = latency_task_count(strategies or STRATEGIES, taus, arms)
    bar = _progress_bar(n, "latency", not no_progress)
    try:
        out = run_latency(outdir, strategies=strategies, latencies=taus, compensation=arms, workers=workers,
                          progress=bar.update)
    finally:
        bar.close()
    click.echo(f"latency study in {time.perf_counter() - t0:.1f} s: {out.csv}, {out.png}, {out.report}")
    click.echo(Path(out.report).read_text())


@click.command(cls=GuardedCommand, short_help="Regenerate the paper's Fig. 3-10 into OUTDIR, with an index.")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--quick", is_flag=True, help="5 repetitions per sigma and sigma, tau in {0, 5, 10} (for tests)")
@workers_option(help="worker processes (default: every core)")
@_no_progress_option
def reproduce(outdir, quick, workers, no_progress):
    """Regenerate the paper's figures (Fig. 3-10) into OUTDIR, with an index.md, and the figures beyond
    the paper (latency, the corridor).

    Progress goes to stderr: bars on a terminal, plain lines such as
    ``[reproduce] Fig. 9 noise 40/120 tasks, 35 s`` in a log."""
    from enclose_env.util.progress import progress_bar

    from baselines.figures.paper import STAGES

    check_writable(outdir, "OUTDIR", folder=True)
    t0 = time.perf_counter()
    with progress_bar(len(STAGES), "", "stage", enabled=not no_progress, prefix="reproduce", interval=0.0,
                      leave=True) as bar:
        def step(name):
            bar.set_postfix_str(f"{name} done")
            bar.update(1)

        res = reproduce_all(outdir, quick=quick, workers=workers, progress=step, inner_bars=not no_progress)
    click.echo(f"done in {time.perf_counter() - t0:.1f} s; index: {res['index']}")
    for fig, name, note in res["entries"]:
        click.echo(f"  {fig:8s} {name or '-':28s} {note}")
