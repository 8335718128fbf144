"""Training: PPO or SAC on :class:`~enclose_env.envs.vec_env.EncloseVecEnv`, with an optional warm start by
behaviour cloning (and DAgger) of an expert, TensorBoard logs, atomic periodic checkpoints, resume.

A run directory holds::

    model.safetensors      the final model in our pickle-free format (agents.models.format), what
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
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from enclose_env.util.numerics import NUMERICS
from enclose_env.config import EnvConfig

from agents.sb3.callbacks import (
    AtomicCheckpointCallback,
    BCRegularizerCallback,
    CriticWarmupCallback,
    TqdmCallback,
    ValidationCallback,
)
from agents.sb3.config_check import validate_training_config
from agents.models.format import (
    ACTIVATIONS,
    SUFFIX,
    TimeMaskedExtractor,
    load_into,
    plain_json,
    read_description,
    check_sb3_zip,
    require_trust,
)
from agents.models.run_files import (
    RunFolderBusy,
    RunLock,
    checkpoints,
    first_missing,
    command_history,
    holds_run,
    atomic_save_model,
    atomic_write_text,
    latest_checkpoint,
    resume_source,
)
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.util.safe_load import load_yaml

from agents.seeds import DEMO_SEED_OFFSET, check_run_seed

__all__ = [
    "ALGOS",
    "HYPERPARAMS_DIR",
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
HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"


# ---------------------------------------------------------------------------------------- config
def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read a hyperparameter YAML (see ``agents/hyperparams/ppo.yml``) and check its keys."""
    # no aliases, bounded size and depth (enclose_env.util.safe_load); a syntax error: yaml.YAMLError,
    # told in one line by the CLI
    cfg = load_yaml(path, "training config") or {}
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
        "residual",
        "safety_filter",
        "mixture",
    }
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {path}; known keys: {sorted(known)}")
    from agents.sb3.residual import filter_settings, mixture_groups, residual_settings

    residual_settings(cfg)  # the sections' ranges, checked before anything is built
    filter_settings(cfg)
    mixture_groups(cfg, training_env_config(cfg), int(cfg.get("n_envs", 8)))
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


def make_vec_env(cfg: dict[str, Any], expert: Any | None = None, n_envs: int | None = None,
                 residual: bool = True) -> EncloseVecEnv:
    """The training VecEnv of a config: an EncloseVecEnv, or the stack its ``mixture``,
    ``safety_filter`` and ``residual`` sections ask for (:func:`agents.sb3.residual.build_training_env`;
    ``residual=False``: without the residual wrapper, for demonstrations)."""
    from agents.sb3.residual import build_training_env

    env_cfg = training_env_config(cfg)
    return build_training_env(cfg, env_cfg, int(n_envs or cfg.get("n_envs", 8)), expert=expert, residual=residual)


# ---------------------------------------------------------------------------------------- warm start
def warm_start(
    model: BaseAlgorithm, cfg: dict[str, Any], expert_spec: str, seed: int, use_dagger: bool, progress: bool = False
):
    """Behaviour-clone ``expert_spec`` into ``model.policy`` (then DAgger if asked); returns the log and
    the demonstrations (the DAgger aggregate when used). ``progress``: tqdm bars for every stage."""
    from agents.sb3.imitation import (
        action_error,
        bc_train,
        collect_demonstrations,
        dagger,
    )
    from baselines.policy_spec import make_analytic_policy

    bc = dict(cfg.get("bc", {}) or {})
    n_envs = int(bc.pop("n_envs", cfg.get("n_envs", 8)))
    steps = int(bc.pop("steps", 400))
    heldout_steps = int(bc.pop("heldout_steps", max(steps // 4, 1)))
    gamma = float(getattr(model, "gamma", 0.99))
    # infeasible plans (rare random targets) fall back to the rigid formation
    expert = make_analytic_policy(expert_spec, default_fallback="rigid")
    venv = make_vec_env(cfg, expert=expert, n_envs=n_envs, residual=False)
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
    check_run_seed(seed)  # higher seeds are reserved for demonstrations, validation and the evaluation bank
    if cfg.get("algo", algo) != algo:
        raise ValueError(f"config {config} is for algo {cfg['algo']!r}, not {algo!r}")
    out = Path(out)
    if (resume is None or out.resolve() != Path(resume).resolve()) and holds_run(out):
        raise ValueError(f"out = {str(out)!r} already holds a run; continue it with --resume {out} or choose another --out")
    if resume is not None and warm_start_expert:
        raise ValueError(f"warm start = {warm_start_expert!r} applies to a new run; a resumed run keeps its policy")
    from agents.sb3.residual import residual_settings, zero_action_head

    residual = residual_settings(cfg)
    if residual is not None and (warm_start_expert or algo != "ppo"):
        raise ValueError(f"residual = {residual!r}: a residual PPO starts from its expert (a zero residual); "
                         f"it takes no warm start and no algo but ppo (got warm start {warm_start_expert!r}, algo {algo!r})")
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
    if training.get("warm_start") or residual is not None:
        algo_kwargs.update(finetune)  # gentler RL settings for a cloned policy or a residual on the expert
    training["algo_kwargs"] = plain_json(algo_kwargs)
    env = make_vec_env(cfg)
    cls = ALGOS[algo]
    tb = str(out / "tb")
    warm_log = None
    extra_callbacks: list[BaseCallback] = []
    try:
        if src is not None and src.suffix == ".zip":
            require_trust(src, trust_pickle)
            check_sb3_zip(src)  # declared sizes bounded before SB3 inflates anything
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
            elif residual is not None:
                zero_action_head(model)  # the first policy is the expert itself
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
        if src is None and residual is not None and critic_warmup > 0:
            extra_callbacks.append(CriticWarmupCallback(critic_warmup))  # the actor is the expert: value first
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
                    training_env_config(cfg), int(val.get("n_envs", 8)), int(val["freq"]), out, training,
                    training_config=cfg,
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
            "numerics": dict(NUMERICS),  # the kernel paths pinned at import (enclose_env/util/numerics.py)
            "stable_baselines3": stable_baselines3.__version__,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        history = command_history(Path(resume) / "command.json") if resume is not None else []
    except BaseException:
        env.close()
        raise

    # everything is checked (and the warm start done): only now does the run folder appear
    new_folder = first_missing(out)
    lock = RunLock(out)
    previous_term = _raise_on_sigterm()
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock.__enter__()  # one writer per run folder (released when this process ends, however it ends)
        if (resume is None or out.resolve() != Path(resume).resolve()) and holds_run(out):
            raise RunFolderBusy(f"out = {str(out)!r} already holds a run (written while this one started); "
                                f"continue it with --resume {out} or choose another --out")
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
    except BaseException as exc:
        # a run with a checkpoint can be resumed; one without leaves nothing behind (not when the
        # folder belongs to the run that holds it)
        if new_folder is not None and not checkpoints(out, SUFFIX) and not isinstance(exc, RunFolderBusy):
            shutil.rmtree(new_folder, ignore_errors=True)
        raise
    finally:
        lock.__exit__(None, None, None)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
        env.close()
    return out / f"model{SUFFIX}"


def _raise_on_sigterm():
    """SIGTERM raises SystemExit(143) in the main thread while a run writes its folder, so that the
    cleanup above runs (a run stopped before its first checkpoint leaves nothing behind); returns the
    previous handler (None off the main thread, where signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, stop)
