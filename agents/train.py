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
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from enclose_env.atomic import atomic_path, write_text_atomic
from enclose_env.config import EnvConfig
from .model_format import (
    ACTIVATIONS,
    SUFFIX,
    TimeMaskedExtractor,
    load_into,
    read_description,
    require_trust,
    save_policy,
)
from .vec_env import EncloseVecEnv

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
#: seeds used by training envs must stay below this; the evaluation bank starts at EVAL_SEED_BASE
TRAIN_SEED_LIMIT = 1_000_000
DEMO_SEED_OFFSET = 400_000
#: validation episodes (best-model selection) use seeds from here up, below TRAIN_SEED_LIMIT
VALIDATION_SEED_BASE = 900_000
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"


# ---------------------------------------------------------------------------------------- config
def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read a hyperparameter YAML (see ``agents/hyperparams/ppo.yml``) and check its keys."""
    with open(path) as fh:
        cfg = yaml.safe_load(fh) or {}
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
    }
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {path}; known keys: {sorted(known)}")
    EnvConfig.from_dict(cfg.get("env", {}))  # validates the env section early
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


def make_vec_env(cfg: dict[str, Any], expert: Any | None = None, n_envs: int | None = None) -> EncloseVecEnv:
    env_cfg = EnvConfig.from_dict(cfg.get("env", {}))
    return EncloseVecEnv(env_cfg, n_envs=int(n_envs or cfg.get("n_envs", 8)), expert=expert)


# ---------------------------------------------------------------------------------------- io
def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    write_text_atomic(path, text)


def atomic_save_model(model: BaseAlgorithm, path: str | os.PathLike, training: dict[str, Any] | None = None) -> Path:
    """Save ``model`` twice, each atomically: SB3's zip at ``path`` (for SB3 users; it holds pickle)
    and our pickle-free ``.safetensors`` beside it (weights, optimiser state and the description with
    ``training``), which is what every loader of the project reads by default."""
    with atomic_path(path, suffix=".zip") as tmp:
        model.save(tmp)
    save_policy(model, Path(path).with_suffix(SUFFIX), config=training)
    return Path(path)


_CK = re.compile(r"model_(\d+)_steps\.(zip|safetensors)")


def _checkpoints(run_dir: str | os.PathLike, suffix: str) -> list[tuple[int, Path]]:
    out = []
    for p in (Path(run_dir) / "checkpoints").glob(f"model_*_steps{suffix}"):
        m = _CK.fullmatch(p.name)
        if m:
            out.append((int(m.group(1)), p))
    return sorted(out)


def latest_checkpoint(run_dir: str | os.PathLike, suffix: str = SUFFIX) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (ours by default; or None)."""
    ck = _checkpoints(run_dir, suffix)
    return ck[-1][1] if ck else None


def _zip_steps(path: Path) -> int:
    """``num_timesteps`` of an SB3 zip from its ``data`` JSON (a plain value: nothing is unpickled)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            return int(json.loads(zf.read("data").decode())["num_timesteps"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return -1


def resume_source(run_dir: str | os.PathLike, trust_pickle: bool = False) -> Path:
    """The file to resume ``run_dir`` from: the newest of its checkpoints and its final model (by
    step count), in our format; SB3 zips only when there is none of ours and ``trust_pickle``."""
    run = Path(run_dir)
    ours = [(s, p) for s, p in _checkpoints(run, SUFFIX)]
    final = run / f"model{SUFFIX}"
    if final.is_file():
        ours.append((int(read_description(final).get("num_timesteps", -1)), final))
    if ours:
        return max(ours, key=lambda sp: (sp[0], sp[1] == final))[1]
    zips = [(s, p) for s, p in _checkpoints(run, ".zip")]
    if (run / "model.zip").is_file():
        zips.append((_zip_steps(run / "model.zip"), run / "model.zip"))
    if not zips:
        raise ValueError(
            f"resume = {str(run_dir)!r} holds no model to resume from (model{SUFFIX}, model.zip or"
            f" checkpoints/model_<steps>_steps{SUFFIX})"
        )
    best = max(zips, key=lambda sp: sp[0])[1]
    if not trust_pickle:
        raise ValueError(
            f"resume = {str(run_dir)!r} holds only SB3 .zip models ({best.name}), whose loading can run code from the"
            f" file (pickle); resume a run that has model{SUFFIX} or checkpoints/*{SUFFIX} (the pickle-free format"
            " enclose train writes), or pass --trust-pickle (trust_pickle=True in Python) if you trust these files"
        )
    return best


# ---------------------------------------------------------------------------------------- callbacks
class AtomicCheckpointCallback(BaseCallback):
    """Save ``checkpoints/model_<steps>_steps.{safetensors,zip}`` once ``save_freq`` more time steps
    have passed (atomic writes). The check runs when a rollout starts and when training ends, i.e.
    after the update of the previous rollout: a checkpoint holds the weights that its step count
    has trained, and there is at most one per rollout however small ``save_freq`` is."""

    def __init__(self, save_freq: int, save_path: str | os.PathLike, training: dict[str, Any] | None = None):
        super().__init__()
        if save_freq < 1:
            raise ValueError(f"checkpoint_freq = {save_freq!r} is outside the allowed range [1, inf)")
        self.save_freq, self.save_path, self.training = int(save_freq), Path(save_path), training
        self._next = None

    def _on_training_start(self) -> None:
        self.save_path.mkdir(parents=True, exist_ok=True)
        self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _maybe_save(self) -> None:
        if self.num_timesteps >= self._next:
            atomic_save_model(self.model, self.save_path / f"model_{self.num_timesteps}_steps.zip", self.training)
            self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_rollout_start(self) -> None:
        self._maybe_save()

    def _on_training_end(self) -> None:
        self._maybe_save()

    def _on_step(self) -> bool:
        return True


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over time steps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int, initial: int = 0, disable: bool = False):
        super().__init__()
        self.total, self.initial, self.disable = int(total), int(initial), disable
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(
            total=self.total, initial=self.initial, unit="step", disable=self.disable, dynamic_ncols=True, desc="train"
        )

    def _on_step(self) -> bool:
        self.bar.n = min(self.num_timesteps, self.total)
        self.bar.refresh() if self.num_timesteps % (50 * self.training_env.num_envs) == 0 else None
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.n = min(self.num_timesteps, self.total)
            self.bar.close()


class CriticWarmupCallback(BaseCallback):
    """Freeze the actor for the first ``rollouts`` PPO updates after a warm start, so the critic
    catches up with the cloned policy before policy gradients (whose advantages come from the critic)
    may move it. Frozen parameters get no gradient, so Adam leaves them untouched."""

    def __init__(self, rollouts: int):
        super().__init__()
        self.rollouts = int(rollouts)
        self.seen = 0
        self._frozen: list[torch.nn.Parameter] = []

    def _actor_params(self) -> list[torch.nn.Parameter]:
        pol = self.model.policy
        params = list(pol.action_net.parameters()) + list(pol.mlp_extractor.policy_net.parameters())
        if hasattr(pol, "log_std"):
            params.append(pol.log_std)
        return params

    def _on_training_start(self) -> None:
        if self.rollouts > 0:
            self._frozen = self._actor_params()
            for p in self._frozen:
                p.requires_grad_(False)

    def _on_rollout_start(self) -> None:
        # called before each collection: the update of the previous rollout is done by now
        self.seen += 1
        if self._frozen and self.seen > self.rollouts:
            self._unfreeze()

    def _unfreeze(self) -> None:
        for p in self._frozen:
            p.requires_grad_(True)
        self._frozen = []

    def _on_training_end(self) -> None:
        self._unfreeze()

    def _on_step(self) -> bool:
        return True


class BCRegularizerCallback(BaseCallback):
    """Keep RL fine-tuning anchored to the demonstrations (in the spirit of DAPG, Rajeswaran et al.
    2018): after every PPO/SAC update, ``steps`` minibatch steps of the behaviour-cloning loss on the
    expert data, with a learning rate that decays by ``decay`` per update. RL can then improve on the
    expert where its reward says so, without the early noisy advantages undoing the cloned policy."""

    def __init__(
        self,
        demos,
        steps: int = 10,
        batch_size: int = 512,
        learning_rate: float = 1e-4,
        decay: float = 0.97,
        seed: int = 0,
    ):
        super().__init__()
        if steps < 0:
            raise ValueError(f"finetune.bc_steps = {steps!r} is outside the allowed range [0, inf)")
        if not 0 < decay <= 1:
            raise ValueError(f"finetune.bc_decay = {decay!r} is outside the allowed range (0, 1]")
        self.demos, self.steps, self.batch_size = demos, int(steps), int(batch_size)
        self.lr, self.decay = float(learning_rate), float(decay)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.updates = 0
        self.opt = None

    def _on_training_start(self) -> None:
        from .imitation import policy_actions

        self._policy_actions = policy_actions
        pol = self.model.policy
        params = (
            list(pol.actor.parameters())
            if hasattr(pol, "actor")
            else [
                p
                for n, p in pol.named_parameters()
                if not n.startswith(("value_net", "mlp_extractor.value_net", "log_std"))
            ]
        )
        self.opt = torch.optim.Adam(params, lr=self.lr)
        self.obs = torch.as_tensor(self.demos.obs)
        self.act = torch.as_tensor(self.demos.actions)

    def _bc_steps(self) -> None:
        lr = self.lr * self.decay**self.updates
        self.updates += 1
        if self.steps == 0 or lr < 1e-7:
            return
        if not any(p.requires_grad for g in self.opt.param_groups for p in g["params"]):
            return  # the actor is frozen (critic warm-up): nothing to regularise yet
        for g in self.opt.param_groups:
            g["lr"] = lr
        pol = self.model.policy
        pol.set_training_mode(True)
        for _ in range(self.steps):
            idx = torch.randint(0, self.obs.shape[0], (self.batch_size,), generator=self.gen)
            loss = torch.mean((self._policy_actions(pol, self.obs[idx]) - self.act[idx]) ** 2)
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        pol.set_training_mode(False)

    def _on_rollout_start(self) -> None:
        if self.num_timesteps > 0:  # the first call comes before any update
            self._bc_steps()

    def _on_step(self) -> bool:
        return True


class ValidationCallback(BaseCallback):
    """Every ``freq`` time steps, roll the deterministic policy out on fixed validation episodes of
    the training distribution (seeds from VALIDATION_SEED_BASE, disjoint from training, demonstration
    and evaluation seeds), log the mean return and time-in-FOV to TensorBoard and validation.json, and
    keep the best one as ``best_model.zip`` (rl-zoo's convention). The evaluation bank is never used
    for this selection."""

    def __init__(self, env_cfg: EnvConfig, n_envs: int, freq: int, out: Path, training: dict[str, Any] | None = None):
        super().__init__()
        self.training = training
        if n_envs < 1 or freq < 1:
            raise ValueError(f"validation n_envs = {n_envs!r} and freq = {freq!r} must be integers in [1, inf)")
        self.env_cfg, self.n_envs, self.freq, self.out = env_cfg, int(n_envs), int(freq), Path(out)
        self.best = -np.inf
        self.history: list[dict[str, float]] = []
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.freq + 1) * self.freq
        log = self.out / "validation.json"
        if log.exists():  # resumed run: keep the best so far
            old = json.loads(log.read_text())
            self.history = old.get("history", [])
            self.best = max([h["return"] for h in self.history], default=-np.inf)

    def validate(self) -> dict[str, float]:
        from enclose_env.core import EncloseCore

        core = EncloseCore(self.env_cfg, self.n_envs)
        obs, _ = core.reset(seeds=[VALIDATION_SEED_BASE + j for j in range(self.n_envs)])
        B, N = core.B, core.N
        ret, fov = 0.0, 0.0
        for _ in range(core.horizon):
            act, _ = self.model.predict(obs.reshape(B * N, -1), deterministic=True)
            obs, rew, _, _, info = core.step(np.asarray(act, dtype=np.float64).reshape(B, N, 2))
            ret += float(rew.mean())
            fov += float(info["in_fov"].mean())
        return {"timesteps": int(self.num_timesteps), "return": ret, "time_in_fov": 100.0 * fov / core.horizon}

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
            res = self.validate()
            self.history.append(res)
            self.logger.record("validation/return", res["return"])
            self.logger.record("validation/time_in_fov", res["time_in_fov"])
            if res["return"] > self.best:
                self.best = res["return"]
                atomic_save_model(self.model, self.out / "best_model.zip", self.training)
            best = max(self.history, key=lambda h: h["return"])
            atomic_write_text(
                self.out / "validation.json", json.dumps({"best": best, "history": self.history}, indent=2)
            )
        return True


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


def _history(path: Path) -> list[dict[str, Any]]:
    """The command history of a run (older runs wrote one object, not a list)."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    return old if isinstance(old, list) else [old]


def _holds_run(d: Path) -> bool:
    return any((d / n).exists() for n in ("model.zip", f"model{SUFFIX}", "checkpoints"))


def _first_missing(p: Path) -> Path | None:
    """The outermost folder of ``p`` that does not exist yet (what a failed run removes), or None."""
    if p.exists():
        return None
    while not p.parent.exists():
        p = p.parent
    return p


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
    if resume is None and _holds_run(out):
        raise ValueError(f"out = {str(out)!r} already holds a run; continue it with --resume {out} or choose another --out")
    if resume is not None and warm_start_expert:
        raise ValueError(f"warm start = {warm_start_expert!r} applies to a new run; a resumed run keeps its policy")
    src = resume_source(resume, trust_pickle) if resume is not None else None

    algo_kwargs = dict(cfg.get("algo_kwargs", {}) or {})
    finetune = dict(cfg.get("finetune", {}) or {})
    critic_warmup = int(finetune.pop("critic_warmup_rollouts", 0))
    bc_reg = {k: finetune.pop(f"bc_{k}") for k in ("steps", "batch_size", "learning_rate", "decay") if f"bc_{k}" in finetune}
    if warm_start_expert:
        algo_kwargs.update(finetune)  # gentler RL settings for a cloned policy (see the YAML)
    training = {
        "algo": algo,
        "seed": int(seed),
        "warm_start": warm_start_expert,
        "dagger": bool(use_dagger),
        "algo_kwargs": algo_kwargs,
        "config": cfg,
    }
    if src is not None and src.suffix == SUFFIX:
        training = dict(read_description(src).get("training") or training)
        algo_kwargs = dict(training.get("algo_kwargs", algo_kwargs))  # what the run was built with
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
                    EnvConfig.from_dict(cfg.get("env", {})), int(val.get("n_envs", 8)), int(val["freq"]), out, training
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
        history = _history(Path(resume) / "command.json") if resume is not None else []
    except BaseException:
        env.close()
        raise

    # everything is checked (and the warm start done): only now does the run folder appear
    new_folder = _first_missing(out)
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
        if new_folder is not None and not _checkpoints(out, SUFFIX):
            shutil.rmtree(new_folder, ignore_errors=True)
        raise
    finally:
        env.close()
    return out / f"model{SUFFIX}"
