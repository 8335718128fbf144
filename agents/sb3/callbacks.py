"""SB3 callbacks of :func:`agents.sb3.train.train`: atomic checkpoints between updates, a tqdm bar, the
critic warm-up and behaviour-cloning anchor of a warm-started run, and validation episodes that pick
``best_model``."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from enclose_env.config import EnvConfig
from enclose_env.util.safe_load import load_json

from agents.models.run_files import atomic_save_model, atomic_write_text
from agents.seeds import VALIDATION_SEED_BASE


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
        from agents.sb3.imitation import policy_actions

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

    def __init__(self, env_cfg: EnvConfig, n_envs: int, freq: int, out: Path, training: dict[str, Any] | None = None,
                 training_config: dict[str, Any] | None = None):
        """``training_config``: the run's settings; a residual or filtered run is validated as the policy
        it is (expert plus residual, through the filter: :func:`agents.sb3.residual.wrap_loaded_policy`)."""
        super().__init__()
        self.training = training
        self.training_config = training_config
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
            old = load_json(log, "run file")
            if not isinstance(old, dict) or not isinstance(old.get("history", []), list):
                raise ValueError(f"run file {str(log)!r} is not a validation record (a mapping with a 'history' list)")
            self.history = old.get("history", [])
            self.best = max([h["return"] for h in self.history], default=-np.inf)

    def validate(self) -> dict[str, float]:
        """One deterministic rollout (:func:`enclose_env.rollout.rollout`) of the validation episodes:
        the return is the sum over steps of the mean reward of the envs still running (every robot),
        time-in-FOV the mean over steps of the share of their robots with the target in view."""
        from enclose_env.core import EncloseCore
        from enclose_env.rollout import rollout

        core = EncloseCore(self.env_cfg, self.n_envs)
        from agents.sb3.residual import wrap_loaded_policy

        policy = wrap_loaded_policy(self.model, self.training_config)
        res = rollout(core, policy, [VALIDATION_SEED_BASE + j for j in range(self.n_envs)])
        valid, in_fov = res["action_valid"], res["in_fov"][1:]  # (T, B), (T, B, N): the samples after each step
        ret, fov = 0.0, 0.0
        for k in range(res.n_steps):
            ret += float(res["reward"][k][valid[k]].mean())
            fov += float(in_fov[k][valid[k]].mean())
        return {"timesteps": int(self.num_timesteps), "return": ret, "time_in_fov": 100.0 * fov / max(res.n_steps, 1)}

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
