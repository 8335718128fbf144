"""Options shared by the commands: per-robot values, the target given by name or by a CSV, and the
number of worker processes."""

from __future__ import annotations

import math

import click


class PerRobot(click.ParamType):
    """One number for the whole team or a comma-separated list of one number per robot (1..N), each
    in [lo, hi] (open ends where asked): a float or a tuple of floats. The count is checked against
    --n-robots once every option is known (:func:`_per_robot`)."""

    name = "X|X1,..,XN"

    def __init__(self, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open

    def convert(self, value, param, ctx):
        if isinstance(value, (float, int, tuple)):
            return value
        parts = [p.strip() for p in str(value).split(",")]
        out = []
        for p in parts:
            try:
                x = float(p)
            except ValueError:
                self.fail(f"{value!r}: {p!r} is not a number (give one value or one per robot, comma-separated)",
                          param, ctx)
            bad = (not math.isfinite(x) or (x <= self.lo if self.lo_open else x < self.lo)
                   or (x >= self.hi if self.hi_open else x > self.hi))
            if bad:
                rng = f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
                self.fail(f"{value!r}: {p} is outside the allowed range {rng}", param, ctx)
            out.append(x)
        return out[0] if len(out) == 1 else tuple(out)


def per_robot(value, n: int, option: str, scale: float = 1.0):
    """A PerRobot value times ``scale``, with a list's length checked against N (one-line error)."""
    if isinstance(value, tuple):
        if len(value) != n:
            raise click.BadParameter(
                f"{','.join(f'{x:g}' for x in value)} has {len(value)} values; give one value or "
                f"--n-robots = {n} (one per robot, robots 1..{n})", param_hint=option)
        return tuple(x * scale for x in value)
    return value * scale


def resolve_target(target: str | None, target_csv: str | None, default: str) -> str:
    """The target a command runs on: a CSV given means the ``csv`` target (``--target csv`` may say so
    too); ``--target csv`` without a file, or another ``--target`` beside a file, is a one-line usage
    error; neither gives ``default`` (the paper's ellipse, or the scene's target)."""
    if target_csv is not None:
        if target not in (None, "csv"):
            raise click.UsageError(f"--target {target} contradicts --target-csv {target_csv}: a CSV file "
                                   "means the target 'csv'; give one of the two")
        return "csv"
    if target == "csv":
        raise click.BadParameter("'csv' needs the profile file: add --target-csv FILE", param_hint="--target")
    return target if target is not None else default


def _check_workers(ctx, param, value):
    if value is None:
        return None
    from enclose_env.util.budget import MemoryBudgetError, check_workers

    try:
        return check_workers(int(value))
    except MemoryBudgetError as exc:
        raise click.BadParameter(str(exc), ctx=ctx, param=param) from None


def workers_option(default: int | None = None,
                   help: str = "worker processes (default: every core); results do not depend on it",
                   show_default: bool = False):
    """The ``--workers N`` option of every command with a process pool: N >= 1, at most
    :func:`enclose_env.util.budget.max_workers` (2 per core, and what the memory limit holds at about
    128 MiB a worker), else a one-line usage error (exit 2)."""
    return click.option("--workers", type=click.IntRange(min=1), default=default, show_default=show_default,
                        callback=_check_workers, help=help)
