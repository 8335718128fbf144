"""Camera sensing: how often and how fast the experts get a lost target back, with and without sharing.

Scenario: the paper's (ellipse, N = 5, beta = 30 deg, d_0 = 5 m), every env starting on its expert's
plan. At t = ``--kick`` s a seeded push (one generator per env) turns each robot, with probability
``--p-kick``, by +-U(45, 90) deg and shifts it by N(0, 0.5 m) per axis: a turn of more than the
30 deg half-angle puts the target out of its camera. The robots keep what they knew (the push is
physical, not a reset). Then the episode runs ``--after`` s more under three sensing settings, same
seeds and pushes:

* ``full``: every robot always measures the target (the old assumption; the best case);
* ``camera``: a robot measures only what its camera sees (``communication='none'``);
* ``camera+share``: the same, teammates that see the target share it.

The camera settings run twice: with the experts' search for a lost target (``baselines.search``, the
default) and without it (``make_expert(..., search=False)``: dead reckoning alone).

Reported per setting and expert over every pushed robot that lost the target: the fraction that got
it back (in view again and kept for 1 s) before the end, and the median / 90th percentile of the
time until it was back in view. Usage: ``python benchmarks/bench_recovery.py [--envs 50] [--json f]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from baselines.expert import make_expert, start_on_plan
from enclose_env import EncloseCore, EnvConfig
from enclose_env.geometry import wrap_angle

SETTINGS = {
    "full": {"sensing": "full"},
    "camera": {"sensing": "camera"},
    "camera+share": {"sensing": "camera", "communication": "share"},
}


def pushes(n_envs: int, n_robots: int, p_kick: float, seed: int) -> np.ndarray:
    """(B, N, 3) seeded pushes: dx, dy, dphi (zero for robots not pushed)."""
    out = np.zeros((n_envs, n_robots, 3))
    for b in range(n_envs):
        rng = np.random.default_rng(seed + b)
        hit = rng.random(n_robots) < p_kick
        turn = rng.uniform(np.radians(45), np.radians(90), n_robots) * rng.choice([-1.0, 1.0], n_robots)
        shift = rng.normal(0.0, 0.5, (n_robots, 2))
        out[b, hit, :2] = shift[hit]
        out[b, hit, 2] = turn[hit]
    return out


def run(strategy: str, setting: str, n_envs: int, kick: float, after: float, p_kick: float, seed: int,
        search: bool = True) -> dict:
    dt = 0.1
    k_kick, k_end = int(round(kick / dt)), int(round((kick + after) / dt))
    cfg = EnvConfig(**SETTINGS[setting])  # the paper's 200 s episode (the plan covers it); k_end steps are run
    core = EncloseCore(cfg, n_envs)
    pol = make_expert(strategy, search=search)
    core.reset(seeds=seed)
    pol.reset(core)
    obs, info = start_on_plan(core, pol)
    push = pushes(n_envs, core.N, p_kick, seed)
    vis = []
    for k in range(k_end):
        if k == k_kick:
            core.robots += push  # a physical push: the robots keep what they knew
            core.robots[..., 2] = wrap_angle(core.robots[..., 2])
        act, _ = pol.predict(obs.reshape(n_envs * core.N, -1))
        obs, _, _, _, info = core.step(act.reshape(n_envs, core.N, 2))
        vis.append(info["in_fov"].copy())
    vis = np.array(vis)  # (T, B, N): in_fov after step k + 1
    before = vis[:k_kick].all(axis=0)  # every robot had the target until the push
    post = vis[k_kick:]  # from the first step after the push
    lost = ~post[0] & (push[..., 2] != 0)
    hold = int(round(1.0 / dt))
    times, recovered = [], 0
    for b, i in zip(*np.nonzero(lost)):
        seq = post[:, b, i]
        back = None
        for k in range(len(seq) - hold + 1):
            if seq[k : k + hold].all():
                back = k
                break
        if back is not None:
            recovered += 1
            times.append(back * dt)
    n_lost = int(lost.sum())
    return {
        "strategy": strategy,
        "setting": setting,
        "search": search,
        "in_view_before_push": float(before.mean()),
        "pushed": int((push[..., 2] != 0).sum()),
        "lost": n_lost,
        "recovered": recovered,
        "recovered_fraction": recovered / n_lost if n_lost else float("nan"),
        "recovery_time_median_s": float(np.median(times)) if times else float("nan"),
        "recovery_time_p90_s": float(np.percentile(times, 90)) if times else float("nan"),
        "time_in_fov_after_push": float(post.mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=50, help="seeded envs (pushes) per setting")
    ap.add_argument("--kick", type=float, default=10.0, help="time of the push, s")
    ap.add_argument("--after", type=float, default=40.0, help="seconds simulated after the push")
    ap.add_argument("--p-kick", type=float, default=0.6, help="probability that a robot is pushed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--strategies", default="constant-scale,variable-angles")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = []
    print(f"{'expert':>16} {'sensing':>13} {'search':>6} {'lost':>5} {'recovered':>10} {'median s':>9} {'p90 s':>6} "
          f"{'in FOV after':>12}")
    for strategy in args.strategies.split(","):
        for setting in SETTINGS:
            for search in (False, True) if setting != "full" else (True,):  # full sensing never searches
                t0 = time.perf_counter()
                r = run(strategy, setting, args.envs, args.kick, args.after, args.p_kick, args.seed, search)
                r["wall_s"] = time.perf_counter() - t0
                rows.append(r)
                print(
                    f"{strategy:>16} {setting:>13} {'yes' if search else 'no':>6} {r['lost']:5d} "
                    f"{100 * r['recovered_fraction']:9.1f}% "
                    f"{r['recovery_time_median_s']:9.1f} {r['recovery_time_p90_s']:6.1f} "
                    f"{100 * r['time_in_fov_after_push']:11.1f}%"
                )
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(rows, indent=2))
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
