"""The study's learners from other engines: BenchMARL's MAPPO and IPPO (extra ``marl``,
:mod:`agents.benchmarl.task`) and RLlib's PPO and MAPPO (extra ``ray``, ``agents.rllib.train``).

RLlib's runs use that module's own settings file (the SB3 PPO settings in RLlib's names) with the
env replaced by the study's training env; its batches are whole ``train_batch_size`` blocks, so a
run trains the budget rounded up to a whole batch.

They train on the same env as the study's PPO runs (the ``env`` section of the PPO settings the
study uses: random targets, the study's training horizon, the same start-pose noise), with
BenchMARL's own algorithm settings (:func:`agents.benchmarl.task.make_experiment`) except one: a
collection batch of ``n_steps * n_envs`` env steps, the PPO rollout's size, so that both families
update on the same amount of fresh data. The budget ``timesteps`` counts robot slots, as for PPO;
BenchMARL counts env steps (frames, every robot at once), so a run trains ``ceil(timesteps / N)``
frames. The trained actor is exported to the project's model format and evaluated like every
other policy (:func:`agents.evaluation.evaluate.load_model_policy`).
"""

from __future__ import annotations

from enclose_env.util.safe_load import load_json
import shutil
import time
from pathlib import Path
from typing import Any

__all__ = ["rllib_unavailable", "train_marl", "train_rllib_learner"]


def rllib_unavailable() -> str | None:
    """Why RLlib learners cannot run in this install, or None."""
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        return "RLlib training needs Ray: install the extra with pip install 'enclose-env[ray]'"
    if importlib.util.find_spec("agents.rllib.train") is None:
        return "RLlib training (agents.rllib.train) is not part of this version"
    return None


def train_rllib_learner(spec: dict[str, Any], run_dir: Path, env: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Train the unit's RLlib PPO / MAPPO learner into ``run_dir`` on ``env``; returns (policy, timing)."""

    from agents.rllib import train as rllib_train  # type: ignore[attr-defined]  # the ray extra's module
    from agents.evaluation.evaluate import load_model_policy

    if run_dir.exists():  # a unit cut off mid-training starts again (it is deterministic)
        shutil.rmtree(run_dir)
    path = rllib_train.train_rllib(dict(env), int(spec["timesteps"]), run_dir, seed=int(spec["seed"]),
                                   algo=spec["rllib"], progress=False, argv=["enclose", "study"])
    timing = load_json(Path(run_dir) / "timing.json", "run file")
    timing.pop("env_fraction", None)
    return load_model_policy(path), timing


def train_marl(spec: dict[str, Any], run_dir: Path, env: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Train the unit's MAPPO / IPPO learner into ``run_dir`` on the env ``env`` (EnvConfig fields and
    ``horizon``, those of the study's PPO runs); returns (policy, timing)."""
    from agents.benchmarl.task import export_policy, load_task_config, make_experiment, require_marl
    from agents.evaluation.evaluate import load_model_policy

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
