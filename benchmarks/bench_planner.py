"""Planner timings on the paper scenario (T = 2001 samples, N = 5 robots, beta = 30 deg, d_0 = 5 m).

Each strategy is timed with ``make_plan`` (median of repeats, wall clock), next to a baseline run in
the same process: one ``compute_references`` call (eq. 9-13) on the same grid for a rigid formation.
Ratios to that baseline are what to compare between machines; the goals are absolute
(A and C <= 10 ms, B, D and combined <= 0.1 s).

    python benchmarks/bench_planner.py [--repeats 7] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

from baselines.strategies import ONLINE, STRATEGIES, make_plan
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import paper_ellipse

GOALS_S = {"constant-scale": 0.010, "constant-angles": 0.010, "variable-scale": 0.1, "variable-angles": 0.1,
           "combined": 0.1}


def _median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    fn()  # warm-up (imports, caches)
    ts = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return statistics.median(ts)


def run(repeats: int = 7) -> dict:
    target = paper_ellipse()
    th0 = default_formation_angles(5)
    kw = dict(formation_radii=5.0, formation_angles=th0, fov_half_angle=math.radians(30.0))
    st = target.knots_state()
    f = FormationState.constant(5.0, th0, target.t.size)
    base = _median_time(lambda: compute_references(st, f, th0), max(repeats, 21))
    rows, cpu = {}, {}
    for s in STRATEGIES:
        reps = repeats * 5 if ONLINE[s] else repeats
        rows[s] = _median_time(lambda s=s: make_plan(s, target, **kw), reps)
        # process CPU time: less sensitive than wall time to other jobs on a shared machine
        cpu[s] = _median_time(lambda s=s: make_plan(s, target, **kw), reps, time.process_time)
    return {"T": int(target.t.size), "N": 5, "baseline_s": base, "strategies_s": rows, "cpu_s": cpu,
            "load_average_1min": os.getloadavg()[0], "cpu_count": os.cpu_count()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print the raw figures as one JSON line")
    args = ap.parse_args()
    res = run(args.repeats)
    if args.json:
        print(json.dumps(res))
        return
    base = res["baseline_s"]
    print(f"paper scenario: T = {res['T']}, N = {res['N']}; baseline compute_references = {base * 1e3:.2f} ms; "
          f"load average {res['load_average_1min']:.2f} on {res['cpu_count']} CPUs")
    print(f"{'strategy':<17}{'online':<8}{'median ms':>10}{'cpu ms':>8}{'x baseline':>12}{'goal ms':>9}  ok")
    for s, v in res["strategies_s"].items():
        goal = GOALS_S[s]
        print(f"{s:<17}{'yes' if ONLINE[s] else 'no':<8}{v * 1e3:>10.1f}{res['cpu_s'][s] * 1e3:>8.1f}"
              f"{v / base:>12.1f}{goal * 1e3:>9.0f}  {'yes' if v <= goal else 'NO'}")


if __name__ == "__main__":
    main()
