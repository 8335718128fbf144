"""Target CSV loader: rows per second and peak memory against the file size.

Each measurement runs in a fresh interpreter (so its peak resident set, ``ru_maxrss``, belongs to that
load alone) and subtracts the interpreter's own peak after the imports (its baseline). Reported:

- ``parse``: :func:`enclose_env.target_csv.load_columns` (C parse, row checks) -> t, v, omega;
- ``from_csv``: the whole load, the TargetMotion (8 float64 columns, 64 B a row) included;
- ``refuse``: a file over PROFILE_MAX_SAMPLES rows, refused without reading past the limit.

Goals (reliability): parse peak <= 4x the file size above the baseline and >= 1 M rows/s.

    python benchmarks/bench_csv.py [--rows 2000000] [--big-rows 10000000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
import numpy as np
from enclose_env import target as tg
from enclose_env import target_csv
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
mode, path = sys.argv[1], sys.argv[2]
t0 = time.perf_counter()
err = None
try:
    if mode == "parse":
        n = target_csv.load_columns(path)[0].size
    else:
        n = tg.from_csv(path).t.size
except ValueError as exc:
    n, err = 0, str(exc)
wall = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"rows": n, "wall_s": wall, "base": base, "peak": peak, "error": err}))
"""


def write_csv(path: Path, rows: int, seed: int = 0) -> None:
    """A smooth profile at 1 ms steps written with 6 significant digits (about 25 B a row)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    with path.open("w") as fh:
        fh.write("t,v,omega\n")
        chunk = 1_000_000
        for start in range(0, rows, chunk):
            k = np.arange(start, min(rows, start + chunk))
            t = k * 1e-3
            v = 0.5 + 0.3 * np.sin(1e-4 * k) + 1e-3 * rng.standard_normal(k.size)
            w = 0.05 * np.cos(2e-4 * k)
            np.savetxt(fh, np.column_stack([t, v, w]), fmt="%.10g,%.6g,%.6g")


def measure(mode: str, path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, mode, str(path)], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    size = path.stat().st_size
    r.update(mode=mode, file_mb=size / 1e6, rows_per_s=r["rows"] / r["wall_s"] if r["rows"] else None,
             peak_over_base_mb=(r["peak"] - r["base"]) / 1e6, ratio=(r["peak"] - r["base"]) / size)
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=2_000_000, help="rows of the loadable file (limit 2e6)")
    ap.add_argument("--big-rows", type=int, default=10_000_000, help="rows of the refused file (0: skip)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        files = [("parse", args.rows), ("from_csv", args.rows)]
        if args.big_rows:
            files.append(("refuse", args.big_rows))
        paths = {}
        for mode, rows in files:
            if rows not in paths:
                paths[rows] = Path(d) / f"target_{rows}.csv"
                write_csv(paths[rows], rows)
        print(f"{'mode':9s} {'rows':>9s} {'file MB':>8s} {'s':>7s} {'rows/s':>10s} {'peak-base MB':>12s} {'x file':>7s}")
        for mode, rows in files:
            r = measure("parse" if mode == "parse" else "from_csv", paths[rows])
            rps = f"{r['rows_per_s']:.3g}" if r["rows_per_s"] else "-"
            print(f"{mode:9s} {rows:9d} {r['file_mb']:8.1f} {r['wall_s']:7.2f} {rps:>10s} "
                  f"{r['peak_over_base_mb']:12.1f} {r['ratio']:7.2f}" + (f"  ({r['error'][-70:]})" if r["error"] else ""))
    print(f"load: {os.getloadavg()[0]:.2f} (1-min load average), {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
