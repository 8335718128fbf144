"""``enclose bench``: run the benchmark scripts of ``benchmarks/`` (a source checkout is needed)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import click

from enclose_cli.errors import CliError, GuardedCommand

#: benchmark name -> script in benchmarks/
SCRIPTS = {
    "core": "bench_core.py",
    "planner": "bench_planner.py",
    "experts": "bench_experts.py",
    "training": "bench_training.py",
}


#: benchmark name -> the packages of the ``bench`` extra its baselines need
NEEDS = {
    "core": ("mpe2", "vmas"),
    "planner": (),
    "experts": (),
    "training": ("supersuit",),
}
EXTRA_HINT = 'pip install "enclose-env[bench]"'


def missing_packages(names: list[str]) -> list[str]:
    """The packages of the ``bench`` extra that the benchmarks ``names`` need and that are not installed."""
    needed = dict.fromkeys(p for n in names for p in NEEDS.get(n, ()))
    return [p for p in needed if importlib.util.find_spec(p) is None]


def benchmarks_dir() -> Path:
    """The checkout's benchmarks/ folder (beside the installed package in an editable install)."""
    here = Path(__file__).resolve().parents[1] / "benchmarks"
    if not here.is_dir():
        raise click.UsageError(
            "the benchmark scripts live in the source checkout's benchmarks/ folder, which this "
            "installation does not have; clone the repository and `pip install -e .[bench]`"
        )
    return here


@click.command(cls=GuardedCommand, context_settings={"ignore_unknown_options": True},
               short_help="Run a benchmark (core, planner, experts, training or all).")
@click.argument("name", type=click.Choice([*SCRIPTS, "all"]))
@click.argument("script_args", nargs=-1, type=click.UNPROCESSED)
def bench(name: str, script_args: tuple[str, ...]) -> None:
    """Run benchmark NAME (core, planner, experts, training or all); extra arguments such as --quick
    or --json FILE go to the script. Figures are ratios against baselines run in the same process."""
    folder = benchmarks_dir()
    names = list(SCRIPTS) if name == "all" else [name]
    missing = [p for p in missing_packages(names) if not (p == "vmas" and "--no-vmas" in script_args)]
    if missing:
        raise CliError("missing packages", f"enclose bench {name}",
                       f"the baselines it compares with need {', '.join(missing)} (the bench extra)", EXTRA_HINT)
    status = 0
    for n in names:
        script = folder / SCRIPTS[n]
        if not script.is_file():
            click.echo(f"(benchmark {n}: {script.name} is missing)", err=True)
            status = 1
            continue
        click.echo(f"== {n}: {script.name} {' '.join(script_args)}")
        status = max(status, subprocess.call([sys.executable, str(script), *script_args]))
    sys.exit(status)
