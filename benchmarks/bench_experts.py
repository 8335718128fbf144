"""Expert and robustness benchmark: ratios against a baseline run in the same process.

* closed-loop expert episode on the paper scenario (2000 steps, N = 5, B = 1) per strategy, against
  the rigid feed-forward policy's episode (``baselines.policies.rigid_formation_policy``) in the same
  core: the ratio is the expert's cost over the simplest policy loop. Goal: <= 0.5 s per episode
  (the 2000-step loop; the reset and planning time is printed beside it).
* the delay compensation's cost: a constant-angles episode with 20 steps (2 s) of latency,
  compensation on against off in the same process (the compensation integrates the window's arcs
  every step).
* Fig. 9 (4 strategies x 11 sigma x 100 repetitions x 2 rows, plus its box-plot figure), the
  margin search of its report (ideal-plan row re-run for every margin of MARGIN_GRID_DEG) and
  Fig. 10 (4 strategies x 11 tau x 2 modes, 200 s at dt 0.1 s) wall times with every core, each
  also as a ratio against one feed-forward episode. Goals: Fig. 9 <= 180 s, Fig. 10 <= 60 s.

Episodes interleave the contenders in rounds and keep each one's median (these machines are shared).
Usage: ``python benchmarks/bench_experts.py [--quick] [--json out.json] [--workers N]``
(``--quick``: 10 repetitions per sigma, 3 rounds; the Fig. 9 time is then scaled to 100 repetitions
and marked as an estimate).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

import numpy as np

from baselines import robustness as R
from baselines.expert import make_expert, start_on_plan
from baselines.figures.robustness import plot_delay, plot_noise
from baselines.policies import rigid_formation_policy
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore

STRATEGIES = ("rigid",) + R.PAPER_STRATEGIES + ("combined", "reachable-angles")


def _episode(core, policy, on_plan):
    """(plan time, loop time): reset + plan, then the 2000-step closed loop (predict + step)."""
    t0 = time.perf_counter()
    obs, _ = core.reset(seeds=0)
    policy.reset(core)
    if on_plan:
        obs, _ = start_on_plan(core, policy)
    t1 = time.perf_counter()
    for _ in range(core.horizon):
        act, _ = policy.predict(obs.reshape(core.B * core.N, -1))
        obs, *_ = core.step(np.asarray(act, dtype=float).reshape(core.B, core.N, 2))
    return t1 - t0, time.perf_counter() - t1


def bench_episodes(rounds: int) -> dict[str, dict[str, float]]:
    core = EncloseCore(EnvConfig(), 1)
    contenders = {"feed-forward (baseline)": (rigid_formation_policy(), False)}
    for s in STRATEGIES:
        try:
            pol = make_expert(s)
            core.reset(seeds=0)
            pol.reset(core)
        except Exception as exc:  # noqa: BLE001 - a strategy missing from this planner build
            print(f"  {s}: skipped ({type(exc).__name__}: {exc})")
            continue
        contenders[f"expert:{s}"] = (pol, s != "rigid")
    for pol, on_plan in contenders.values():  # warm-up (numba kernels)
        _episode(core, pol, on_plan)
    plan: dict[str, list[float]] = {k: [] for k in contenders}
    loop: dict[str, list[float]] = {k: [] for k in contenders}
    for _ in range(rounds):
        for name, (pol, on_plan) in contenders.items():
            p, lo = _episode(core, pol, on_plan)
            plan[name].append(p)
            loop[name].append(lo)
    base = statistics.median(loop["feed-forward (baseline)"])
    return {k: {"loop_s": statistics.median(loop[k]), "plan_s": statistics.median(plan[k]),
                "ratio_vs_feed_forward": statistics.median(loop[k]) / base} for k in contenders}


def bench_compensation(rounds: int, latency_steps: int = 20) -> dict[str, float]:
    """The delay compensation's cost: a constant-angles episode with ``latency_steps`` of latency,
    compensation on against off, interleaved in rounds (medians)."""
    core = EncloseCore(EnvConfig(latency_steps=latency_steps), 1)
    pols = {"off": make_expert("constant-angles", delay_compensation=False), "on": make_expert("constant-angles")}
    for pol in pols.values():
        _episode(core, pol, True)
    loop: dict[str, list[float]] = {k: [] for k in pols}
    for _ in range(rounds):
        for k, pol in pols.items():
            loop[k].append(_episode(core, pol, True)[1])
    off, on = statistics.median(loop["off"]), statistics.median(loop["on"])
    return {"latency_steps": latency_steps, "off_s": off, "on_s": on, "ratio_on_vs_off": on / off}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    rounds = 3 if args.quick else 7
    out: dict[str, object] = {"cpu_count": os.cpu_count(), "workers": args.workers or os.cpu_count()}
    print("closed-loop episodes (paper scenario, 2000 steps, N = 5), median of", rounds, "rounds:")
    ep = bench_episodes(rounds)
    for k, v in ep.items():
        print(f"  {k:28s} loop {v['loop_s']:.3f} s  x{v['ratio_vs_feed_forward']:.2f} of feed-forward"
              f"   (+ reset and plan {v['plan_s']:.3f} s)")
    out["episodes"] = ep
    comp = bench_compensation(rounds)
    print(f"delay compensation, {comp['latency_steps']} steps of latency (constant-angles episode): "
          f"on {comp['on_s']:.3f} s, off {comp['off_s']:.3f} s, x{comp['ratio_on_vs_off']:.2f}")
    out["delay_compensation"] = comp
    base = ep["feed-forward (baseline)"]["loop_s"]
    strategies = tuple(s for s in R.PAPER_STRATEGIES if f"expert:{s}" in ep)
    reps = 10 if args.quick else 100
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rows = R.noise_sweep(strategies, reps=reps, workers=args.workers)
        plot_noise(rows, os.path.join(tmp, "fig9.png"))
        t9 = (time.perf_counter() - t0) * (100 / reps)
        t0 = time.perf_counter()
        R.margin_search(strategies, reps=reps, workers=args.workers)
        tsearch = (time.perf_counter() - t0) * (100 / reps)
        t0 = time.perf_counter()
        res = R.delay_sweep(strategies, workers=args.workers)
        plot_delay(res, os.path.join(tmp, "fig10.png"))
        t10 = time.perf_counter() - t0
    est = " (estimated from 10 repetitions)" if args.quick else ""
    print(f"Fig. 9  ({len(strategies)} strategies x 11 sigma x 100 reps x 2 rows): {t9:.1f} s{est}, "
          f"goal 180 s, {t9 / base:.0f}x one feed-forward episode")
    print(f"margin search ({len(R.MARGIN_GRID_DEG)} margins x 11 sigma x 100 reps, ideal-plan row): {tsearch:.1f} s{est}")
    print(f"Fig. 10 ({len(strategies)} strategies x 11 tau x 2 modes): {t10:.1f} s, goal 60 s, "
          f"{t10 / base:.0f}x one feed-forward episode")
    out["fig9_s"] = t9
    out["fig9_estimated"] = bool(args.quick)
    out["margin_search_s"] = tsearch
    out["fig10_s"] = t10
    if args.json:
        R.write_text(args.json, json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
