"""``enclose evader OUTDIR``: the online experts against evasive targets (:mod:`agents.evader.study`)."""

from __future__ import annotations

import click

from enclose_cli.errors import GuardedCommand, check_writable


@click.command(cls=GuardedCommand, short_help="Train an evasive target and test the online experts against it.")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--timesteps", type=click.IntRange(1_024, 100_000_000), default=200_000, show_default=True,
              help="PPO steps of the target's training.")
@click.option("--envs", type=click.IntRange(1, 4096), default=16, show_default=True, help="Training envs.")
@click.option("--episodes", type=click.IntRange(1, 4096), default=8, show_default=True,
              help="Evaluation episodes per expert and target.")
@click.option("--horizon", type=click.IntRange(10, 100_000), default=1000, show_default=True, help="Steps per episode.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="PPO seed.")
@click.option("--warm-start-steps", type=click.IntRange(0, 1_000_000), default=2000, show_default=True,
              help="Steps per env of the scripted evader cloned before PPO (0: PPO from scratch).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def evader(outdir: str, timesteps: int, envs: int, episodes: int, horizon: int, seed: int, warm_start_steps: int,
           no_progress: bool) -> None:
    """Train the target agent (PPO, warm-started by cloning the scripted evader) against the online
    constant-scale expert, then run the online
    experts against the random, scripted (evader, evader-gap) and learned targets; write
    OUTDIR/summary.json, results.md and the figures evader_paths.png, evader_fov.png and
    evader_learning.png. Rerun with the same training options, it reuses OUTDIR/learned and only
    evaluates again."""
    check_writable(outdir, "OUTDIR", folder=True)
    from agents.evader.study import StudySettings, results_table, run_study

    settings = StudySettings(timesteps=timesteps, n_envs=envs, episodes=episodes, horizon=horizon, seed=seed,
                             warm_start_steps=warm_start_steps)
    summary = run_study(outdir, settings, progress=not no_progress)
    click.echo(results_table(summary), nl=False)
    click.echo(f"wrote {outdir}/summary.json, results.md and 3 figures in {summary['wall_s']:.0f} s")
