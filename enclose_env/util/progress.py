"""Progress reporting for long commands: a tqdm bar on a terminal, plain lines in a log file.

Every long command of the project reports progress through :func:`progress_bar`. What it writes
depends on where the stream (stderr by default) goes:

* a terminal: a tqdm bar (carriage returns and cursor movement redraw it in place);
* anything else (a file, a pipe, a CI log): one plain line per report, never a carriage return or an
  escape sequence, e.g. ``[reproduce] Fig. 9 noise 40/120 tasks, 35 s``. A line is written at the
  first update, then at most every ``interval`` seconds, and once more at the end with the total;
* disabled (``enabled=False``, e.g. the commands' ``--no-progress``): nothing.

The object returned has the part of tqdm's interface the project uses (``update``, ``set_postfix``,
``set_postfix_str``, ``close``, iteration over ``iterable``, use as a context manager), so a caller
never needs to know which of the three it got.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any

#: seconds between two plain lines (the last one is always written)
LINE_INTERVAL_S = 10.0


def is_terminal(stream: IO[str] | None) -> bool:
    """Whether ``stream`` is an interactive terminal (False when it cannot tell)."""
    try:
        return bool(stream is not None and stream.isatty())
    except (AttributeError, ValueError):  # closed or not a real file
        return False


class LineProgress:
    """Progress as plain lines: ``[prefix] desc k/total unit, t s (postfix)``."""

    def __init__(self, total: int | None, desc: str, unit: str, stream: IO[str], interval: float,
                 prefix: str | None = None, iterable: Iterable | None = None) -> None:
        self.total, self.desc, self.unit, self.stream = total, desc, unit, stream
        self.interval = float(interval)
        self.prefix = prefix
        self.iterable = iterable
        self.n = 0
        self.postfix = ""
        self._t0 = time.perf_counter()
        self._last: float | None = None
        self._last_n: tuple[int, str] | None = None
        self._closed = False

    def line(self) -> str:
        count = f"{self.n}/{self.total}" if self.total is not None else f"{self.n}"
        head = f"[{self.prefix}] " if self.prefix else ""
        head += f"{self.desc} " if self.desc else ""
        text = f"{head}{count} {self.unit}{'s' if self.unit and (self.total or self.n) != 1 else ''}, "
        text += f"{time.perf_counter() - self._t0:.0f} s"
        if self.postfix:
            text += f" ({self.postfix})"
        return text.replace("\r", " ").replace("\x1b", " ")

    def _emit(self) -> None:
        try:
            print(self.line(), file=self.stream, flush=True)
        except (OSError, ValueError):  # the log went away: progress is not worth failing for
            pass
        self._last = time.perf_counter()
        self._last_n = (self.n, self.postfix)

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        now = time.perf_counter()
        if self._last is None or now - self._last >= self.interval:
            self._emit()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True, **kwargs: Any) -> None:
        items = dict(ordered_dict or {}, **kwargs)
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if (self.n or self.total) and self._last_n != (self.n, self.postfix):
                self._emit()

    def __iter__(self) -> Iterator:
        for x in self.iterable if self.iterable is not None else ():
            yield x
            self.update(1)
        self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class NoProgress:
    """Progress switched off: every method does nothing (iteration passes the iterable through)."""

    def __init__(self, iterable: Iterable | None = None) -> None:
        self.iterable = iterable
        self.n = 0

    def update(self, n: int = 1) -> None:
        self.n += int(n)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass

    def __iter__(self) -> Iterator:
        return iter(self.iterable if self.iterable is not None else ())

    def __enter__(self) -> NoProgress:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass


def progress_bar(total: int | None = None, desc: str = "", unit: str = "task", *, enabled: bool | None = True,
                 iterable: Iterable | None = None, stream: IO[str] | None = None, leave: bool = False,
                 interval: float = LINE_INTERVAL_S, prefix: str | None = None) -> Any:
    """A progress reporter over ``total`` steps (or over ``iterable``), see the module docstring.

    ``enabled``: False reports nothing; None reports only on a terminal (no lines in a log);
    True reports on a terminal as a bar and elsewhere as plain lines. ``stream``: where to write
    (default ``sys.stderr``). ``prefix``: the bracketed name in front of each plain line (e.g.
    ``"reproduce"``). ``leave``: keep the finished bar on the terminal."""
    out = sys.stderr if stream is None else stream
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    if enabled is False:
        return NoProgress(iterable)
    if is_terminal(out):
        from tqdm.auto import tqdm

        return tqdm(iterable, total=total, desc=f"{prefix}: {desc}" if prefix else desc, unit=unit, leave=leave,
                    file=out, dynamic_ncols=True)
    if enabled is None:
        return NoProgress(iterable)
    return LineProgress(total, desc, unit, out, interval, prefix, iterable)
