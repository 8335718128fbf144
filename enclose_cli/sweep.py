"""``enclose sweep``: a Ray Tune sweep of ``enclose train`` runs (registered lazily by :mod:`enclose_cli.main`)."""

from __future__ import annotations

import click

from enclose_cli.errors import GuardedCommand, check_writable


@click.command("sweep", cls=GuardedCommand, short_help="Sweep enclose train settings and seeds on Ray Tune.")
@click.argument("sweep_file", type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    required=True,
    help="Sweep folder: runs/<trial>/ (one run folder per trial), tune/, summary.csv, summary.md.",
)
@click.option(
    "--address",
    default=None,
    metavar="HOST:PORT",
    help="Join this running Ray cluster (default: start a local Ray on 127.0.0.1).",
)
@click.option("--resume", is_flag=True, help="Continue the interrupted sweep in --out.")
@click.option(
    "--num-cpus", type=click.IntRange(min=1), default=2, show_default=True, help="CPUs of the local Ray (not with --address)."
)
@click.option("--no-progress", is_flag=True, help="No progress output (Ray Tune's status table off).")
def sweep(sweep_file, out_dir, address, resume, num_cpus, no_progress):
    """Run the grid or sampled search of SWEEP_FILE as Ray Tune trials, each an enclose train run."""
    import importlib.util

    from agents.tune import load_sweep, run_sweep  # ray itself is imported only by run_sweep

    load_sweep(sweep_file)  # a bad sweep file fails before Ray is needed or started
    if importlib.util.find_spec("ray") is None:
        raise click.UsageError('enclose sweep needs Ray: pip install "enclose-env[ray]"') from None
    check_writable(out_dir, "--out", folder=True)
    path = run_sweep(sweep_file, out_dir, address=address, resume=resume, num_cpus=num_cpus,
                     verbose=0 if no_progress else 1)
    click.echo(f"summary: {path}")
