"""Short controlled training runs of the study's learners: one change at a time, same seeds, same budget.

Each run trains one learner of ``agents.study.runner.LEARNER_SPECS`` exactly as ``enclose study`` does
(``agents.study.runner.run_trial``'s trainers), with optional overrides of its training settings, and
evaluates it on a reduced study bank (the paper scenario, the stress profiles and ``--n-random``
held-out random targets, nominal condition unless asked). One JSON line per run goes to stdout and
to ``--out`` (appended), so a series of tries is a file of comparable rows.

    python benchmarks/bench_learners.py --learner ppo-scratch --timesteps 16384000 --seeds 0 \\
        --label new-rewards --out tries.jsonl
    # the version 0.1 reward defaults (safety radii 0, formation weight 0.1; the same as --old-rewards):
    python benchmarks/bench_learners.py --learner ppo-scratch --timesteps 16384000 --seeds 0 --label old-rewards \\
        --hp '{"env": {"robot_safety_radius": 0, "target_safety_radius": 0, "reward": {"formation": 0.1}}}'

``--hp`` is JSON deep-merged over the learner's settings (the keys of ``agents/hyperparams/ppo.yml``);
the evaluation always uses the default environment (new rewards, camera sensing), so rows differ
only in how the policy was trained.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np


OLD_REWARDS = {"env": {"robot_safety_radius": 0.0, "target_safety_radius": 0.0, "reward": {"formation": 0.1}}}


def run_one(learner: str, seed: int, timesteps: int, hp: dict, study_over: dict, eval_over: dict, folder: Path,
            warm_start: str | None = None) -> dict:
    import torch

    from agents.study import runner as study
    from enclose_env.config import EnvConfig

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    ls = study.LEARNER_SPECS[learner]
    cfg = study.StudyConfig.short().replace(**study_over)
    ecfg = cfg.replace(**eval_over)
    spec_hp = copy.deepcopy(hp)  # over the learner's own settings, which _train_config applies
    rec = ls["algo"] == "recurrent-ppo"
    spec = {"id": f"{learner}-seed{seed}", "kind": "learner", "policy": learner, "algo": ls["algo"], "seed": seed,
            "warm_start": warm_start if warm_start is not None else ls.get("warm_start"), "hp": spec_hp,
            "preview_steps": cfg.preview_steps if ls.get("preview") else 0,
            "timesteps": timesteps, "study": cfg.to_dict()}
    if spec["warm_start"] == "none":
        spec["warm_start"] = None
    out = folder / f"{learner}-seed{seed}-{time.time_ns()}"
    t0 = time.perf_counter()
    trainer = study._train_recurrent if rec else study._train_ppo
    policy, timing = trainer(spec, out / "run")
    train_wall = time.perf_counter() - t0
    base = EnvConfig(preview_steps=int(spec["preview_steps"]))
    ev = study.evaluate_on_bank(policy, base, ecfg, out, keep_paths=False)["episodes"]
    fov = np.array([e["time_in_fov"] for e in ev])
    q = np.sort(fov)
    lo, hi = int(np.floor(0.25 * q.size)), int(np.ceil(0.75 * q.size))
    paper = [e["time_in_fov"] for e in ev if e["entry"] == "paper"]
    return {
        "learner": learner, "seed": seed, "timesteps": timesteps, "warm_start": spec["warm_start"], "hp": hp,
        "episodes": len(ev), "time_in_fov_mean": float(fov.mean()), "time_in_fov_iqm": float(q[lo:hi].mean()),
        "time_in_fov_worst": float(fov.min()), "paper_time_in_fov": float(paper[0]) if paper else None,
        "scale_error": float(np.mean([e["scale_error"] for e in ev])),
        "angle_error_deg": float(np.mean([e["angle_error_deg"] for e in ev])),
        "collision_steps": float(np.mean([e["collision_steps"] for e in ev])),
        "effort": float(np.mean([e["effort"] for e in ev])),
        "learn_wall_s": float(timing.get("learn_wall_s", 0.0)), "env_fraction": float(timing.get("env_fraction", 0.0)),
        "train_wall_s": train_wall,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learner", required=True)
    ap.add_argument("--timesteps", type=int, default=40_960)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--hp", default="{}", help="JSON deep-merged over the learner's training settings")
    ap.add_argument("--old-rewards", action="store_true", help="train with the version 0.1 reward defaults")
    ap.add_argument("--study", default="{}", help="JSON of StudyConfig fields for training (over the short preset)")
    ap.add_argument("--warm-start", default=None, help="expert:<strategy> to clone instead of the spec's; 'none'")
    ap.add_argument("--n-random", type=int, default=10)
    ap.add_argument("--horizon", type=int, default=2000)
    ap.add_argument("--conditions", nargs="+", default=["nominal"])
    ap.add_argument("--label", default="")
    ap.add_argument("--out", default=None, help="append the JSON lines to this file")
    ap.add_argument("--work", default="/tmp/bench_learners", help="folder for the run folders")
    a = ap.parse_args(argv)
    hp = json.loads(a.hp)
    if a.old_rewards:
        from agents.study.runner import _merge

        _merge(hp, copy.deepcopy(OLD_REWARDS))
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    for seed in a.seeds:
        row = run_one(a.learner, seed, a.timesteps, hp, json.loads(a.study),
                      {"n_random": a.n_random, "horizon": a.horizon, "conditions": tuple(a.conditions)}, work,
                      warm_start=a.warm_start)
        row["label"] = a.label
        line = json.dumps(row)
        print(line, flush=True)
        if a.out:
            with open(a.out, "a") as fh:
                fh.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
