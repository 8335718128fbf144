"""Simulation-core benchmark: ratios against baselines run in the same process.

* our PettingZoo ParallelEnv step (N = 5) against PettingZoo MPE ``simple_spread`` (package mpe2,
  N = 5, continuous actions, parallel API);
* our batched core at B = 1, 64, 1024, 4096 (N = 5, observations, rewards and info included) against
  VMAS ``navigation`` with 5 agents on the CPU at the same batch sizes, and against the bare numpy
  unicycle-plus-bearing kernel of ``_kernel.py`` (the practical limit of a numpy step).

* camera sensing (the default) against ``sensing='full'`` (every robot always measures), same
  config otherwise, at every B and in the ParallelEnv.

Goals: ParallelEnv >= 30x MPE; core at B = 4096 >= 35x VMAS and >= 25% of the bare kernel's speed;
camera sensing at most 10 % slower than full sensing at B = 1 and B = 4096.
Timings interleave the contenders in rounds and keep each one's median, because these machines are
noisy. ``--clock thread`` (the default) times each contender by the CPU time of the calling thread
(``time.thread_time``; every contender runs on that one thread: numpy, numba, torch with one thread),
which other processes on a shared machine do not inflate; ``--clock wall`` times wall-clock seconds
(what a user waits for on an idle machine). Usage:
``python benchmarks/bench_core.py [--quick] [--clock thread|wall] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _kernel import BareKernel  # noqa: E402

from enclose_env import EncloseCore, EnvConfig  # noqa: E402

N = 5


CLOCK = {"thread": time.thread_time, "wall": time.perf_counter}
_clock = time.thread_time


def per_step(fn, steps: int) -> float:
    """Seconds per call of ``fn`` averaged over ``steps`` calls."""
    t0 = _clock()
    for _ in range(steps):
        fn()
    return (_clock() - t0) / steps


def rounds(contenders: dict, steps: dict, n_rounds: int) -> dict:
    """Median seconds per step of each contender, measured in interleaved rounds."""
    out = {k: [] for k in contenders}
    for _ in range(n_rounds):
        for k, fn in contenders.items():
            out[k].append(per_step(fn, steps[k]))
    return {k: statistics.median(v) for k, v in out.items()}


def make_ours_parallel(sensing: str = "camera"):
    from enclose_env.envs.parallel_env import EncloseParallelEnv

    env = EncloseParallelEnv(horizon=10**6, sensing=sensing)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
    return lambda: env.step(acts)


def make_mpe():
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=N, continuous_actions=True, max_cycles=10**6)
    env.reset(seed=0)
    acts = {a: env.action_space(a).sample() for a in env.agents}
    return lambda: env.step(acts)


def make_core(batch: int, sensing: str = "camera"):
    core = EncloseCore(EnvConfig(horizon=10**6, sensing=sensing), batch)
    core.reset(seeds=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (batch, N, 2))
    return lambda: core.step(acts)


def make_vmas(batch: int):
    import torch
    import vmas

    env = vmas.make_env("navigation", num_envs=batch, device="cpu", continuous_actions=True, n_agents=N, seed=0)
    env.reset()
    acts = [torch.zeros(batch, 2) for _ in range(N)]
    return lambda: env.step(acts)


def make_kernel(batch: int):
    k = BareKernel(batch, N)
    v, w = np.full((batch, N), 0.5), np.full((batch, N), 0.2)
    return lambda: k.step(v, w)


def version(pkg: str) -> str:
    try:
        return md.version(pkg)
    except md.PackageNotFoundError:
        return "not installed"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds and steps (a smoke run)")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--no-vmas", action="store_true", help="skip VMAS (slow to build at large B)")
    ap.add_argument("--clock", choices=sorted(CLOCK), default="thread", help="thread CPU time or wall-clock time")
    args = ap.parse_args()
    global _clock
    _clock = CLOCK[args.clock]
    try:
        import torch

        torch.set_num_threads(1)  # VMAS on one thread, like numpy here
    except ImportError:
        pass
    n_rounds = 2 if args.quick else 5
    scale = 0.2 if args.quick else 1.0
    results: dict = {
        "versions": {p: version(p) for p in ("enclose-env", "numpy", "pettingzoo", "mpe2", "vmas", "torch")},
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "clock": args.clock,
        "load_average": os.getloadavg(),
    }
    # ParallelEnv vs MPE
    pe = {"mpe": make_mpe(), "ours": make_ours_parallel(), "ours_full": make_ours_parallel("full")}
    med = rounds(pe, {k: int(2000 * scale) for k in pe}, n_rounds)
    results["parallel_env"] = {k: v * 1e6 for k, v in med.items()}
    ratio = med["mpe"] / med["ours"]
    results["parallel_env"]["speedup_vs_mpe"] = ratio
    results["parallel_env"]["camera_over_full"] = med["ours"] / med["ours_full"]
    print(
        f"ParallelEnv step, N = {N}:  MPE simple_spread {med['mpe'] * 1e6:8.1f} us | ours (camera) "
        f"{med['ours'] * 1e6:7.1f} us | full sensing {med['ours_full'] * 1e6:7.1f} us | "
        f"ours is {ratio:5.1f}x faster than MPE (goal >= 30x); camera / full = {med['ours'] / med['ours_full']:.3f}"
    )
    # batched core vs VMAS vs bare kernel
    print(
        f"\n{'B':>5} {'ours ms':>9} {'full ms':>9} {'cam/full':>8} {'VMAS ms':>9} {'kernel ms':>10} {'x VMAS':>7} "
        f"{'% kernel':>9} {'Msteps/s':>9}"
    )
    results["core"] = []
    for batch in (1, 64, 1024, 4096):
        cont = {"ours": make_core(batch), "full": make_core(batch, "full"), "kernel": make_kernel(batch)}
        if not args.no_vmas:
            cont["vmas"] = make_vmas(batch)
        base = max(1, int((20000 if batch < 1000 else 400 if batch < 4000 else 100) * scale))
        steps = {"ours": base, "full": base, "kernel": base, "vmas": max(5, base // 10)}
        m = rounds(cont, steps, n_rounds)
        row = {
            "batch": batch,
            "ours_ms": m["ours"] * 1e3,
            "full_ms": m["full"] * 1e3,
            "camera_over_full": m["ours"] / m["full"],
            "kernel_ms": m["kernel"] * 1e3,
            "fraction_of_kernel": m["kernel"] / m["ours"],
            "robot_steps_per_s": batch * N / m["ours"],
        }
        if "vmas" in m:
            row.update(vmas_ms=m["vmas"] * 1e3, speedup_vs_vmas=m["vmas"] / m["ours"])
        results["core"].append(row)
        vm = f"{row['vmas_ms']:9.3f}" if "vmas" in m else f"{'-':>9}"
        xv = f"{row['speedup_vs_vmas']:7.1f}" if "vmas" in m else f"{'-':>7}"
        print(
            f"{batch:5d} {row['ours_ms']:9.3f} {row['full_ms']:9.3f} {row['camera_over_full']:8.3f} {vm} "
            f"{row['kernel_ms']:10.3f} {xv} "
            f"{100 * row['fraction_of_kernel']:8.1f}% {row['robot_steps_per_s'] / 1e6:9.2f}"
        )
    print(
        "\ngoals: ParallelEnv >= 30x MPE; B = 4096: >= 35x VMAS and >= 25% of the bare kernel; "
        "camera / full <= 1.10 at B = 1 and 4096"
    )
    print("versions:", ", ".join(f"{k} {v}" for k, v in results["versions"].items()))
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=2))
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
