"""Tiny models of every kind the model format writes (ppo, sac, mlp) and observations from real
rollouts of the env, for the ONNX export and deployment tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO, SAC

from agents.models.format import TimeMaskedExtractor, load_policy, save_policy
from agents.models.mlp import save_mlp_policy
from agents.sb3.train import quiet_logger
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_FIELDS, EncloseCore
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.rollout import reset_finished

KINDS = ("ppo", "sac", "mlp")
#: random targets, perturbed starts: the observations cover recoveries, not only a held formation
ROLLOUT_CFG = EnvConfig(target="random", horizon=200, init_position_noise=1.0, init_heading_noise=0.5)


def _spread(module: torch.nn.Module, seed: int) -> None:
    """Move every weight by seeded noise, so that the actions span [-1, 1] and hit the clip (SB3's
    initial action head is near zero)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.4 * torch.randn(p.shape, generator=g))


def make_model(kind: str, folder: Path, seed: int = 0) -> Path:
    """A model file of ``kind`` with random weights (built through SB3 / the mlp writer)."""
    env = EncloseVecEnv(EnvConfig(target="random", horizon=20), n_envs=1)
    path = folder / f"{kind}-{seed}.safetensors"
    if kind == "mlp":
        rng = np.random.default_rng(seed)
        sizes = [len(OBS_FIELDS), 24, 16, 4]
        layers = [(rng.normal(0, 0.5, (b, a)).astype(np.float32), rng.normal(0, 0.2, b).astype(np.float32))
                  for a, b in zip(sizes[:-1], sizes[1:])]
        return save_mlp_policy(layers, "relu", env.observation_space, env.action_space, path, num_timesteps=0)
    pk = {"net_arch": {"pi": [32, 16], "vf": [8]} if kind == "ppo" else [32, 16], "activation_fn": torch.nn.Tanh,
          "features_extractor_class": TimeMaskedExtractor}
    kw = dict(n_steps=8, batch_size=20) if kind == "ppo" else dict(buffer_size=100)
    cls = PPO if kind == "ppo" else SAC
    model = cls("MlpPolicy", env, seed=seed, device="cpu", policy_kwargs=pk, **kw)
    model.set_logger(quiet_logger())
    _spread(model.policy, seed)
    return save_policy(model, path, config={"env": {"max_speed": 1.5}}, include_optimizer=False)


def rollout_observations(policy, n: int = 10_000, seed: int = 7, batch: int = 10) -> np.ndarray:
    """``n`` observations (float32 rows) the env gave while ``policy`` drove it."""
    core = EncloseCore(ROLLOUT_CFG, batch_size=batch)
    obs, info = core.reset(seeds=seed)
    rows = []
    while sum(len(r) for r in rows) < n:
        flat = obs.reshape(core.B * core.N, -1)
        rows.append(flat.astype(np.float32).copy())
        act, _ = policy.predict(flat, deterministic=True)
        obs, _, term, trunc, info = core.step(np.asarray(act, dtype=np.float64).reshape(core.B, core.N, 2))
        obs, info = reset_finished(core, term | trunc, obs, info)
    return np.concatenate(rows)[:n]


def loaded(path: Path):
    return load_policy(path)
