"""Training: PPO or SAC on :class:`~agents.vec_env.EncloseVecEnv`, with an optional warm start by
behaviour cloning (and DAgger) of an expert, TensorBoard logs, atomic periodic checkpoints, resume.

A run directory holds::

    model.safetensors      the final model in our pickle-free format (agents.model_format), what
                           every loader of the project reads; model.zip beside it is SB3's (pickle)
    best_model.safetensors the best on the validation episodes (and best_model.zip)
    validation.json        validation return and time-in-FOV over training
    config.yml             the resolved configuration (env, algo, policy, bc/dagger settings)
    command.json           a list, one entry per invocation (the run, then each --resume): argv,
                           the seed, the package versions, start time
    checkpoints/           model_<steps>_steps.{safetensors,zip} every ``checkpoint_freq`` slot-steps
    tb/                    TensorBoard event files
    timing.json            wall time of learn(), time inside the env, their ratio, throughput
    warm_start.json        BC / DAgger losses and action errors (when warm-started)

Time steps are counted per agent slot, as SB3 does: one vector step of B envs x N robots is B * N
time steps.
"""

from __future__ import annotations

import copy
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from enclose_env.config import EnvConfig

from .callbacks import (
    VALIDATION_SEED_BASE,
    AtomicCheckpointCallback,
    BCRegularizerCallback,
    CriticWarmupCallback,
    TqdmCallback,
    ValidationCallback,
)
from .config_check import validate_training_config
from .model_format import (
    ACTIVATIONS,
    SUFFIX,
    TimeMaskedExtractor,
    load_into,
    plain_json,
    read_description,
    require_trust,
)
from .run_files import (
    checkpoints,
    first_missing,
    command_history,
    holds_run,
    atomic_save_model,
    atomic_write_text,
    latest_checkpoint,
    resume_source,
)
from .vec_env import EncloseVecEnv

__all__ = [
    "ALGOS",
    "DEMO_SEED_OFFSET",
    "HYPERPARAMS_DIR",
    "TRAIN_SEED_LIMIT",
    "VALIDATION_SEED_BASE",
    "TimeMaskedExtractor",
    "atomic_save_model",
    "latest_checkpoint",
    "load_config",
    "make_vec_env",
    "resume_source",
    "train",
    "warm_start",
]

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
#: seeds used by training envs must stay below this; the evaluation bank starts at EVAL_SEED_BASE
TRAIN_SEED_LIMIT = 1_000_000
DEMO_SEED_OFFSET = 400_000
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"


# ---------------------------------------------------------------------------------------- config
def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read a hyperparameter YAML (see ``agents/hyperparams/ppo.yml``) and check its keys."""
    with open(path) as fh:
        cfg = yaml.safe_load(fh) or {}  # a syntax error: yaml.YAMLError, told in one line by the CLI
    validate_training_config(cfg, str(path))  # types of every section, the env's included
    known = {
        "algo",
        "env",
        "n_envs",
        "policy",
        "policy_kwargs",
        "algo_kwargs",
        "bc",
        "dagger",
        "finetune",
        "checkpoint_freq",
        "time_masked",
        "validation",
        "reward_scale",
    }
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {path}; known keys: {sorted(known)}")
    return cfg


def _policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    kw = copy.deepcopy(cfg.get("policy_kwargs", {}) or {})
    act = kw.pop("activation_fn", None)
    if act is not None:
        if act not in ACTIVATIONS:
            raise ValueError(f"policy_kwargs.activation_fn = {act!r} is not one of {sorted(ACTIVATIONS)}")
        kw["activation_fn"] = ACTIVATIONS[act]
    if cfg.get("time_masked", True):
        kw["features_extractor_class"] = TimeMaskedExtractor
        kw["share_features_extractor"] = True
    return kw


def quiet_logger() -> Logger:
    """An SB3 logger that writes nothing anywhere. A model trained without ``tensorboard_log`` and
    without ``set_logger`` gets SB3's default logger, which creates an empty folder
    ``$TMPDIR/SB3-<date>`` on every ``learn()`` and never removes it; every model this package trains
    outside a run folder's TensorBoard log gets this one instead (``model.set_logger(quiet_logger())``)."""
    return Logger(folder=None, output_formats=[])


def training_env_config(cfg: dict[str, Any]) -> EnvConfig:
    """The env a training config trains on: its ``env`` section, with every reward weight times
    ``reward_scale`` (default 1). The scale changes no optimal policy; it keeps the returns, and so
    the value targets, of order one (with the default weights and gamma 0.99 they reach -1000, the
    value loss then dominates PPO's clipped gradient and the policy barely moves)."""
    env_cfg = EnvConfig.from_dict(cfg.get("env", {}) or {})
    scale = cfg.get("reward_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < float(scale) <= 1e3:
        raise ValueError(f"reward_scale = {scale!r} is outside the allowed range (0, 1000]")
    if float(scale) != 1.0:
        w = env_cfg.reward
        env_cfg = env_cfg.replace(reward=type(w)(**{f: getattr(w, f) * float(scale) for f in w.__dataclass_fields__}))
    return env_cfg


def make_vec_env(cfg: dict[str, Any], expert: Any | None = None, n_envs: int | None = None) -> EncloseVecEnv:
    env_cfg = training_env_config(cfg)
    return EncloseVecEnv(env_cfg, n_envs=int(n_envs or cfg.get("n_envs", 8)), expert=expert)


# ---------------------------------------------------------------------------------------- warm start
def warm_start(
    model: BaseAlgorithm, cfg: dict[str, Any], expert_spec: str, seed: int, use_dagger: bool, progress: bool = False
):
    """Behaviour-clone ``expert_spec`` into ``model.policy`` (then DAgger if asked); returns the log and
    the demonstrations (the DAgger aggregate when used). ``progress``: tqdm bars for every stage."""
    from .imitation import (
        action_error,
        bc_train,
        collect_demonstrations,
        dagger,
        make_demo_expert,
    )

    bc = dict(cfg.get("bc", {}) or {})
    n_envs = int(bc.pop("n_envs", cfg.get("n_envs", 8)))
    steps = int(bc.pop("steps", 400))
    heldout_steps = int(bc.pop("heldout_steps", max(steps // 4, 1)))
    gamma = float(getattr(model, "gamma", 0.99))
    expert = make_demo_expert(expert_spec)  # infeasible plans (rare random targets) fall back to rigid
    venv = make_vec_env(cfg, expert=expert, n_envs=n_envs)
    t0 = time.perf_counter()
    demos = collect_demonstrations(
        venv, steps, gamma=gamma, seed=seed + DEMO_SEED_OFFSET, progress=progress, desc="demonstrations"
    )
    heldout = collect_demonstrations(
        venv, heldout_steps, gamma=gamma, seed=seed + DEMO_SEED_OFFSET + n_envs, progress=progress, desc="held-out"
    )
    log: dict[str, Any] = {"expert": expert_spec, "samples": len(demos), "heldout_samples": len(heldout)}
    log["heldout_error_before"] = action_error(model.policy, heldout)
    res = bc_train(model.policy, demos, seed=seed, progress=progress, **bc)
    log["bc"] = res.to_dict()
    log["heldout_error_after_bc"] = action_error(model.policy, heldout)
    if use_dagger:
        dg = dict(cfg.get("dagger", {}) or {})
        loop = {k: dg.pop(k) for k in ("iterations", "steps", "expert_probability0", "decay") if k in dg}
        demos, dlog = dagger(
            model.policy,
            venv,
            demos,
            seed=seed + DEMO_SEED_OFFSET + 2 * n_envs,
            progress=progress,
            **loop,
            **{**bc, **dg},
        )
        log["dagger"] = dlog
        log["heldout_error_after_dagger"] = action_error(model.policy, heldout)
    log["expert_plans"], log["expert_fallbacks"] = expert.plans_made, expert.fallbacks
    log["wall_s"] = time.perf_counter() - t0
    return log, demos


# ---------------------------------------------------------------------------------------- train
def _chunk(model: BaseAlgorithm, env: EncloseVecEnv) -> tuple[int, str]:
    """The time steps SB3 trains at least (one indivisible chunk), and what it is made of."""
    if isinstance(model, PPO):
        what = f"one PPO rollout (n_steps {model.n_steps} x n_envs {env.n_envs} x {env.n_robots} robots)"
        return int(model.n_steps) * env.num_envs, what
    return env.num_envs, f"one vector step (n_envs {env.n_envs} x {env.n_robots} robots)"


def train(
    algo: str,
    config: str | os.PathLike,
    timesteps: int,
    out: str | os.PathLike,
    seed: int = 0,
    warm_start_expert: str | None = None,
    use_dagger: bool = False,
    resume: str | os.PathLike | None = None,
    progress: bool = True,
    argv: list[str] | None = None,
    trust_pickle: bool = False,
) -> Path:
    """Train and return the path of ``model.safetensors``; see the module docstring for what is written.

    ``timesteps`` is the total step count: with ``resume`` the run continues from the newest of its
    checkpoints and final model up to ``timesteps`` (``reset_num_timesteps=False``); SB3 trains whole
    rollouts, so the total is rounded up to one (and refused when below one). Everything is checked
    and the warm start done before ``out`` is created; a run that fails before its first checkpoint
    removes the folder it created. ``trust_pickle``: allow resuming from SB3 zips (they hold pickle).
    """
    algo = algo.lower()
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is not one of {sorted(ALGOS)}")
    if isinstance(timesteps, bool) or int(timesteps) < 1:
        raise ValueError(f"timesteps = {timesteps!r} is outside the allowed range [1, inf)")
    cfg = load_config(config)
    n_envs = int(cfg.get("n_envs", 8))
    if not 0 <= seed < DEMO_SEED_OFFSET:
        raise ValueError(
            f"seed = {seed!r} is outside the allowed range [0, {DEMO_SEED_OFFSET})"
            " (higher seeds are reserved for demonstrations, validation and the evaluation bank)"
        )
    if cfg.get("algo", algo) != algo:
        raise ValueError(f"config {config} is for algo {cfg['algo']!r}, not {algo!r}")
    out = Path(out)
    if (resume is None or out.resolve() != Path(resume).resolve()) and holds_run(out):
        raise ValueError(f"out = {str(out)!r} already holds a run; continue it with --resume {out} or choose another --out")
    if resume is not None and warm_start_expert:
        raise ValueError(f"warm start = {warm_start_expert!r} applies to a new run; a resumed run keeps its policy")
    src = resume_source(resume, trust_pickle) if resume is not None else None

    algo_kwargs = dict(cfg.get("algo_kwargs", {}) or {})
    finetune = dict(cfg.get("finetune", {}) or {})
    critic_warmup = int(finetune.pop("critic_warmup_rollouts", 0))
    bc_reg = {k: finetune.pop(f"bc_{k}") for k in ("steps", "batch_size", "learning_rate", "decay") if f"bc_{k}" in finetune}
    training = {
        "algo": algo,
        "seed": int(seed),
        "warm_start": warm_start_expert,
        "dagger": bool(use_dagger),
        "config": plain_json(cfg),
    }
    if src is not None and src.suffix == SUFFIX:
        training = dict(read_description(src).get("training") or training)  # the run's own record
    if training.get("warm_start"):
        algo_kwargs.update(finetune)  # gentler RL settings for a cloned policy (see the YAML)
    training["algo_kwargs"] = plain_json(algo_kwargs)
    env = make_vec_env(cfg)
    cls = ALGOS[algo]
    tb = str(out / "tb")
    warm_log = None
    extra_callbacks: list[BaseCallback] = []
    try:
        if src is not None and src.suffix == ".zip":
            require_trust(src, trust_pickle)
            model = cls.load(src, env=env, tensorboard_log=tb, device="cpu")
        else:
            model = cls(
                cfg.get("policy", "MlpPolicy"),
                env,
                seed=seed,
                tensorboard_log=tb,
                device="cpu",
                policy_kwargs=_policy_kwargs(cfg),
                verbose=0,
                **algo_kwargs,
            )
            if src is not None:
                load_into(model, src)
        if src is not None:
            model.set_random_seed(seed + int(model.num_timesteps) % 100_000)
        start_steps = int(model.num_timesteps)
        remaining = int(timesteps) - start_steps
        chunk, what = _chunk(model, env)
        if src is not None and remaining <= 0:
            raise ValueError(
                f"timesteps = {timesteps} is not above the {start_steps} steps {src.name} has trained;"
                f" give the new total (the least is {start_steps + chunk})"
            )
        if remaining < chunk:
            done = f" ({remaining} beyond the {start_steps} already trained)" if src is not None else ""
            raise ValueError(
                f"timesteps = {timesteps}{done} is less than {what} = {chunk} time steps, the least SB3 trains at once;"
                f" use --timesteps >= {start_steps + chunk}, or a smaller n_steps / n_envs in the config"
            )
        planned = start_steps + -(-remaining // chunk) * chunk
        if planned != int(timesteps):
            print(
                f"note: training in whole chunks of {what} = {chunk} time steps: {planned} in all (asked {timesteps})",
                file=sys.stderr,
            )
        if src is None and warm_start_expert:
            if algo == "ppo" and critic_warmup > 0:
                extra_callbacks.append(CriticWarmupCallback(critic_warmup))
            warm_log, demos = warm_start(model, cfg, warm_start_expert, seed, use_dagger, progress=progress)
            if bc_reg.get("steps", 0) > 0:
                extra_callbacks.append(BCRegularizerCallback(demos, seed=seed, **bc_reg))
        val = dict(cfg.get("validation", {}) or {})
        if val.get("freq"):
            extra_callbacks.append(
                ValidationCallback(
                    training_env_config(cfg), int(val.get("n_envs", 8)), int(val["freq"]), out, training
                )
            )
        ck_freq = int(cfg.get("checkpoint_freq", max(int(timesteps) // 5, 1)))
        callbacks = CallbackList(
            [
                AtomicCheckpointCallback(ck_freq, out / "checkpoints", training),
                TqdmCallback(planned, initial=start_steps, disable=not progress),
                *extra_callbacks,
            ]
        )
        import stable_baselines3

        cmd = {
            "argv": argv if argv is not None else sys.argv,
            "algo": algo,
            "config": str(config),
            "timesteps": int(timesteps),
            "timesteps_planned": planned,
            "seed": int(seed),
            "warm_start": warm_start_expert,
            "dagger": bool(use_dagger),
            "resume": str(resume) if resume else None,
            "resumed_from": str(src) if src is not None else None,
            "resumed_from_steps": start_steps,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        history = command_history(Path(resume) / "command.json") if resume is not None else []
    except BaseException:
        env.close()
        raise

    # everything is checked (and the warm start done): only now does the run folder appear
    new_folder = first_missing(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if warm_log is not None:
            atomic_write_text(out / "warm_start.json", json.dumps(warm_log, indent=2))
        atomic_write_text(out / "config.yml", yaml.safe_dump({"algo": algo, **cfg}, sort_keys=False))
        atomic_write_text(out / "command.json", json.dumps([*history, cmd], indent=2))
        env.env_time, env.env_steps = 0.0, 0
        t0 = time.perf_counter()
        model.learn(remaining, callback=callbacks, reset_num_timesteps=src is None, tb_log_name="run")
        wall = time.perf_counter() - t0
        atomic_save_model(model, out / "model.zip", training)
        timing = {
            "learn_wall_s": wall,
            "env_s": env.env_time,
            "env_fraction": env.env_time / wall if wall > 0 else 0.0,
            "vector_steps": env.env_steps,
            "timesteps_this_run": int(model.num_timesteps) - start_steps,
            "total_timesteps": int(model.num_timesteps),
            "timesteps_per_s": (int(model.num_timesteps) - start_steps) / wall if wall > 0 else 0.0,
            "warm_start_s": warm_log["wall_s"] if warm_log else 0.0,
            "n_envs": n_envs,
            "n_robots": env.n_robots,
            "torch_threads": torch.get_num_threads(),
        }
        atomic_write_text(out / "timing.json", json.dumps(timing, indent=2))
    except BaseException:
        # a run with a checkpoint can be resumed; one without leaves nothing behind
        if new_folder is not None and not checkpoints(out, SUFFIX):
            shutil.rmtree(new_folder, ignore_errors=True)
        raise
    finally:
        env.close()
    return out / f"model{SUFFIX}"
