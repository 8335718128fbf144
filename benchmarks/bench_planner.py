"""Planner timings on the paper scenario (T = 2001 samples, N = 5 robots, beta = 30 deg, d_0 = 5 m).

Each strategy is timed with ``make_plan`` (median of repeats, wall clock), next to a baseline run in
the same process: one ``compute_references`` call (eq. 9-13) on the same grid for a rigid formation.
Ratios to that baseline are what to compare between machines; the goals are absolute
(A and C <= 10 ms, B, D and combined <= 0.1 s).

    python benchmarks/bench_planner.py [--repeats 7] [--json]
    python benchmarks/bench_planner.py --validate   # FOV sweep between samples (a few minutes)
    python benchmarks/bench_planner.py --bank 200   # angle strategies on a bank of random targets

``--validate`` plans every strategy on 9 targets (paper ellipse, figure-eight, circle, 6 seeded
random ones) x N in {3, 5, 7} x d_0 in {3, 5, 7} m x (beta, R) in {(20 deg, 0), (30 deg, 0.3 m),
(45 deg, 0)} and checks each feasible plan's references on a grid 4 times finer than the samples
(not aligned with them) with the camera geometry: it prints how many plans exceed the usable FOV.

``--bank K`` plans the angle strategies on the first K targets of :func:`baselines.target_bank.bank_target`
(60 s, dt = 0.1 s, two-sided, left-only and right-only curvature) for N = 5, beta = 30 deg and
d_0 in {4, 6, 8} m, and counts per robot where constant angles (C) exist and where each other angle
strategy fails although C exists for that robot (Section IV-D promises none).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import numpy as np

from baselines.strategies import ONLINE, STRATEGIES, make_plan
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import paper_ellipse

GOALS_S = {"constant-scale": 0.010, "constant-angles": 0.010, "variable-scale": 0.1, "variable-angles": 0.1,
           "combined": 0.1, "reachable-angles": 0.2}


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


def validate() -> dict:
    """The FOV sweep of ``--validate``; returns counts per (strategy, outcome) and the worst excess (rad)."""
    import collections

    from baselines.strategies import InfeasiblePlanError
    from enclose_env.geometry import camera_angles
    from enclose_env.references import projection_angle
    from enclose_env.target import circle, figure_eight, smooth_random

    targets = [("ellipse", paper_ellipse()), ("figure-eight", figure_eight()), ("circle", circle(radius=8.0))]
    targets += [(f"random{s}", smooth_random(np.random.default_rng(s), duration=100.0, kappa_max=math.pi / 12))
                for s in range(6)]
    counts: collections.Counter = collections.Counter()
    worst = -math.inf
    for _, tg in targets:
        tt = np.linspace(tg.t[0], tg.t[-1], 4 * tg.t.size + 7)
        st = tg.evaluate(tt)
        for n in (3, 5, 7):
            th0 = default_formation_angles(n)
            for d0 in (3.0, 5.0, 7.0):
                for beta_deg, R in ((20.0, 0.0), (30.0, 0.3), (45.0, 0.0)):
                    for s in STRATEGIES:
                        try:
                            p = make_plan(s, tg, formation_radii=d0, formation_angles=th0,
                                          fov_half_angle=math.radians(beta_deg), target_radius=R)
                        except InfeasiblePlanError:
                            counts[(s, "infeasible")] += 1
                            continue
                        r, f = p.references(tg, tt), p.formation(tt)
                        b = projection_angle(st.x[:, None] - r.x, st.y[:, None] - r.y, r.phi, camera_angles(th0))
                        usable = math.radians(beta_deg) - (np.arcsin(R / f.d) if R > 0 else 0.0)
                        excess = float(np.max(np.abs(b) - usable))
                        worst = max(worst, excess)
                        counts[(s, "inside" if excess <= 1e-9 else "OUTSIDE")] += 1
    return {"counts": {f"{k[0]}:{k[1]}": v for k, v in sorted(counts.items())}, "worst_excess_rad": worst}


def bank(n_targets: int, d0s=(4.0, 6.0, 8.0), strategies=("variable-angles", "combined")) -> dict:
    """The ``--bank`` study; returns counts per d_0."""
    from baselines.strategies import InfeasiblePlanError
    from baselines.target_bank import bank_target

    th0 = default_formation_angles(5)
    out = {}
    for d0 in d0s:
        row = {"targets": n_targets, "robots": 5 * n_targets, "C_feasible_robots": 0}
        row.update({f"{s}_fails_where_C_exists": 0 for s in strategies})
        row.update({f"{s}_failed_robots": 0 for s in strategies})
        for k in range(n_targets):
            tg = bank_target(k)
            kw = dict(formation_radii=d0, formation_angles=th0, fov_half_angle=math.radians(30.0))
            failed = {}
            for s in ("constant-angles",) + tuple(strategies):
                try:
                    make_plan(s, tg, **kw)
                    failed[s] = set()
                except InfeasiblePlanError as exc:
                    failed[s] = set(exc.robots) if exc.robots else set(range(5))
            c_ok = set(range(5)) - failed["constant-angles"]
            row["C_feasible_robots"] += len(c_ok)
            for s in strategies:
                row[f"{s}_failed_robots"] += len(failed[s])
                row[f"{s}_fails_where_C_exists"] += len(failed[s] & c_ok)
        out[f"{d0:g}"] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print the raw figures as one JSON line")
    ap.add_argument("--validate", action="store_true", help="run the FOV sweep between samples instead")
    ap.add_argument("--bank", type=int, default=0, metavar="K", help="run the bank study on K targets instead")
    args = ap.parse_args()
    if args.bank:
        res = bank(args.bank)
        if args.json:
            print(json.dumps(res))
            return
        for d0, row in res.items():
            print(f"d_0 = {d0} m: " + ", ".join(f"{k} {v}" for k, v in row.items()))
        return
    if args.validate:
        res = validate()
        if args.json:
            print(json.dumps(res))
            return
        for k, v in res["counts"].items():
            print(f"{k:<30}{v:>6}")
        print(f"largest |beta| - usable beta over all feasible plans: {res['worst_excess_rad']:.3g} rad")
        return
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
