"""``enclose study OUTDIR``: the learned-vs-planned experiment (:mod:`agents.study.runner`)."""

from __future__ import annotations

import time
from pathlib import Path

import click

from enclose_cli.errors import GuardedCommand, check_writable


@click.command(cls=GuardedCommand, short_help="Run the learned-vs-planned study (resumable).")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--quick", is_flag=True,
              help="Small version (<= 10 min on 2 cores): 2 seeds, 5 random targets, 300-step episodes, "
                   "a few PPO rollouts and short BC / DAgger per run.")
@click.option("--budget", type=click.Choice(["quick", "short", "full"]), default=None,
              help="Training budgets: quick (as --quick), short (full bank and seeds, 40 960 PPO steps per run, "
                   "16 M for ppo-scratch) or full (2 M PPO / 20 M ppo-scratch / 500 k recurrent / 240 k MAPPO-IPPO "
                   "steps per run; the default).")
@click.option("--seeds", type=click.IntRange(1, 100), default=None, help="Training seeds per learner.")
@click.option("--recurrent-seeds", type=click.IntRange(1, 100), default=None, help="Training seeds of recurrent-ppo.")
@click.option("--timesteps", type=click.IntRange(1), default=None, help="PPO time steps per training run.")
@click.option("--scratch-timesteps", type=click.IntRange(1), default=None,
              help="ppo-scratch's time steps per run (it starts from nothing).")
@click.option("--recurrent-timesteps", type=click.IntRange(1), default=None, help="RecurrentPPO time steps per run.")
@click.option("--n-random", type=click.IntRange(0, 10_000), default=None, help="Held-out random targets in the bank.")
@click.option("--horizon", type=click.IntRange(1, 100_000), default=None, help="Evaluation steps per episode.")
@click.option("--marl-seeds", type=click.IntRange(1, 100), default=None,
              help="Training seeds of mappo, ippo, rllib-ppo and rllib-mappo.")
@click.option("--marl-timesteps", type=click.IntRange(1), default=None,
              help="Time steps per run of mappo, ippo, rllib-ppo and rllib-mappo (robot slots, as for PPO).")
@click.option("--learners", default=None, metavar="NAME,...",
              help="Learners to run, comma-separated (default: all: ppo-warm, ppo-scratch, ppo-preview, "
                   "recurrent-ppo, ppo-residual, ppo-residual-filter, ppo-hard, mappo, ippo, rllib-ppo, rllib-mappo; "
                   "mappo and ippo need the marl extra, rllib-* the ray extra, and are skipped without it).")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: one unit after another in this process; ray: the units as Ray Tune trials "
                   "(needs the ray extra), --workers at once; same results.")
@click.option("--workers", type=click.IntRange(1, 1024), default=2, show_default=True,
              help="With --engine ray: units run at once (one CPU each).")
@click.option("--address", default=None, metavar="HOST:PORT",
              help="With --engine ray: join this Ray cluster instead of starting a local one.")
@click.option("--report-only", is_flag=True,
              help="Run nothing: write the report of the units done so far (same settings as the run).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def study(outdir: str, quick: bool, budget: str | None, seeds, recurrent_seeds, timesteps, scratch_timesteps,
          recurrent_timesteps, n_random, horizon,
          marl_seeds, marl_timesteps, learners, engine: str, workers: int, address: str | None,
          report_only: bool, no_progress: bool) -> None:
    """Train every learner with several seeds, evaluate them and every expert on one fixed bank under
    three conditions, and write OUTDIR/report.md, summary.json and plots/. Rerunning with the same
    settings resumes: finished units (OUTDIR/units/*/done) are not run again."""
    if address is not None and engine != "ray":
        raise click.UsageError("--address is for --engine ray only")
    check_writable(outdir, "OUTDIR", folder=True)
    from agents.study.runner import LEARNERS, StudyConfig, run_study

    if engine == "ray" and not report_only:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise click.UsageError("--engine ray needs Ray: install the extra with pip install 'enclose-env[ray]'")
    names = None
    if learners is not None:
        names = tuple(n.strip() for n in learners.split(",") if n.strip())
        bad = [n for n in names if n not in LEARNERS]
        if bad or not names:
            raise click.UsageError(f"--learners = {learners!r}: each name must be one of {list(LEARNERS)}")

    if quick and budget not in (None, "quick"):
        raise click.UsageError(f"--quick and --budget {budget} contradict each other; give one")
    budget = "quick" if quick else budget or "full"
    cfg = {"quick": StudyConfig.quick, "short": StudyConfig.short, "full": StudyConfig}[budget]()
    over = {k: v for k, v in dict(seeds=seeds, recurrent_seeds=recurrent_seeds, timesteps=timesteps,
                                   scratch_timesteps=scratch_timesteps,
                                   recurrent_timesteps=recurrent_timesteps, n_random=n_random,
                                   horizon=horizon, marl_seeds=marl_seeds, marl_timesteps=marl_timesteps,
                                   learners=names).items() if v is not None}
    if over:
        cfg = cfg.replace(**over)
    t0 = time.perf_counter()
    if report_only and not (Path(outdir) / "study.json").is_file():
        raise click.UsageError(f"--report-only: OUTDIR {outdir!r} holds no study yet; run it first")
    run = run_study(cfg, outdir, progress=not no_progress, engine=engine, address=address, workers=workers,
                    report_only=report_only)
    click.echo(f"{len(run.ran)} unit(s) run, {len(run.skipped)} already done; {time.perf_counter() - t0:.0f} s")
    for why in dict.fromkeys(run.not_run.values()):
        click.echo(f"note: {sum(w == why for w in run.not_run.values())} unit(s) not run: {why}")
    click.echo(f"report: {run.outdir / 'report.md'}")
