"""reachable-angles against strategies C and D: a bank of seeded random targets, and the paper's timing.

Bank: ``--n`` seeded targets (``smooth_random(default_rng(seed), duration, kappa_max)``), N = 5
robots, d_0 = 5 m, beta = 30 deg. Every robot is planned on its own by constant-angles (C),
variable-angles (D) and reachable-angles (R); it prints for how many robots each fails, for how many
D fails and R succeeds, how R's failures split into proven (the outer reachable set empties) and
undecided, and any robot where C or D succeeds and R fails (there should be none). Each R plan is
checked on the grid 4x finer with enclose_env.references.

Timing: the paper scenario (T = 2001, N = 5), median of repeats, R next to D in the same process
(goal: R <= 0.2 s).

    python benchmarks/bench_reachable.py [--n 200] [--duration 60] [--kappa-max 0.2] [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import numpy as np
from tqdm import tqdm

from baselines import constraints as C
from baselines import reachability as RA
from baselines.constraints import InfeasiblePlanError
from baselines.strategies import make_plan
from enclose_env.geometry import default_formation_angles
from enclose_env.references import compute_references
from enclose_env.target import paper_ellipse, smooth_random

BETA = math.radians(30.0)
D0 = 5.0


def _ok(strategy: str, target, th0: float) -> bool:
    try:
        make_plan(strategy, target, formation_radii=D0, formation_angles=[th0], fov_half_angle=BETA)
        return True
    except InfeasiblePlanError:
        return False


def _reachable(target, th0: float) -> str:
    try:
        plan = make_plan("reachable-angles", target, formation_radii=D0, formation_angles=[th0], fov_half_angle=BETA)
    except InfeasiblePlanError as e:
        return "undecided" if "not proven" in str(e) else "proven"
    t4 = RA.fine_grid(target.t)
    b = compute_references(target.evaluate(t4), plan.formation(t4), plan.formation_angles).bearing
    return "ok" if np.max(np.abs(b)) <= C.effective_fov(BETA, 0.0, D0) else "fov-violated"


def bank(n: int, duration: float, kappa_max: float) -> dict:
    angles = default_formation_angles(5)
    out = {"targets": n, "robots": 5 * n, "C_fails": 0, "D_fails": 0, "R_fails": 0, "D_fails_R_succeeds": 0,
           "C_fails_R_succeeds": 0, "R_proven": 0, "R_undecided": 0, "R_fov_violated": 0,
           "R_fails_where_C_or_D_succeeds": []}
    for seed in tqdm(range(n), desc="bank", unit="target"):
        target = smooth_random(np.random.default_rng(seed), duration=duration, kappa_max=kappa_max)
        for i, th0 in enumerate(angles):
            c, d, r = _ok("constant-angles", target, th0), _ok("variable-angles", target, th0), _reachable(target, th0)
            ok = r == "ok"
            out["C_fails"] += not c
            out["D_fails"] += not d
            out["R_fails"] += not ok
            out["D_fails_R_succeeds"] += (not d) and ok
            out["C_fails_R_succeeds"] += (not c) and ok
            out["R_proven"] += r == "proven"
            out["R_undecided"] += r == "undecided"
            out["R_fov_violated"] += r == "fov-violated"
            if (c or d) and not ok:
                out["R_fails_where_C_or_D_succeeds"].append((seed, i + 1))
    return out


def timing(repeats: int) -> dict:
    target = paper_ellipse()
    angles = default_formation_angles(5)
    res = {}
    for s in ("variable-angles", "reachable-angles"):
        def run():
            make_plan(s, target, formation_radii=D0, formation_angles=angles, fov_half_angle=BETA)
        run()  # warm-up: imports, compiled kernels
        ts, cs = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            run()
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)  # every thread of the process: the work, not the wait
        res[s] = statistics.median(ts)
        res[s + "_cpu"] = statistics.median(cs)
    res["ratio_R_to_D"] = res["reachable-angles"] / res["variable-angles"]
    res["ratio_R_to_D_cpu"] = res["reachable-angles_cpu"] / res["variable-angles_cpu"]
    res["load_average"] = os.getloadavg()[0]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="seeded random targets in the bank (>= 1)")
    ap.add_argument("--duration", type=float, default=60.0, help="duration of each target, s")
    ap.add_argument("--kappa-max", type=float, default=0.2, help="curvature bound of the random targets, 1/m")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats on the paper scenario")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    if a.n < 1 or a.repeats < 1 or not a.duration > 0 or not a.kappa_max > 0:
        ap.error("--n and --repeats must be >= 1, --duration and --kappa-max > 0")
    res = {"timing_s": timing(a.repeats), "bank": bank(a.n, a.duration, a.kappa_max),
           "params": {"n": a.n, "duration": a.duration, "kappa_max": a.kappa_max, "d0": D0, "beta_deg": 30.0}}
    if a.json:
        print(json.dumps(res))
        return
    tm = res["timing_s"]
    print(f"paper scenario: variable-angles {tm['variable-angles'] * 1e3:.1f} ms, reachable-angles "
          f"{tm['reachable-angles'] * 1e3:.1f} ms wall (ratio {tm['ratio_R_to_D']:.2f}; goal R <= 200 ms); CPU "
          f"{tm['variable-angles_cpu'] * 1e3:.1f} / {tm['reachable-angles_cpu'] * 1e3:.1f} ms (ratio "
          f"{tm['ratio_R_to_D_cpu']:.2f}); load average {tm['load_average']:.1f}")
    for k, v in res["bank"].items():
        print(f"{k:32s} {v}")


if __name__ == "__main__":
    main()
