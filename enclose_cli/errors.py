"""The CLI's one error boundary: an expected failure becomes one line on stderr and an exit status.

Every ``enclose`` subcommand runs inside :func:`error_boundary` (installed by the group in
:mod:`enclose_cli.main`). Expected failures print exactly one line

    error: <what> (<where>): <why>; <what to do>

and exit with status 2; an infeasible plan prints ``infeasible: <why>`` and exits with 3. Expected are:
our validation errors (ValueError: parameter, value, allowed range), files that cannot be read or
written (OSError: missing, permission, read-only, disk full), MemoryError, YAML syntax errors, CSV
fields over the csv module's limit, and model files that are not what they claim to be. Anything else
is a bug and keeps its traceback. ``enclose --debug ...`` or ``ENCLOSE_DEBUG=1`` shows the traceback
of expected failures too.

Output paths are checked before the work starts (:func:`check_writable`), so a run that would fail to
save its result fails at once instead of after the work.
"""

from __future__ import annotations

import csv
import errno
import os
import pickle
import sys
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import click

EXIT_ERROR = 2  #: bad input or an environment problem (file, disk, memory)
EXIT_INFEASIBLE = 3  #: the planner proved the requested formation infeasible
DEBUG_ENV = "ENCLOSE_DEBUG"


class CliError(Exception):
    """An expected failure with its four parts; printed as ``error: what (where): why; todo``."""

    def __init__(self, what: str, where: str, why: str, todo: str):
        super().__init__(f"{what} ({where}): {why}; {todo}")
        self.what, self.where, self.why, self.todo = what, where, why, todo


def debug_enabled(ctx: click.Context | None = None) -> bool:
    """True with ``enclose --debug`` or ENCLOSE_DEBUG set to anything but '', '0', 'false', 'no'."""
    if ctx is not None and (ctx.find_root().meta.get("enclose.debug")):
        return True
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _one_line(text: object) -> str:
    return " ".join(str(text).split()).rstrip(".")


def _is_infeasible(exc: BaseException) -> bool:
    # by name, so that the boundary never imports the planner (enclose simulate need not load it)
    return any(c.__name__ == "InfeasiblePlanError" for c in type(exc).__mro__)


def _yaml_error(exc: BaseException) -> bool:
    return any(c.__module__.startswith("yaml") and c.__name__ == "YAMLError" for c in type(exc).__mro__)


_OS_ADVICE = {
    errno.ENOSPC: ("no space left on the device", "free some space or write to another folder"),
    errno.EDQUOT: ("disk quota exceeded", "free some space or write to another folder"),
    errno.EROFS: ("the file system is read-only", "write to another folder"),
    errno.EACCES: ("permission denied", "check the permissions or write to another folder"),
    errno.EPERM: ("operation not permitted", "check the permissions or write to another folder"),
    errno.ENOENT: ("no such file or folder", "check the path"),
    errno.EISDIR: ("is a folder, not a file", "give a file name"),
    errno.ENOTDIR: ("a part of the path is not a folder", "check the path"),
    errno.ENAMETOOLONG: ("the file name is too long", "use a shorter path"),
}


def describe(exc: BaseException, where: str) -> tuple[str, int] | None:
    """The one-line message and exit status for an expected failure, or None for anything else (a bug).

    ``where``: the command (``enclose simulate``) used when the exception names no file."""
    if isinstance(exc, CliError):
        return f"error: {exc}", EXIT_ERROR
    if _is_infeasible(exc):
        return f"infeasible: {_one_line(exc)}", EXIT_INFEASIBLE
    if isinstance(exc, MemoryError):
        why = _one_line(exc) or "the run needs more memory than this machine has"
        return (f"error: out of memory ({where}): {why}; use fewer robots, envs or steps", EXIT_ERROR)
    if _yaml_error(exc):
        mark = getattr(exc, "problem_mark", None)
        place = where
        if mark is not None:
            name = getattr(mark, "name", "") or ""
            place = f"{name if not name.startswith('<') else where} line {mark.line + 1}, column {mark.column + 1}"
        why = _one_line(getattr(exc, "problem", None) or exc)
        return f"error: the YAML file is not valid YAML ({place}): {why}; fix the syntax", EXIT_ERROR
    if isinstance(exc, csv.Error):
        return (f"error: the CSV file cannot be read ({where}): {_one_line(exc)}; a target CSV holds one "
                "number per field (header t,v,omega)", EXIT_ERROR)
    if isinstance(exc, (zipfile.BadZipFile, pickle.UnpicklingError)):
        return (f"error: the model file is damaged or not a model ({where}): {_one_line(exc)}; give a model "
                "written by `enclose train`", EXIT_ERROR)
    if isinstance(exc, OSError):
        path = exc.filename if exc.filename is not None else where
        why, todo = _OS_ADVICE.get(exc.errno, (_one_line(exc.strerror or exc), "check the path and try again"))
        what = ("cannot write" if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS)
                else "file not found" if isinstance(exc, FileNotFoundError) else "file problem")
        if exc.errno is None and exc.filename is None:  # raised with a message of ours, no errno
            why, todo = _one_line(exc), "check the path"
        return f"error: {what} ({path}): {why}; {todo}", EXIT_ERROR
    if isinstance(exc, ValueError):  # our validation: the message names the parameter, value and range
        why = _one_line(exc)
        todo = "" if "; " in why else "; change that value (see --help)"  # most messages carry their remedy
        return f"error: invalid input ({where}): {why}{todo}", EXIT_ERROR
    return None


def usage_error_line(exc: click.ClickException, fallback_where: str = "enclose") -> str:
    """One line for click's own errors (unknown option, value out of range, missing argument).
    ``fallback_where``: the command the arguments named, for errors click raises without a context
    (an option given too few values)."""
    ctx = getattr(exc, "ctx", None)
    where = ctx.command_path if ctx is not None else fallback_where
    if not isinstance(exc, click.UsageError):
        return f"error: {where}: {_one_line(exc.format_message())}"
    return f"error: invalid arguments ({where}): {_one_line(exc.format_message())}; see '{where} --help'"


@contextmanager
def error_boundary(ctx: click.Context) -> Iterator[None]:
    """Turn expected failures raised inside into one line and an exit status (see the module doc)."""
    try:
        yield
    except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit, KeyboardInterrupt, BrokenPipeError):
        raise  # a closed pipe (output piped into `head`) is not a failure of the command
    except Exception as exc:
        path = ctx.command_path.split()
        if not path or path[0] != "enclose":  # a command invoked on its own (tests, embedding)
            path = ["enclose", *path[1:]] if path and path[0] in ("main", "cli") else ["enclose", *path]
        if isinstance(ctx.command, click.Group) and ctx.invoked_subcommand:
            path.append(ctx.invoked_subcommand)
        where = " ".join(path)
        found = describe(exc, where)
        if found is None or debug_enabled(ctx):
            raise
        message, code = found
        click.echo(message, err=True)
        sys.exit(code)


class GuardedCommand(click.Command):
    """A command that applies the error boundary itself, so it behaves the same when invoked on its own."""

    def invoke(self, ctx: click.Context):
        with error_boundary(ctx):
            return super().invoke(ctx)


class GuardedGroup(click.Group):
    """A group (and, by default, its subcommands) under the error boundary."""

    command_class = GuardedCommand

    def invoke(self, ctx: click.Context):
        with error_boundary(ctx):
            return super().invoke(ctx)


def check_writable(path: str | os.PathLike | None, option: str, *, folder: bool = False) -> Path | None:
    """Check before the work starts that ``path`` (a file, or with ``folder`` a folder) can be written:
    its nearest existing parent is a writable folder, found by creating and removing a probe file there
    (which catches read-only mounts and permissions alike). Raises :class:`CliError` naming ``option``."""
    if path is None:
        return None
    p = Path(path)
    if not folder and p.is_dir():
        raise CliError("cannot write", str(p), f"{option} names a folder, not a file", "give a file name")
    if folder and p.exists() and not p.is_dir():
        raise CliError("cannot write", str(p), f"{option} names a file, not a folder", "give a folder")
    base = p if folder else p.parent
    probe_dir = base
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise CliError("cannot write", str(p), f"{probe_dir} is a file, not a folder", f"choose another {option}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".enclose-probe-", dir=probe_dir)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        why, _ = _OS_ADVICE.get(exc.errno, (_one_line(exc.strerror or exc), ""))
        raise CliError("cannot write", str(p), why, f"choose another {option}") from exc
    if p.exists() and not folder and not os.access(p, os.W_OK):
        raise CliError("cannot write", str(p), "the file exists and is read-only", f"choose another {option}")
    return p
