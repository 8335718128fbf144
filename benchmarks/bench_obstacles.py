"""Obstacle benchmark: the core's step at B = 4096 (N = 5, camera sensing) with the ``pillars``
scenario's 8 obstacles and occlusion on, against the same config without obstacles, in one process.

Goal: the obstacle step costs at most 3x the obstacle-free step. Timings interleave the two in rounds
and keep each one's median; ``--clock thread`` (default) times the calling thread's CPU time, which
other processes on a shared machine do not inflate. Usage:
``python benchmarks/bench_obstacles.py [--batch 4096] [--rounds 7] [--clock thread|wall] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from enclose_env import EncloseCore  # noqa: E402
from enclose_env.scenarios import scenario_config  # noqa: E402

GOAL = 3.0


def make_step(cfg, batch: int):
    core = EncloseCore(cfg, batch_size=batch)
    core.reset(seeds=0)
    rng = np.random.default_rng(0)
    # near-formation commands so robots stay around the target and the obstacles (random actions
    # would scatter them away from everything, which tests nothing)
    actions = np.clip(rng.normal(0.3, 0.1, (batch, cfg.n_robots, 2)), -1, 1)

    def step():
        if core.step_count[0] >= cfg.horizon - 1:
            core.reset()
        core.step(actions)

    step()
    return step, core


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--clock", choices=("thread", "wall"), default="thread")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    clock = time.thread_time if args.clock == "thread" else time.perf_counter
    with_obs = scenario_config("pillars", horizon=400)
    without = with_obs.replace(obstacles=(), occlusion=False)
    contenders = {"obstacle-free": make_step(without, args.batch), "8 obstacles + occlusion": make_step(with_obs, args.batch)}
    times: dict[str, list[float]] = {k: [] for k in contenders}
    for _ in range(args.rounds):
        for k, (fn, _) in contenders.items():
            t0 = clock()
            for _ in range(args.steps):
                fn()
            times[k].append((clock() - t0) / args.steps)
    med = {k: statistics.median(v) for k, v in times.items()}
    core = contenders["8 obstacles + occlusion"][1]
    occluded = float(np.mean(core.last_info["unseen_reason"] == 2))
    ratio = med["8 obstacles + occlusion"] / med["obstacle-free"]
    for k, v in med.items():
        print(f"{k:>26}: {v * 1e3:8.3f} ms/step at B = {args.batch} ({args.clock} clock)")
    print(f"ratio {ratio:.2f}x (goal <= {GOAL:g}x): {'met' if ratio <= GOAL else 'MISSED'}; "
          f"{occluded:.1%} of robots occluded in the last step")
    if args.json:
        Path(args.json).write_text(json.dumps({"batch": args.batch, "clock": args.clock, "ms_per_step": {
            k: v * 1e3 for k, v in med.items()}, "ratio": ratio, "goal": GOAL, "occluded_fraction": occluded}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
