"""Target velocity profiles from files: the CSV format (header ``t,v,omega``) and the physical limits
every profile is checked against (:data:`PROFILE_RANGES`, :func:`check_profile_range`).

This module reads columns only; :func:`enclose_env.target.from_csv` turns them into a
:class:`~enclose_env.target.TargetMotion` (so the import points one way: target -> target_csv).
"""

from __future__ import annotations

import csv
import math
import warnings
from array import array
from pathlib import Path

import numpy as np

#: the physically meaningful range of a target profile (a fast car, a drone): values outside are
#: refused by :func:`from_csv` and by the planner, since the planner's formulas (eq. 9-28) lose all
#: precision long before float64 overflows (v = 1e300 m/s, t = 1e300 s)
PROFILE_RANGES = {
    "t": (-1e7, 1e7),  # s, absolute times
    "v": (-100.0, 100.0),  # m/s
    "omega": (-2 * math.pi, 2 * math.pi),  # rad/s: at most one turn per second
}
#: longest time span (s), shortest step between samples (s) and most samples of a profile
PROFILE_MAX_SPAN = 1e6
PROFILE_MIN_STEP = 1e-4
PROFILE_MAX_SAMPLES = 2_000_000
#: the longest line of a target CSV, bytes (a row is three numbers: a few dozen bytes); longer lines are
#: refused while streaming, before any parser sees them, so that no line is ever held whole in memory
MAX_LINE_BYTES = 1 << 20
#: the file is streamed in chunks of this many bytes to find its longest line
_SCAN_CHUNK = 1 << 20
_UNITS = {"t": "s", "v": "m/s", "omega": "rad/s"}
_CSV_COLS = ("t", "v", "omega")


def _range_error(col: str, val: float, where: str) -> ValueError:
    lo, hi = PROFILE_RANGES[col]
    return ValueError(f"{where}column {col!r} = {val!r} is outside the allowed range [{lo:g}, {hi:g}] {_UNITS[col]}")


def check_profile_range(t, v, omega, where: str = "") -> None:
    """ValueError (naming the column, the value and the allowed range) unless the profile lies in
    :data:`PROFILE_RANGES`, spans at most PROFILE_MAX_SPAN s with steps of at least
    PROFILE_MIN_STEP s and has at most PROFILE_MAX_SAMPLES samples. ``where`` prefixes the message."""
    t, v, omega = (np.asarray(x, dtype=float) for x in (t, v, omega))
    if t.size > PROFILE_MAX_SAMPLES:
        raise ValueError(f"{where}{t.size} samples are more than the allowed {PROFILE_MAX_SAMPLES}")
    for col, arr in (("t", t), ("v", v), ("omega", omega)):
        lo, hi = PROFILE_RANGES[col]
        bad = np.flatnonzero(~((arr >= lo) & (arr <= hi)))
        if bad.size:
            raise _range_error(col, float(arr[bad[0]]), where)
    if t.size >= 2:
        span = float(t[-1] - t[0])
        if span > PROFILE_MAX_SPAN:
            raise ValueError(f"{where}column 't' spans {span:g} s, more than the allowed {PROFILE_MAX_SPAN:g} s")
        step = float(np.min(np.diff(t)))
        if step < PROFILE_MIN_STEP:
            raise ValueError(f"{where}column 't' has a step of {step:g} s, less than the allowed {PROFILE_MIN_STEP:g} s")


def csv_where(path: Path) -> str:
    """How messages name the file ``path``."""
    return f"target CSV {str(path)!r}"


def _csv_error(exc: csv.Error) -> str:
    if "field limit" in str(exc):
        return f"{exc}: no number of a profile is that long"
    return str(exc)


def check_line_lengths(path: Path, limit: int = MAX_LINE_BYTES) -> None:
    """ValueError naming the 1-based line when a line of the file (its bytes up to ``\\n``) is longer than
    ``limit`` bytes. The file is read in bounded chunks (memory: one chunk), and only the newlines at
    each chunk's ends are looked at (``find``/``rfind``: C speed, about 1 % of the parse), since a line
    that fits in a chunk is no longer than the chunk; the line number is counted only for the message."""
    chunk_size = min(limit, _SCAN_CHUNK)
    run = 0  # bytes of the current line so far
    offset = 0  # bytes before the current chunk
    with path.open("rb") as fh:
        while True:
            chunk = fh.read(chunk_size)
            if not chunk:
                return
            first = chunk.find(b"\n")
            if first < 0:
                run += len(chunk)
                if run > limit:
                    start = offset + len(chunk) - run  # where the long line begins
                    break
            elif run + first > limit:
                start = offset - run
                break
            else:
                run = len(chunk) - chunk.rfind(b"\n") - 1
            offset += len(chunk)
        # count the newlines before the long line (bounded chunks again)
        lines = 0
        fh.seek(0)
        while fh.tell() < start:
            lines += fh.read(min(_SCAN_CHUNK, start - fh.tell())).count(b"\n")
    raise ValueError(
        f"{csv_where(path)} line {lines + 1} is longer than the allowed {limit} bytes (a row holds three numbers); "
        "is it a target CSV?"
    )


def _read_header(path: Path) -> tuple[list[str], int]:
    """The stripped header fields and the number of physical lines they span."""
    with path.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader, [])]
        return header, reader.line_num


def _scan_rows(path: Path, cols: tuple[int, int, int], skip: int):
    """The slow, exact path: parse row by row with the csv module, raising the first bad row's error
    with its 1-based line number; returns (t, v, omega) in ``array('d')`` columns (24 B a row) when every
    row is good. Used when the C parser refuses the file, and to find the line of a bad value."""
    where = csv_where(path)
    out = (array("d"), array("d"), array("d"))
    prev_t = None
    with path.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        for _ in range(skip):
            next(reader, None)
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                raise ValueError(f"{where} line {reader.line_num}: {_csv_error(exc)}") from exc
            if not row:  # blank lines carry no sample (the C parser skips them too)
                continue
            line = reader.line_num
            vals = []
            for col, j in zip(_CSV_COLS, cols):
                raw = row[j] if j < len(row) else None
                try:
                    val = float(raw)
                except (TypeError, ValueError):
                    raise ValueError(f"{where} line {line}: column {col!r} is not a number ({raw!r})") from None
                if not math.isfinite(val):
                    raise ValueError(f"{where} line {line}: column {col!r} must be finite, got {raw!r}")
                lo, hi = PROFILE_RANGES[col]
                if not lo <= val <= hi:
                    raise _range_error(col, val, f"{where} line {line}: ")
                vals.append(val)
            if prev_t is not None and vals[0] <= prev_t:
                raise ValueError(
                    f"{where} line {line}: t = {vals[0]!r} is not greater than the previous row's "
                    f"t = {prev_t!r} (time must be strictly increasing)"
                )
            prev_t = vals[0]
            for a, x in zip(out, vals):
                a.append(x)
            if len(out[0]) > PROFILE_MAX_SAMPLES:  # memory bounded before the arrays are built
                raise ValueError(f"{where} has more than the allowed {PROFILE_MAX_SAMPLES} rows")
    return tuple(np.frombuffer(a, dtype=float) if len(a) else np.zeros(0) for a in out)


def load_columns(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, v, omega) of a target CSV, validated row by row (see :func:`from_csv`).

    A line longer than MAX_LINE_BYTES is refused first, while streaming the file in bounded chunks
    (:func:`check_line_lengths`). numpy's C reader (``np.loadtxt``) then parses the file at C speed into
    one (rows, 3) array, at most PROFILE_MAX_SAMPLES + 1 rows (so memory is bounded by the limit, not by
    the file); any file it refuses, and any row that fails a check, is re-scanned by the csv module to
    name the line.
    """
    path = Path(path)
    where = csv_where(path)
    if not path.is_file():
        raise ValueError(f"{where} does not exist")
    check_line_lengths(path)  # no parser below ever holds more than MAX_LINE_BYTES of a line
    try:
        header, skip = _read_header(path)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where} is not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8 CSV") from None
    except csv.Error as exc:
        raise ValueError(f"{where} line 1: {_csv_error(exc)}") from exc
    missing = [c for c in _CSV_COLS if c not in header]
    if missing:
        raise ValueError(
            f"{where} lacks column(s) {missing}; the header must contain t,v,omega (got {header[:20]})"
        )
    cols = tuple(header.index(c) for c in _CSV_COLS)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "no data" / blank-line notes: counted below
            arr = np.loadtxt(fh, delimiter=",", usecols=cols, skiprows=skip, max_rows=PROFILE_MAX_SAMPLES + 1,
                             comments=None, quotechar='"', dtype=float, ndmin=2)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where} is not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8 CSV") from None
    except ValueError:  # not a number, a short row, ...: the exact scan names the line
        return _scan_rows(path, cols, skip)
    if arr.shape[0] > PROFILE_MAX_SAMPLES:
        raise ValueError(f"{where} has more than the allowed {PROFILE_MAX_SAMPLES} rows")
    t, v, w = (np.ascontiguousarray(arr[:, k]) for k in range(3))
    del arr
    ok = np.isfinite(t) & np.isfinite(v) & np.isfinite(w)
    for col, x in zip(_CSV_COLS, (t, v, w)):
        lo, hi = PROFILE_RANGES[col]
        ok &= (x >= lo) & (x <= hi)
    ok[1:] &= t[1:] > t[:-1]
    if not ok.all():
        return _scan_rows(path, cols, skip)  # raises with the line of the first bad row
    return t, v, w
