"""``enclose train --engine rllib``: RLlib (new API stack) PPO and MAPPO on the env (extra ``ray``).

One :class:`~agents.rllib.module.EncloseRLModule` is shared by every robot. ``ppo``: its critic reads
the robot's own observation; ``mappo``: a centralised critic reads the robot's observation plus the
env's ``state()``, the actor only its own observation. Sampling runs on
:class:`~agents.rllib.runner.BatchedEnvRunner` (B envs x N robots per core call, one module forward
per step). ``runner="pettingzoo"`` (PPO only) instead uses RLlib's own ``MultiAgentEnvRunner`` on
``ParallelPettingZooEnv(EncloseParallelEnv)`` with the same module, mapped to every agent: RLlib's
standard multi-agent path, kept as the reference the batched runner is measured against
(``benchmarks/bench_rllib.py``).

A run directory holds what ``enclose train`` writes for SB3 (:mod:`agents.sb3.train`)::

    model.safetensors   the actor in the project's format (the ``mlp`` entry): enclose evaluate,
                        simulate --policy and the study read it with torch alone, never with ray
    rllib_module.safetensors  the whole RLlib module's tensors (actor, critic, log std)
    config.yml          the resolved settings (engine, algo, env, PPO settings, runner)
    command.json        argv, seed, versions, start time (a list, as for SB3 runs)
    progress.csv        one row per training iteration: time steps, the mean return of the robots'
                        episodes that ended in it (nan when none did), wall, sampling and other seconds
    tb/                 TensorBoard scalars of the same
    timing.json         wall time of training, of sampling alone (the runners' sample() calls, summed
                        over runners), of the rest (learner, weight sync), throughputs

Time steps count robot slots, as for SB3: one env step of N robots is N time steps; RLlib trains
whole batches of ``train_batch_size`` of them (at least one). RLlib's Algorithm needs Ray even
when sampling in-process (``num_env_runners: 0``): a private Ray is started on 127.0.0.1 with its
own temp folder under ``/tmp/ray-rllib-*`` and stopped at the end; a Ray already running in the
process (a Tune trial, a cluster) is used as it is.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import platform
import shutil
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml

from enclose_env.config import EnvConfig
from enclose_env.util.safe_load import load_yaml

from agents.seeds import check_run_seed

ALGOS = ("ppo", "mappo")
RUNNERS = ("batched", "pettingzoo")
HYPERPARAMS = Path(__file__).resolve().parents[1] / "hyperparams" / "rllib_ppo.yml"
#: the keys of the settings file and what PPOConfig.training takes from them
TRAINING_KEYS = {
    "train_batch_size": "train_batch_size_per_learner",
    "minibatch_size": "minibatch_size",
    "num_epochs": "num_epochs",
    "lr": "lr",
    "gamma": "gamma",
    "lambda": "lambda_",
    "clip_param": "clip_param",
    "vf_clip_param": "vf_clip_param",
    "vf_loss_coeff": "vf_loss_coeff",
    "entropy_coeff": "entropy_coeff",
    "grad_clip": "grad_clip",
    "kl_coeff": "kl_coeff",
    "use_kl_loss": "use_kl_loss",
}
MODEL_KEYS = ("hidden", "vf_hidden", "activation", "log_std_init", "time_masked")
KNOWN = {"env", "n_envs", "num_env_runners", "runner", "model", "training"}


def require_ray() -> None:
    """Raise ImportError with the install command when the ``ray`` extra is missing."""
    import importlib.util

    if importlib.util.find_spec("ray") is None or importlib.util.find_spec("ray.rllib") is None:
        raise ImportError("RLlib training needs ray[rllib]: install the extra with pip install 'enclose-env[ray]'")


def load_settings(path: str | os.PathLike | None = None, **overrides: Any) -> dict[str, Any]:
    """The settings file (default ``agents/hyperparams/rllib_ppo.yml``) with top-level ``overrides``;
    unknown keys, a bad env and impossible batch sizes are refused naming the key."""
    src = HYPERPARAMS if path is None else Path(path)
    cfg = load_yaml(src, "settings file") or {}
    if not isinstance(cfg, dict):
        raise ValueError(f"settings file {str(src)!r} must be a mapping, got {type(cfg).__name__}")
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    unknown = sorted(set(cfg) - KNOWN)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {src}; known keys: {sorted(KNOWN)}")
    for section, known in (("training", set(TRAINING_KEYS)), ("model", set(MODEL_KEYS))):
        bad = sorted(set(cfg.get(section) or {}) - known)
        if bad:
            raise ValueError(f"unknown key(s) {bad} in {section} of {src}; known keys: {sorted(known)}")
    EnvConfig.from_dict(dict(cfg.get("env") or {}))  # a clear error naming the bad env field
    for key in ("n_envs", "num_env_runners"):
        val = cfg.get(key, 1 if key == "n_envs" else 0)
        lo = 1 if key == "n_envs" else 0
        if isinstance(val, bool) or not isinstance(val, int) or val < lo:
            raise ValueError(f"{key} = {val!r} in {src} must be an integer in [{lo}, inf)")
    if cfg.get("runner", "batched") not in RUNNERS:
        raise ValueError(f"runner = {cfg.get('runner')!r} in {src} is not one of {list(RUNNERS)}")
    tr = cfg.get("training") or {}
    if int(tr.get("minibatch_size", 128)) > int(tr.get("train_batch_size", 4000)):
        raise ValueError(f"training.minibatch_size = {tr.get('minibatch_size')} must be <= training.train_batch_size = {tr.get('train_batch_size')}")
    return cfg


@contextlib.contextmanager
def ray_session(num_cpus: int = 2) -> Iterator[str | None]:
    """A private local Ray (:func:`agents.ray_local.ray_session`: 127.0.0.1, its own temp folder under
    /tmp/ray-rllib-*, a reaper) for the duration, or the Ray already running in this process. Yields
    the temp folder (None when Ray was running)."""
    from agents.ray_local import ray_session as _session

    with _session(None, int(num_cpus), prefix="ray-rllib-") as tmp:
        yield tmp


def settings_env(cfg: Mapping[str, Any]) -> EnvConfig:
    """The EnvConfig of a settings mapping's ``env`` section."""
    return EnvConfig.from_dict(dict(cfg.get("env") or {}))


def module_spec(cfg: Mapping[str, Any], algo: str, env_cfg: EnvConfig | None = None):
    """The RLModuleSpec of the shared module for ``algo`` on the env of ``cfg`` (``env_cfg``: that
    env already parsed)."""
    from gymnasium import spaces
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from agents.rllib.module import EncloseRLModule
    from agents.rllib.runner import slot_observation_space

    env_cfg = settings_env(cfg) if env_cfg is None else env_cfg
    central = algo == "mappo"
    obs_space = slot_observation_space(env_cfg, global_state=central)
    own = slot_observation_space(env_cfg, global_state=False).shape[0]
    model = {"obs_dim": own, "critic": "central" if central else "local", **dict(cfg.get("model") or {})}
    return RLModuleSpec(
        module_class=EncloseRLModule,
        observation_space=obs_space,
        action_space=spaces.Box(-1.0, 1.0, (2,), "float32"),
        model_config=model,
    )


def algo_config(cfg: Mapping[str, Any], algo: str, seed: int = 0, runner: str | None = None,
                num_env_runners: int | None = None, env_cfg: EnvConfig | None = None):
    """RLlib's PPOConfig for ``algo`` with ``cfg``'s settings, on the batched runner or RLlib's
    multi-agent runner (``runner="pettingzoo"``); ``env_cfg``: the env of ``cfg`` already parsed."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is not one of {list(ALGOS)}")
    runner = runner or str(cfg.get("runner", "batched"))
    if runner not in RUNNERS:
        raise ValueError(f"runner = {runner!r} is not one of {list(RUNNERS)}")
    if runner == "pettingzoo" and algo == "mappo":
        raise ValueError("runner = 'pettingzoo' is for algo 'ppo'; MAPPO's critic reads the state the batched runner lays out")
    require_ray()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    from ray.rllib.algorithms.ppo import PPOConfig

    n_runners = int(cfg.get("num_env_runners", 0) if num_env_runners is None else num_env_runners)
    env_cfg = settings_env(cfg) if env_cfg is None else env_cfg
    env = env_cfg.to_dict()
    n_envs = int(cfg.get("n_envs", 8))
    tr = dict(cfg.get("training") or {})
    spec = module_spec(cfg, algo, env_cfg)
    config = PPOConfig().framework("torch").debugging(seed=int(seed), log_level="ERROR")
    if runner == "pettingzoo" and "train_batch_size" in tr:
        # RLlib's multi-agent runner counts env steps of all N robots: the same samples per batch
        # (the minibatch counts the module's rows, all robots', as for the batched runner; RLlib
        # still asks that it be no larger than the batch in env steps)
        tr["train_batch_size"] = -(-int(tr["train_batch_size"]) // env_cfg.n_robots)
        tr["minibatch_size"] = min(int(tr.get("minibatch_size", 128)), tr["train_batch_size"])
    config = config.training(**{TRAINING_KEYS[k]: v for k, v in tr.items()})
    config = config.learners(num_learners=0, num_gpus_per_learner=0)
    if runner == "batched":
        from agents.rllib.runner import BatchedEnvRunner

        n_slots = n_envs * env_cfg.n_robots
        config = config.environment(
            env=None,
            observation_space=spec.observation_space,
            action_space=spec.action_space,
            env_config={"env": env, "n_envs": n_envs, "global_state": algo == "mappo", "seed": int(seed)},
        )
        config = config.env_runners(
            env_runner_cls=BatchedEnvRunner,
            num_env_runners=n_runners,
            num_envs_per_env_runner=n_slots,
            num_cpus_per_env_runner=1,
            rollout_fragment_length="auto",
        )
        config = config.rl_module(rl_module_spec=spec)
    else:
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
        from ray.tune.registry import register_env

        from enclose_env.envs.parallel_env import EncloseParallelEnv

        register_env("enclose_parallel", lambda ctx: ParallelPettingZooEnv(EncloseParallelEnv(**dict(ctx))))
        config = config.environment("enclose_parallel", env_config=env)
        config = config.env_runners(num_env_runners=n_runners, num_cpus_per_env_runner=1, rollout_fragment_length="auto")
        config = config.multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kw: "shared")
        config = config.rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": spec}))
    return config


def _learner_module(algo_obj, spec, module_id: str):
    """The learner's trained module, rebuilt from the spec (so no RLlib object is exported)."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE

    state = algo_obj.learner_group.get_state(components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}")
    module = spec.build()
    module.set_state(state[COMPONENT_LEARNER][COMPONENT_RL_MODULE][module_id])
    module.eval()
    return module


def export_policy(module, env_cfg: EnvConfig, path: str | os.PathLike, num_timesteps: int, training: dict[str, Any]) -> Path:
    """Write the module's actor in the project's model format (the ``mlp`` entry)."""
    import ray
    from gymnasium import spaces

    from agents.models.mlp import save_mlp_policy
    from agents.rllib.runner import slot_observation_space

    return save_mlp_policy(
        module.actor_layers(),
        module.activation,
        slot_observation_space(env_cfg, global_state=False),
        spaces.Box(-1.0, 1.0, (2,), "float32"),
        path,
        num_timesteps=int(num_timesteps),
        training=training,
        versions={"ray": ray.__version__},
    )


def _iteration_row(result: Mapping[str, Any], wall: float, n_robots: int, runner: str) -> dict[str, Any]:
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        ENV_RUNNER_SAMPLING_TIMER,
        EPISODE_RETURN_MEAN,
        NUM_ENV_STEPS_SAMPLED,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        TIMERS,
    )

    from agents.rllib.runner import SAMPLE_WALL_S

    er = result.get(ENV_RUNNER_RESULTS, {})
    steps = int(er.get(NUM_ENV_STEPS_SAMPLED, 0))
    lifetime = int(result.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, er.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)))
    timers = result.get(TIMERS, {})
    # time steps per robot slot: the batched runner counts slots, RLlib's multi-agent runner env steps
    slot = steps if runner == "batched" else steps * n_robots
    ret = er.get(EPISODE_RETURN_MEAN, float("nan"))
    if runner == "pettingzoo":  # RLlib sums the agents' returns; report one robot's, as the batched runner
        ret = ret / n_robots
    return {
        "iteration": int(result.get("training_iteration", 0)),
        "timesteps": lifetime if runner == "batched" else lifetime * n_robots,
        "iteration_timesteps": slot,
        "env_steps": slot // n_robots,
        "episode_return_mean": float(ret),
        "wall_s": float(wall),
        # the batched runners' own sum of sample() wall times this iteration; RLlib's timer is a mean
        "sample_s": float(er.get(SAMPLE_WALL_S, timers.get(ENV_RUNNER_SAMPLING_TIMER, float("nan")))),
    }


def train_rllib(
    env_config: Mapping[str, Any] | EnvConfig | None,
    timesteps: int,
    run_dir: str | os.PathLike,
    seed: int = 0,
    algo: str = "ppo",
    settings: str | os.PathLike | None = None,
    num_env_runners: int | None = None,
    runner: str | None = None,
    progress: bool = True,
    argv: list[str] | None = None,
) -> Path:
    """Train ``algo`` ("ppo" | "mappo") with RLlib for ``timesteps`` robot-slot steps (rounded up to
    whole training batches) and write ``run_dir`` (see the module docstring); returns the path of
    ``model.safetensors``. ``env_config``: EnvConfig fields replacing the settings file's ``env``
    (None: the file's); ``settings``: the settings file (default ``agents/hyperparams/rllib_ppo.yml``).
    Everything is checked before ``run_dir`` is created; a failed run removes the folder it created."""
    from tqdm.auto import tqdm

    from agents.models.format import plain_json
    from agents.models.run_files import first_missing, holds_run

    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is not one of {list(ALGOS)}")
    if isinstance(timesteps, bool) or int(timesteps) < 1:
        raise ValueError(f"timesteps = {timesteps!r} is outside the allowed range [1, inf)")
    check_run_seed(seed)
    cfg = load_settings(settings, num_env_runners=num_env_runners, runner=runner)
    if env_config is not None:
        env = env_config.to_dict() if isinstance(env_config, EnvConfig) else {**dict(cfg.get("env") or {}), **dict(env_config)}
        env_cfg = EnvConfig.from_dict(env)  # validated here, before anything runs
        cfg["env"] = env_cfg.to_dict()
    else:
        env_cfg = settings_env(cfg)  # load_settings checked it
    out = Path(run_dir)
    if holds_run(out):
        raise ValueError(f"run_dir = {str(out)!r} already holds a run; choose another --out")
    batch = int((cfg.get("training") or {}).get("train_batch_size", 4000))
    iterations = -(-int(timesteps) // batch)
    if iterations * batch != int(timesteps):
        print(f"note: training in whole batches of train_batch_size = {batch} time steps: {iterations * batch} in all (asked {timesteps})", file=sys.stderr)
    config = algo_config(cfg, algo, seed=seed, env_cfg=env_cfg)
    run_runner = str(cfg.get("runner", "batched"))
    spec = module_spec(cfg, algo, env_cfg)
    import ray
    import torch

    settings_out = plain_json({"engine": "rllib", "algo": algo, "seed": int(seed), "timesteps": int(timesteps), **cfg, "env": env_cfg.to_dict()})
    cmd = {
        "argv": argv if argv is not None else sys.argv,
        "engine": "rllib",
        "algo": algo,
        "timesteps": int(timesteps),
        "timesteps_planned": iterations * batch,
        "seed": int(seed),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "ray": ray.__version__,
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    new_folder = first_missing(out)
    n_runners = int(cfg.get("num_env_runners", 0))
    rows: list[dict[str, Any]] = []
    try:
        with ray_session(num_cpus=max(2, n_runners + 1)):  # RLlib's Algorithm starts Ray even without actors
            algo_obj = config.build_algo()
            try:
                from enclose_env.util.atomic import write_text_atomic
                from torch.utils.tensorboard import SummaryWriter

                out.mkdir(parents=True, exist_ok=True)
                write_text_atomic(out / "config.yml", yaml.safe_dump(settings_out, sort_keys=False))
                write_text_atomic(out / "command.json", json.dumps([cmd], indent=2))
                tb = SummaryWriter(str(out / "tb" / "run_1"))
                t0 = time.perf_counter()
                with tqdm(total=iterations * batch, unit="step", disable=not progress, desc=f"rllib {algo}") as bar:
                    for _ in range(iterations):
                        t1 = time.perf_counter()
                        result = algo_obj.train()
                        row = _iteration_row(result, time.perf_counter() - t1, env_cfg.n_robots, run_runner)
                        # the rest of the iteration (learner, weight sync, bookkeeping): exact only when
                        # sampling runs in this process (runners' times overlap otherwise)
                        row["other_s"] = row["wall_s"] - row["sample_s"] if run_runner == "batched" and n_runners == 0 else float("nan")
                        rows.append(row)
                        for key in ("episode_return_mean", "sample_s", "other_s", "wall_s"):
                            if row[key] == row[key]:  # not NaN (no episode has finished yet)
                                tb.add_scalar(f"rllib/{key}", row[key], row["timesteps"])
                        bar.update(row["iteration_timesteps"])
                wall = time.perf_counter() - t0
                tb.close()
                module_id = "default_policy" if run_runner == "batched" else "shared"
                module = _learner_module(algo_obj, spec, module_id)
            finally:
                algo_obj.stop()
        total = rows[-1]["timesteps"] if rows else 0
        training = {k: settings_out[k] for k in ("engine", "algo", "seed", "runner", "n_envs") if k in settings_out}
        training["config"] = {k: settings_out.get(k) for k in ("env", "model", "training")}
        path = export_policy(module, env_cfg, out / "model.safetensors", total, training)
        from safetensors.torch import save_file

        from enclose_env.util.atomic import atomic_path

        with atomic_path(out / "rllib_module.safetensors", suffix=".safetensors") as tmp:
            # the whole RLlib module (actor, critic, log std): tensors only, for RLlib users and checks
            save_file({k: v.detach().contiguous() for k, v in module.state_dict().items()}, str(tmp))
        with open(out / ".progress.csv.tmp", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        os.replace(out / ".progress.csv.tmp", out / "progress.csv")
        sample_s = sum(r["sample_s"] for r in rows)
        other_s = sum(r["other_s"] for r in rows)
        slots = sum(r["iteration_timesteps"] for r in rows)
        timing = {
            "learn_wall_s": wall,
            "sample_s": sample_s,
            "other_s": other_s,  # learner, weight sync, bookkeeping (nan unless sampling in-process)
            "timesteps_this_run": slots,
            "total_timesteps": total,
            "timesteps_per_s": slots / wall if wall > 0 else 0.0,
            "env_steps_per_s": slots / env_cfg.n_robots / wall if wall > 0 else 0.0,
            "sample_env_steps_per_s": slots / env_cfg.n_robots / sample_s if sample_s > 0 else 0.0,
            "n_envs": int(cfg.get("n_envs", 1)),
            "n_robots": env_cfg.n_robots,
            "num_env_runners": n_runners,
            "runner": run_runner,
            "torch_threads": torch.get_num_threads(),
        }
        from enclose_env.util.atomic import write_text_atomic

        write_text_atomic(out / "timing.json", json.dumps(timing, indent=2))
    except BaseException:
        if new_folder is not None:
            shutil.rmtree(new_folder, ignore_errors=True)
        raise
    return path
