"""Vec env: the tests that also use `agents` (the others: tests/env/test_vec_env.py)."""

from __future__ import annotations
import numpy as np
import torch
from stable_baselines3 import PPO
from agents.sb3.train import quiet_logger
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig


RANDOM_CFG = EnvConfig(target="random", horizon=30, init_position_noise=0.4, init_heading_noise=0.2)


def test_ppo_seeding_reproduces_bit_for_bit():
    def run():
        env = EncloseVecEnv(RANDOM_CFG, n_envs=2)
        model = PPO(
            "MlpPolicy",
            env,
            seed=5,
            n_steps=16,
            batch_size=80,
            n_epochs=1,
            device="cpu",
            policy_kwargs={"net_arch": [16]},
        )
        model.set_logger(quiet_logger())  # no SB3-* folder in the temp dir
        model.learn(2 * 16 * 10)
        return env, [p.detach().clone() for p in model.policy.parameters()]

    env_a, pa = run()
    env_b, pb = run()
    assert env_a.core.seeds == [5, 6]  # SB3 called seed(5) then reset: env b got 5 + b
    assert all(torch.equal(a, b) for a, b in zip(pa, pb, strict=True))
    np.testing.assert_array_equal(env_a.core.robots, env_b.core.robots)
