"""Heterogeneous-team benchmark: the core's step (N = 5, camera sensing) for a team with per-robot
half-angles, camera offsets and speed limits, against the same config with one camera model and one
set of limits, in one process, at B = 1 and B = 4096.

Goal: per-robot values cost nothing measurable (ratio <= 1.05): the kernel reads every robot's values
from its per-robot constants whether or not they differ. Timings interleave the contenders in rounds
and keep each one's median; ``--clock thread`` (default) times the calling thread's CPU time, which
other processes on a shared machine do not inflate. Usage:
``python benchmarks/bench_hetero.py [--rounds 9] [--clock thread|wall] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench_obstacles import make_step as _obstacle_step  # noqa: E402

from enclose_env import EnvConfig  # noqa: E402

GOAL = 1.05
MIXED = {"fov_half_angle": tuple(math.radians(b) for b in (20.0, 30.0, 45.0, 30.0, 30.0)),
         "camera_offset": (0.0, 0.0, 0.0, math.radians(10.0), 0.0),
         "max_speed": (1.5, 1.5, 2.0, 1.5, 1.2), "max_turn_rate": (1.0, 0.8, 1.0, 1.2, 1.0)}


def make_step(cfg: EnvConfig, batch: int):
    """The same near-formation stepping loop as bench_obstacles (one of each), its step alone."""
    return _obstacle_step(cfg, batch)[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--clock", choices=("thread", "wall"), default="thread")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    clock = time.thread_time if args.clock == "thread" else time.perf_counter
    base = EnvConfig(horizon=400)
    out = {}
    for batch, steps in ((1, 2000), (4096, 20)):
        contenders = {"one camera model": make_step(base, batch), "mixed team": make_step(base.replace(**MIXED), batch)}
        times: dict[str, list[float]] = {k: [] for k in contenders}
        for _ in range(args.rounds):
            for k, fn in contenders.items():
                t0 = clock()
                for _ in range(steps):
                    fn()
                times[k].append((clock() - t0) / steps)
        med = {k: statistics.median(v) for k, v in times.items()}
        ratio = med["mixed team"] / med["one camera model"]
        out[batch] = {"us_per_step": {k: v * 1e6 for k, v in med.items()}, "ratio": ratio}
        for k, v in med.items():
            print(f"B = {batch:>4} {k:>17}: {v * 1e6:9.1f} us/step ({args.clock} clock)")
        print(f"B = {batch:>4} ratio {ratio:.3f} (goal <= {GOAL:g}): {'met' if ratio <= GOAL else 'MISSED'}")
    if args.json:
        Path(args.json).write_text(json.dumps({"clock": args.clock, "goal": GOAL, "batches": out}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
