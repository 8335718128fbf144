"""``enclose study OUTDIR``: the learned-vs-planned experiment (:mod:`agents.study`)."""

from __future__ import annotations

import time

import click

from .errors import GuardedCommand, check_writable


@click.command(cls=GuardedCommand, short_help="Run the learned-vs-planned study (resumable).")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--quick", is_flag=True,
              help="Small version (<= 10 min on 2 cores): 2 seeds, 5 random targets, 300-step episodes, "
                   "a few PPO rollouts and short BC / DAgger per run.")
@click.option("--budget", type=click.Choice(["quick", "short", "full"]), default=None,
              help="Training budgets: quick (as --quick), short (full bank and seeds, 40 960 PPO steps per run) "
                   "or full (2 M PPO / 500 k recurrent steps per run; the default).")
@click.option("--seeds", type=click.IntRange(1, 100), default=None, help="Training seeds per learner.")
@click.option("--recurrent-seeds", type=click.IntRange(1, 100), default=None, help="Training seeds of recurrent-ppo.")
@click.option("--timesteps", type=click.IntRange(1), default=None, help="PPO time steps per training run.")
@click.option("--recurrent-timesteps", type=click.IntRange(1), default=None, help="RecurrentPPO time steps per run.")
@click.option("--n-random", type=click.IntRange(0, 10_000), default=None, help="Held-out random targets in the bank.")
@click.option("--horizon", type=click.IntRange(1, 100_000), default=None, help="Evaluation steps per episode.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def study(outdir: str, quick: bool, budget: str | None, seeds, recurrent_seeds, timesteps, recurrent_timesteps, n_random, horizon,
          no_progress: bool) -> None:
    """Train every learner with several seeds, evaluate them and every expert on one fixed bank under
    three conditions, and write OUTDIR/report.md, summary.json and plots/. Rerunning with the same
    settings resumes: finished units (OUTDIR/units/*/done) are not run again."""
    check_writable(outdir, "OUTDIR", folder=True)
    from agents.study import StudyConfig, run_study

    if quick and budget not in (None, "quick"):
        raise click.UsageError(f"--quick and --budget {budget} contradict each other; give one")
    budget = "quick" if quick else budget or "full"
    cfg = {"quick": StudyConfig.quick, "short": StudyConfig.short, "full": StudyConfig}[budget]()
    over = {k: v for k, v in dict(seeds=seeds, recurrent_seeds=recurrent_seeds, timesteps=timesteps,
                                   recurrent_timesteps=recurrent_timesteps, n_random=n_random,
                                   horizon=horizon).items() if v is not None}
    if over:
        cfg = cfg.replace(**over)
    t0 = time.perf_counter()
    run = run_study(cfg, outdir, progress=not no_progress)
    click.echo(f"{len(run.ran)} unit(s) run, {len(run.skipped)} already done; {time.perf_counter() - t0:.0f} s")
    click.echo(f"report: {run.outdir / 'report.md'}")
