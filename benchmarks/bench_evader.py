"""The cost of an evasive target in the core's step: B = 4096 envs (N = 5, camera sensing) with the
``evader`` and ``evader-gap`` targets against the same config with a ``random`` target (a tabulated
path, per env), in one process, interleaved rounds, thread CPU time.

    python benchmarks/bench_evader.py [--batch 4096] [--rounds 5] [--steps 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from enclose_env import EncloseCore, EnvConfig

TARGETS = ("random", "evader", "evader-gap")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    horizon = args.rounds * args.steps + 1
    cores = {t: EncloseCore(EnvConfig(target=t, horizon=horizon), args.batch) for t in TARGETS}
    a = np.zeros((args.batch, 5, 2))
    for c in cores.values():
        c.reset(seeds=0)
        c.step(a)  # compiled, warm
    times: dict[str, list[float]] = {t: [] for t in TARGETS}
    for _ in range(args.rounds):
        for t, c in cores.items():
            t0 = time.thread_time()
            for _ in range(args.steps):
                c.step(a)
            times[t].append((time.thread_time() - t0) / args.steps)
    base = float(np.median(times["random"]))
    for t in TARGETS:
        med = float(np.median(times[t]))
        print(f"{t:>10}: {med * 1e3:6.2f} ms/step at B = {args.batch}  ({med / base:.2f}x the random target)")


if __name__ == "__main__":
    main()
