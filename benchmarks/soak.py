"""Soak test (outside the default test suite): drive the core with hostile actions on degenerate
targets and count every NaN or inf in observations, rewards, info and robot states.

Actions: uniform random in [-1, 1], bang-bang (+-1 switched at random), +-1e6 (clipped by the core)
and a mix. Targets: the built-ins, random, and CSV profiles of a target at rest (v = omega = 0), one
turning on the spot (v = 0, omega != 0) and one reversing (v < 0); each with exact and with noisy,
delayed, estimated sensing, camera and full sensing, sharing on and off.

    python benchmarks/soak.py [--robot-steps 1e7] [--seed 0]

Prints robot-steps, wall time, the load, and the count of non-finite values (the goal: 0).
"""

from __future__ import annotations

import argparse
import itertools
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore

ACTIONS = ("random", "bang-bang", "huge", "mix")


def _degenerate_csvs(folder: Path, duration: float) -> dict[str, Path]:
    t = np.arange(0.0, duration + 1.0, 0.5)
    profiles = {
        "rest": (np.zeros_like(t), np.zeros_like(t)),
        "spin": (np.zeros_like(t), np.full_like(t, 0.5)),
        "reverse": (np.full_like(t, -0.6), 0.05 * np.sin(0.1 * t)),
    }
    out = {}
    for name, (v, w) in profiles.items():
        p = folder / f"{name}.csv"
        np.savetxt(p, np.column_stack([t, v, w]), delimiter=",", header="t,v,omega", comments="")
        out[name] = p
    return out


def _actions(kind: str, rng: np.random.Generator, shape) -> np.ndarray:
    if kind == "random":
        return rng.uniform(-1.0, 1.0, shape)
    if kind == "bang-bang":
        return rng.choice([-1.0, 1.0], size=shape)
    if kind == "huge":
        return rng.choice([-1e6, 1e6], size=shape)
    return _actions(ACTIONS[int(rng.integers(3))], rng, shape)


def _bad(*arrays) -> int:
    return int(sum(np.size(a) - np.count_nonzero(np.isfinite(a)) for a in arrays))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot-steps", type=float, default=1e7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--horizon", type=int, default=500)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    sensing = [
        dict(),
        dict(bearing_noise_std=0.05, range_noise_std=0.2, velocity_noise_std=(0.05, 0.01), latency_steps=5,
             velocity_source="estimated"),
        dict(sensing="full", communication="share", preview_steps=4, init_position_noise=3.0, init_heading_noise=3.0),
        dict(communication="share", camera_range=6.0, latency_steps=2, terminate_on_collision=False),
    ]
    total, nonfinite, episodes = 0, 0, 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        csvs = _degenerate_csvs(Path(d), args.horizon * 0.1)
        targets = [dict(target=t) for t in ("paper-ellipse", "line", "circle", "figure-eight", "random")]
        targets += [dict(target="csv", target_csv=str(p)) for p in csvs.values()]
        combos = list(itertools.product(targets, sensing, ACTIONS))
        k = 0
        while total < args.robot_steps:
            tgt, sen, kind = combos[k % len(combos)]
            k += 1
            cfg = EnvConfig(horizon=args.horizon, n_robots=int(rng.integers(1, 9)), **tgt, **sen)
            core = EncloseCore(cfg, args.batch)
            obs, info = core.reset(seeds=int(rng.integers(1 << 31)))
            nonfinite += _bad(obs, *info.values())
            for _ in range(cfg.horizon):
                obs, rew, term, trunc, info = core.step(_actions(kind, rng, (args.batch, cfg.n_robots, 2)))
                nonfinite += _bad(obs, rew, core.robots, *info.values())
                done = term | trunc
                if done.any():
                    core.reset(env_mask=done)
            total += args.batch * cfg.n_robots * cfg.horizon
            episodes += args.batch
    wall = time.perf_counter() - t0
    print(f"robot-steps {total:.4g} in {episodes} episodes ({len(combos)} target x sensing x action combinations)")
    print(f"wall {wall:.1f} s ({total / wall:.3g} robot-steps/s), load {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"non-finite values: {nonfinite}")


if __name__ == "__main__":
    main()
