"""Training: PPO or SAC on :class:`~agents.vec_env.EncloseVecEnv`, with an optional warm start by
behaviour cloning (and DAgger) of an expert, TensorBoard logs, atomic periodic checkpoints, resume.

A run directory holds::

    model.zip              the final model (atomic write)
    best_model.zip         the best on the validation episodes (with a ``validation`` section)
    validation.json        validation return and time-in-FOV over training
    config.yml             the resolved configuration (env, algo, policy, bc/dagger settings)
    command.json           argv, the seed, the package versions, start time
    checkpoints/           model_<steps>_steps.zip every ``checkpoint_freq`` slot-steps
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
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from enclose_env.atomic import atomic_path, write_text_atomic
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_FIELDS

from .vec_env import EncloseVecEnv

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
#: seeds used by training envs must stay below this; the evaluation bank starts at EVAL_SEED_BASE
TRAIN_SEED_LIMIT = 1_000_000
DEMO_SEED_OFFSET = 400_000
#: validation episodes (best-model selection) use seeds from here up, below TRAIN_SEED_LIMIT
VALIDATION_SEED_BASE = 900_000
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
TIME_COL = OBS_FIELDS.index("time_fraction")
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}


class TimeMaskedExtractor(BaseFeaturesExtractor):
    """Flatten, with the ``time_fraction`` entry zeroed: the learned policy is a function of the
    physical state only, so it does not depend on the episode length it was trained with (the
    evaluation episodes may be longer). The observation still carries the time for analytic experts."""

    def __init__(self, observation_space: spaces.Box):
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        mask = torch.ones(int(np.prod(observation_space.shape)))
        mask[TIME_COL] = 0.0
        self.register_buffer("mask", mask)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations, 1) * self.mask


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


def atomic_save_model(model: BaseAlgorithm, path: str | os.PathLike) -> Path:
    """``model.save`` to a temporary zip in the same folder, then ``os.replace`` onto ``path``."""
    with atomic_path(path, suffix=".zip") as tmp:
        model.save(tmp)
    return Path(path)


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (or None)."""
    ck = Path(run_dir) / "checkpoints"
    best, best_steps = None, -1
    for p in ck.glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m and int(m.group(1)) > best_steps:
            best, best_steps = p, int(m.group(1))
    return best


# ---------------------------------------------------------------------------------------- callbacks
class AtomicCheckpointCallback(BaseCallback):
    """Save ``checkpoints/model_<steps>_steps.zip`` every ``save_freq`` time steps (atomic writes)."""

    def __init__(self, save_freq: int, save_path: str | os.PathLike):
        super().__init__()
        if save_freq < 1:
            raise ValueError(f"checkpoint_freq = {save_freq!r} is outside the allowed range [1, inf)")
        self.save_freq, self.save_path = int(save_freq), Path(save_path)
        self._next = None

    def _on_training_start(self) -> None:
        self.save_path.mkdir(parents=True, exist_ok=True)
        self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            atomic_save_model(self.model, self.save_path / f"model_{self.num_timesteps}_steps.zip")
            self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq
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

    def __init__(self, env_cfg: EnvConfig, n_envs: int, freq: int, out: Path):
        super().__init__()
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
                atomic_save_model(self.model, self.out / "best_model.zip")
            best = max(self.history, key=lambda h: h["return"])
            atomic_write_text(
                self.out / "validation.json", json.dumps({"best": best, "history": self.history}, indent=2)
            )
        return True


# ---------------------------------------------------------------------------------------- warm start
def warm_start(model: BaseAlgorithm, cfg: dict[str, Any], expert_spec: str, seed: int, use_dagger: bool):
    """Behaviour-clone ``expert_spec`` into ``model.policy`` (then DAgger if asked); returns the log and
    the demonstrations (the DAgger aggregate when used)."""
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
    demos = collect_demonstrations(venv, steps, gamma=gamma, seed=seed + DEMO_SEED_OFFSET)
    heldout = collect_demonstrations(venv, heldout_steps, gamma=gamma, seed=seed + DEMO_SEED_OFFSET + n_envs)
    log: dict[str, Any] = {"expert": expert_spec, "samples": len(demos), "heldout_samples": len(heldout)}
    log["heldout_error_before"] = action_error(model.policy, heldout)
    res = bc_train(model.policy, demos, seed=seed, **bc)
    log["bc"] = res.to_dict()
    log["heldout_error_after_bc"] = action_error(model.policy, heldout)
    if use_dagger:
        dg = dict(cfg.get("dagger", {}) or {})
        loop = {k: dg.pop(k) for k in ("iterations", "steps", "expert_probability0", "decay") if k in dg}
        demos, dlog = dagger(
            model.policy, venv, demos, seed=seed + DEMO_SEED_OFFSET + 2 * n_envs, **loop, **{**bc, **dg}
        )
        log["dagger"] = dlog
        log["heldout_error_after_dagger"] = action_error(model.policy, heldout)
    log["expert_plans"], log["expert_fallbacks"] = expert.plans_made, expert.fallbacks
    log["wall_s"] = time.perf_counter() - t0
    return log, demos


# ---------------------------------------------------------------------------------------- train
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
) -> Path:
    """Train and return the path of ``model.zip``; see the module docstring for what is written.

    ``timesteps`` is the total step count: with ``resume`` the run continues from the latest
    checkpoint of ``resume`` up to ``timesteps`` (``reset_num_timesteps=False``).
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
    out.mkdir(parents=True, exist_ok=True)
    env = make_vec_env(cfg)
    cls = ALGOS[algo]
    tb = str(out / "tb")
    warm_log = None
    extra_callbacks: list[BaseCallback] = []
    if resume is not None:
        ck = latest_checkpoint(resume)
        if ck is None:
            raise ValueError(f"resume = {str(resume)!r} has no checkpoints/model_<steps>_steps.zip")
        model = cls.load(ck, env=env, tensorboard_log=tb, device="cpu")
        model.set_random_seed(seed + int(model.num_timesteps) % 100_000)
    else:
        algo_kwargs = dict(cfg.get("algo_kwargs", {}) or {})
        finetune = dict(cfg.get("finetune", {}) or {})
        critic_warmup = int(finetune.pop("critic_warmup_rollouts", 0))
        bc_reg = {
            k: finetune.pop(f"bc_{k}")
            for k in ("steps", "batch_size", "learning_rate", "decay")
            if f"bc_{k}" in finetune
        }
        if warm_start_expert:
            algo_kwargs.update(finetune)  # gentler RL settings for a cloned policy (see the YAML)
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
        if warm_start_expert and algo == "ppo" and critic_warmup > 0:
            extra_callbacks.append(CriticWarmupCallback(critic_warmup))
        if warm_start_expert:
            warm_log, demos = warm_start(model, cfg, warm_start_expert, seed, use_dagger)
            atomic_write_text(out / "warm_start.json", json.dumps(warm_log, indent=2))
            if bc_reg.get("steps", 0) > 0:
                extra_callbacks.append(BCRegularizerCallback(demos, seed=seed, **bc_reg))
    start_steps = int(model.num_timesteps)
    remaining = int(timesteps) - start_steps
    cmd = {
        "argv": argv if argv is not None else sys.argv,
        "algo": algo,
        "config": str(config),
        "timesteps": int(timesteps),
        "seed": int(seed),
        "warm_start": warm_start_expert,
        "dagger": bool(use_dagger),
        "resume": str(resume) if resume else None,
        "resumed_from_steps": start_steps,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    import stable_baselines3

    cmd["stable_baselines3"] = stable_baselines3.__version__
    atomic_write_text(out / "config.yml", yaml.safe_dump({"algo": algo, **cfg}, sort_keys=False))
    atomic_write_text(out / "command.json", json.dumps(cmd, indent=2))
    ck_freq = int(cfg.get("checkpoint_freq", max(int(timesteps) // 5, 1)))
    val = dict(cfg.get("validation", {}) or {})
    if val.get("freq"):
        extra_callbacks.append(
            ValidationCallback(
                EnvConfig.from_dict(cfg.get("env", {})), int(val.get("n_envs", 8)), int(val["freq"]), out
            )
        )
    callbacks = CallbackList(
        [
            AtomicCheckpointCallback(ck_freq, out / "checkpoints"),
            TqdmCallback(int(timesteps), initial=start_steps, disable=not progress),
            *extra_callbacks,
        ]
    )
    env.env_time, env.env_steps = 0.0, 0
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(remaining, callback=callbacks, reset_num_timesteps=resume is None, tb_log_name="run")
    wall = time.perf_counter() - t0
    path = atomic_save_model(model, out / "model.zip")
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
    env.close()
    return path
