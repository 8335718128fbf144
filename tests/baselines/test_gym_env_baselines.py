"""Gym env: the tests that also use `baselines` (the others: tests/env/test_gym_env.py)."""

import numpy as np
from enclose_env.envs.gym_env import EncloseGymEnv
from baselines.policies import rigid_formation_policy


def test_expert_action_in_info():
    env = EncloseGymEnv(horizon=5, expert=rigid_formation_policy())
    _, info = env.reset(seed=0)
    assert info["expert_action"].shape == (10,) and info["expert_action"].dtype == np.float32
    _, _, _, _, info2 = env.step(info["expert_action"])
    assert np.max(info2["slot_distance"]) < 1e-3
