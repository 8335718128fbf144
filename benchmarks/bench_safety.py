"""FOV safety filter benchmark: the filter's cost against the core step it guards, in the same process.

At B = 1, 64, 1024 and 4096 envs (N = 5, camera sensing, a figure-eight target) it times, in
interleaved rounds (median of each): one ``EncloseCore.step``, and ``FovSafetyFilter.filter`` on the
same observations with two kinds of proposals, random actions (about a fifth of the robots need a
correction: the worst case a learner explores with) and the online expert's actions (a policy that
already keeps its target: the filter checks and returns them). Goal: the filter costs at most one
core step at B = 4096 with random proposals, so a shielded learner trains at the core's speed.
``--clock thread`` (default) times the calling thread's CPU time, which other processes on a shared
machine do not inflate; ``--clock wall`` wall-clock. Usage:
``python benchmarks/bench_safety.py [--quick] [--clock thread|wall] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np

from enclose_env import EncloseCore, EnvConfig
from enclose_env.safety import FovSafetyFilter

CLOCK = {"thread": time.thread_time, "wall": time.perf_counter}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="B = 1, 64 and 1024 only, fewer rounds")
    ap.add_argument("--clock", choices=tuple(CLOCK), default="thread")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args()
    clock = CLOCK[args.clock]
    sizes = (1, 64, 1024) if args.quick else (1, 64, 1024, 4096)
    rounds = 5 if args.quick else 9
    from baselines.policy_spec import make_analytic_policy

    out = {"clock": args.clock, "load": os.getloadavg(), "python": platform.python_version(), "rows": []}
    for B in sizes:
        cfg = EnvConfig(target="figure-eight", horizon=10_000)
        core = EncloseCore(cfg, B)
        obs, _ = core.reset(seeds=0)
        f = FovSafetyFilter(cfg)
        rng = np.random.default_rng(0)
        rand = rng.uniform(-1, 1, (B, cfg.n_robots, 2))
        # every env starts alike (one shared target, no start noise): the expert plans one and its
        # actions repeat over the batch
        small = EncloseCore(cfg, 1)
        o1, _ = small.reset(seeds=0)
        expert = make_analytic_policy("expert:constant-scale", default_fallback="rigid")
        expert.reset(small, None)
        one = np.asarray(expert.predict(o1.reshape(cfg.n_robots, -1))[0], dtype=np.float64).reshape(1, cfg.n_robots, 2)
        good = np.repeat(one, B, axis=0)
        reps = max(1, min(2000, 4096 // B))
        t_step, t_rand, t_good = [], [], []
        f.filter(obs, rand)  # warm
        for _ in range(rounds):
            core.reset(seeds=0)  # a fresh episode each round (untimed): the horizon holds every step
            t0 = clock()
            for _ in range(reps):
                core.step(good)
            t_step.append((clock() - t0) / reps)
            t0 = clock()
            for _ in range(reps):
                r = f.filter(obs, rand)
            t_rand.append((clock() - t0) / reps)
            t0 = clock()
            for _ in range(reps):
                g = f.filter(obs, good)
            t_good.append((clock() - t0) / reps)
        row = {"B": B, "step_s": statistics.median(t_step), "filter_random_s": statistics.median(t_rand),
               "filter_expert_s": statistics.median(t_good), "active_random": float(r.active.mean()),
               "active_expert": float(g.active.mean())}
        row["ratio_random"] = row["filter_random_s"] / row["step_s"]
        row["ratio_expert"] = row["filter_expert_s"] / row["step_s"]
        out["rows"].append(row)
        print(f"B = {B:5d}: step {1e3 * row['step_s']:.3f} ms | filter, random proposals {1e3 * row['filter_random_s']:.3f} ms "
              f"({row['ratio_random']:.2f} steps, {100 * row['active_random']:.0f} % corrected) | expert proposals "
              f"{1e3 * row['filter_expert_s']:.3f} ms ({row['ratio_expert']:.2f} steps, {100 * row['active_expert']:.1f} % corrected)",
              flush=True)
    last = out["rows"][-1]
    out["goal"] = {"what": f"filter with random proposals <= 1 core step at B = {last['B']}", "value": last["ratio_random"],
                   "met": last["ratio_random"] <= 1.0}
    print(f"goal: {out['goal']['what']}: {last['ratio_random']:.2f} -> {'met' if out['goal']['met'] else 'missed'} "
          f"(load {out['load'][0]:.1f}, clock {args.clock})")
    if args.json:
        from enclose_env.util.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
