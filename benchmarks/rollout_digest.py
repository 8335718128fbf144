"""Digests of seeded rollouts of the core: one SHA-256 per config over every output of every step
(observations, rewards, terminated, truncated and every info array, bytes and dtypes), so a change
meant to be a pure speed-up can be shown to leave the results bit for bit as they were.

The configs cover the paths of the step: camera and full sensing, sharing, camera range, noise,
latency, the velocity estimator, preview, obstacles with occlusion, collisions that terminate, an evasive target, and
a batch of random targets with a partial reset. Actions are seeded uniform draws (some outside
[-1, 1], to exercise the clip). Usage:
``python benchmarks/rollout_digest.py [--steps 300] [--json out.json] [--check saved.json]``
(``--check`` exits 1 naming the configs whose digest differs).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from enclose_env import EncloseCore, EnvConfig

CASES: dict[str, tuple[dict, int]] = {
    "camera": ({}, 1),
    "full": ({"sensing": "full"}, 1),
    "camera-share-range": ({"communication": "share", "camera_range": 8.0}, 2),
    "camera-noise": ({"bearing_noise_std": 0.02, "range_noise_std": 0.1}, 2),
    "camera-latency-estimated": ({"latency_steps": 3, "velocity_source": "estimated"}, 2),
    "full-noise-latency": ({"sensing": "full", "bearing_noise_std": 0.01, "latency_steps": 2}, 1),
    "preview-random": ({"target": "random", "preview_steps": 3}, 3),
    "obstacles-occlusion": (
        {"obstacles": ({"kind": "circle", "center": (5.0, 3.0), "radius": 1.5},), "occlusion": True}, 2
    ),
    "terminate": ({"terminate_on_collision": True, "robot_safety_radius": 2.0}, 2),
    "evader": ({"target": "evader"}, 2),
}


def _feed(h, x) -> None:
    a = np.ascontiguousarray(x)
    h.update(str(a.dtype).encode() + str(a.shape).encode())
    h.update(a.tobytes())


def digest(cfg_kw: dict, batch: int, steps: int, seed: int = 7) -> str:
    cfg = EnvConfig(horizon=max(steps // 2, 2), init_position_noise=0.5, init_heading_noise=0.3, **cfg_kw)
    core = EncloseCore(cfg, batch)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    obs, info = core.reset(seeds=seed)
    _feed(h, obs)
    for k in sorted(info):
        _feed(h, info[k])
    for _ in range(steps):
        act = rng.uniform(-1.2, 1.2, (batch, core.N, 2))
        obs, rew, term, trunc, info = core.step(act)
        for x in (obs, rew, term, trunc):
            _feed(h, x)
        for k in sorted(info):
            h.update(k.encode())
            _feed(h, info[k])
        done = term | trunc
        if done.any():
            obs, info = core.reset(env_mask=done)
            _feed(h, obs)
    _feed(h, core.robots)
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--json", type=Path, help="write the digests to this JSON file")
    ap.add_argument("--check", type=Path, help="compare with digests saved by --json; exit 1 on a difference")
    args = ap.parse_args()
    out = {name: digest(kw, batch, args.steps) for name, (kw, batch) in CASES.items()}
    for name, d in out.items():
        print(f"{name:>26} {d}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    if args.check:
        saved = json.loads(args.check.read_text())
        bad = [n for n in out if saved.get(n) != out[n]]
        if bad:
            print(f"differ from {args.check}: {bad}")
            sys.exit(1)
        print(f"all {len(out)} digests equal those in {args.check}")


if __name__ == "__main__":
    main()
