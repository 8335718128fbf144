"""Wall and CPU time of ``enclose reproduce``, per stage, with the load average.

Runs :func:`baselines.figures.paper.reproduce_all` (what ``enclose reproduce OUTDIR`` runs) into a
temporary folder, or ``--out``, and prints per stage (Fig. 3, Fig. 4-8, Fig. 9, Fig. 10, the
latency study, the corridor) the wall time and the CPU time (user + system of this process and of
its worker processes), then the totals and the load average before and after (``os.getloadavg``:
wall time grows with the load of the machine, CPU time does not).

    python benchmarks/bench_reproduce.py                  # the full run, --workers at its default
    python benchmarks/bench_reproduce.py --quick          # the reduced set of --quick
    python benchmarks/bench_reproduce.py --json t.json    # also the numbers as JSON
    python benchmarks/bench_reproduce.py --markdown docs/results/reproduce_timing.md

``--markdown`` writes the table to a file. ``--write-docs`` stores the numbers as
``docs/results/reproduce_full.json`` (or ``reproduce_quick.json`` with ``--quick``) and rewrites the
blocks of docs/performance.md and docs/figures.md made from them (between ``<!-- reproduce-timing:... -->``
markers), so the pages state what was measured, with the command and the load average;
``tests/house/test_docs_timing.py`` checks the pages against the stored numbers.
Stages whose CPU time comes from one helper process (Fig. 3, 4-8 and the corridor run in one more
process beside the sweeps when there are two or more workers) overlap the sweeps in wall time: the
stages' wall times then add up to more than the total.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from baselines.figures.paper import STAGES, reproduce_all  # noqa: E402

NAMES = {"fig3": "Fig. 3", "fig4_8": "Fig. 4-8", "fig9": "Fig. 9 (noise, margin search)", "fig10": "Fig. 10 (delay)",
         "latency": "latency study", "corridor": "corridor"}


def _cpu() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def measure(out: str | None, quick: bool, workers: int | None) -> dict:
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), _cpu()
    with tempfile.TemporaryDirectory(prefix="bench-reproduce-") as tmp:
        res = reproduce_all(out or tmp, quick=quick, workers=workers)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    return {"quick": quick, "workers": workers if workers is not None else os.cpu_count(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "stages": {k: {"wall_s": res["timings"][k], "cpu_s": res["cpu_times"][k]} for k in STAGES},
            "wall_s": wall, "cpu_s": cpu, "load_before": list(load0), "load_after": list(os.getloadavg())}


def markdown(r: dict, command: str) -> str:
    load = ", ".join(f"{x:.2f}" for x in r["load_before"]) + " before; " + ", ".join(f"{x:.2f}" for x in r["load_after"])
    lines = [f"Measured with `{command}` ({'reduced set' if r['quick'] else 'full run'}, {r['workers']} workers, "
             f"{r['cpu_count']} cores, Python {r['python']}); load average (1, 5, 15 min) {load} after.", "",
             "| stage | wall (s) | CPU (s) |", "| --- | --- | --- |"]
    for k, v in r["stages"].items():
        lines.append(f"| {NAMES[k]} | {v['wall_s']:.1f} | {v['cpu_s']:.1f} |")
    lines.append(f"| **total** | **{r['wall_s']:.1f}** | **{r['cpu_s']:.1f}** |")
    return "\n".join(lines) + "\n"


def _clock(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    return f"{m} min {sec} s" if m else f"{sec} s"


def _load(r: dict) -> str:
    return f"{max(r['load_before'][0], r['load_after'][0]):.1f}"


def summary(full: dict, quick: dict) -> str:
    """One sentence on what ``enclose reproduce`` and ``--quick`` took (docs/figures.md)."""
    return (f"`enclose reproduce` took {_clock(full['wall_s'])} of wall time and {_clock(full['cpu_s'])} of CPU time "
            f"on {full['cpu_count']} cores at a load average of up to {_load(full)} (other jobs running); `--quick` "
            f"took {_clock(quick['wall_s'])} ({_clock(quick['cpu_s'])} of CPU, load up to {_load(quick)}). "
            "Wall time shrinks on an idle machine, CPU time does not; "
            "`python benchmarks/bench_reproduce.py [--quick]` measures both, per figure.")


RESULTS = ROOT / "docs" / "results"


def blocks() -> dict[str, tuple[str, str]]:
    """marker -> (page, text) of every generated block, from the stored numbers."""
    full = json.loads((RESULTS / "reproduce_full.json").read_text())
    quick = json.loads((RESULTS / "reproduce_quick.json").read_text())
    return {"reproduce-timing:full": ("docs/performance.md", markdown(full, full["command"])),
            "reproduce-timing:quick": ("docs/performance.md", markdown(quick, quick["command"])),
            "reproduce-timing:summary": ("docs/figures.md", summary(full, quick) + "\n")}


def render(page_text: str, marker: str, text: str) -> str:
    """``page_text`` with the block between ``<!-- marker -->`` and ``<!-- /marker -->`` set to ``text``."""
    start, end = f"<!-- {marker} -->\n", f"<!-- /{marker} -->"
    a = page_text.index(start) + len(start)
    b = page_text.index(end, a)
    return page_text[:a] + text + page_text[b:]


def write_docs() -> None:
    for marker, (page, text) in blocks().items():
        path = ROOT / page
        path.write_text(render(path.read_text(), marker, text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the reduced set of enclose reproduce --quick")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: every core)")
    ap.add_argument("--out", default=None, help="keep the figures in this folder (default: a temporary one)")
    ap.add_argument("--json", default=None, help="also write the numbers as JSON to this file")
    ap.add_argument("--markdown", default=None, help="also write the markdown table to this file")
    ap.add_argument("--write-docs", action="store_true",
                    help="store the numbers in docs/results/ and rewrite the pages' blocks made from them")
    args = ap.parse_args(argv)
    r = measure(args.out, args.quick, args.workers)
    command = "python benchmarks/bench_reproduce.py" + (" --quick" if args.quick else "") + (
        f" --workers {args.workers}" if args.workers else "")
    r["command"] = command
    text = markdown(r, command)
    print(text, end="")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
    if args.markdown:
        Path(args.markdown).write_text(text)
    if args.write_docs:
        name = "reproduce_quick.json" if args.quick else "reproduce_full.json"
        (RESULTS / name).write_text(json.dumps(r, indent=2) + "\n")
        if (RESULTS / "reproduce_full.json").is_file() and (RESULTS / "reproduce_quick.json").is_file():
            write_docs()
    return 0


if __name__ == "__main__":
    sys.exit(main())
