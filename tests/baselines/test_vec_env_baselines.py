"""Vec env: the tests that also use `baselines` (the others: tests/env/test_vec_env.py)."""

from __future__ import annotations
import numpy as np
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig


RANDOM_CFG = EnvConfig(target="random", horizon=30, init_position_noise=0.4, init_heading_noise=0.2)


def test_expert_actions_follow_resets():
    from baselines.policy_spec import make_analytic_policy as make_policy

    cfg = RANDOM_CFG.replace(horizon=6, init_position_noise=0.0, init_heading_noise=0.0)
    env = EncloseVecEnv(cfg, n_envs=2, expert=make_policy("expert:rigid"))
    env.seed(0)
    obs = env.reset()
    for _ in range(8):  # crosses an auto-reset
        ref, _ = env.expert.predict(obs)
        np.testing.assert_array_equal(env.expert_actions, ref)
        obs, _, _, _ = env.step(env.expert_actions)
    # the expert driving its own labels keeps the FOV on an unperturbed start
    assert env.last_info["in_fov"].all()
