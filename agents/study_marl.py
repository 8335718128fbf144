"""The study's BenchMARL learners: MAPPO and IPPO (extra ``marl``, :mod:`agents.benchmarl_task`).

They train on the same env as the study's PPO runs (the ``env`` section of the PPO settings the
study uses: random targets, the study's training horizon, the same start-pose noise), with
BenchMARL's own algorithm settings (:func:`agents.benchmarl_task.make_experiment`) except one: a
collection batch of ``n_steps * n_envs`` env steps, the PPO rollout's size, so that both families
update on the same amount of fresh data. The budget ``timesteps`` counts robot slots, as for PPO;
BenchMARL counts env steps (frames, every robot at once), so a run trains ``ceil(timesteps / N)``
frames. The trained actor is exported to the project's model format and evaluated like every
other policy (:func:`agents.evaluate.load_model_policy`).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

__all__ = ["train_marl"]


def train_marl(spec: dict[str, Any], run_dir: Path, env: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Train the unit's MAPPO / IPPO learner into ``run_dir`` on the env ``env`` (EnvConfig fields and
    ``horizon``, those of the study's PPO runs); returns (policy, timing)."""
    from .benchmarl_task import export_policy, load_task_config, make_experiment, require_marl
    from .evaluate import load_model_policy

    require_marl()
    c = spec["study"]
    task = load_task_config(**env)
    n = int(task.get("n_robots", 5))
    frames = max(1, -(-int(spec["timesteps"]) // n))
    fpb = min(int(c["n_steps"]) * int(c["n_envs"]), frames)
    if run_dir.exists():  # a unit cut off mid-training starts again (it is deterministic)
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    settings = {"engine": "benchmarl", "algo": spec["marl"], "frames": frames, "seed": int(spec["seed"]),
                "frames_per_batch": fpb, "task": task}
    exp = make_experiment(spec["marl"], task, frames=frames, seed=int(spec["seed"]), out_dir=run_dir / "benchmarl",
                          frames_per_batch=fpb, minibatch_size=min(400, fpb))
    t0 = time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    path = export_policy(exp, run_dir / "model.safetensors", training=settings)
    timing = {"learn_wall_s": wall, "total_timesteps": int(exp.total_frames) * n, "frames": int(exp.total_frames),
              "frames_per_s": int(exp.total_frames) / wall if wall else 0.0}
    return load_model_policy(path), timing
