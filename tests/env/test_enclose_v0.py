"""``enclose_env.envs.enclose_v0``: PettingZoo's versioned-module convention over the same MDP."""

import subprocess
import sys

import gymnasium
import numpy as np
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.test import api_test, parallel_api_test
from stable_baselines3.common.vec_env import VecEnv

import enclose_env
from enclose_env.envs import enclose_v0
from enclose_env.envs.parallel_env import EncloseParallelEnv
from enclose_env.envs.vec_env import EncloseVecEnv


def test_parallel_env_is_a_pettingzoo_parallel_env():
    env = enclose_v0.parallel_env(n_robots=3, horizon=30)
    assert isinstance(env, ParallelEnv) and isinstance(env, EncloseParallelEnv)
    parallel_api_test(env, num_cycles=30)


def test_env_is_the_aec_version():
    env = enclose_v0.env(n_robots=3, horizon=30)
    assert isinstance(env, AECEnv)
    api_test(env, num_cycles=30)


def test_vec_env_is_the_sb3_parameter_sharing_vec_env_and_matches_the_parallel_env():
    venv = enclose_v0.vec_env(n_envs=2, n_robots=3, horizon=20, target="random")
    assert isinstance(venv, VecEnv) and isinstance(venv, EncloseVecEnv) and venv.num_envs == 6
    venv.seed(7)
    obs = venv.reset()
    # env b of the VecEnv seeded s is the parallel env seeded s + b, row = b * N + i
    pz = enclose_v0.parallel_env(n_robots=3, horizon=20, target="random")
    pz_obs, _ = pz.reset(seed=8)
    np.testing.assert_array_equal(obs[3:6], np.stack([pz_obs[a] for a in pz.agents]))
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = rng.uniform(-1, 1, (6, 2)).astype(np.float32)
        obs, rewards, _, _ = venv.step(actions)
        pz_obs, pz_rew, *_ = pz.step({a: actions[3 + i] for i, a in enumerate(pz.agents)})
        np.testing.assert_array_equal(obs[3:6], np.stack([pz_obs[a] for a in pz.agents]))
        np.testing.assert_array_equal(rewards[3:6], np.array([pz_rew[a] for a in pz.agents], dtype=rewards.dtype))


def test_gymnasium_id_and_attribute_access():
    assert enclose_v0.GYM_ID == "Enclose-v0"
    env = gymnasium.make(enclose_v0.GYM_ID, n_robots=2, horizon=5)
    assert env.observation_space.shape == (2 * len(enclose_env.OBS_FIELDS),)
    assert enclose_env.envs.enclose_v0 is enclose_v0


def test_the_pettingzoo_faces_do_not_import_torch():
    """vec_env imports SB3 (and so torch) only when called: PettingZoo users do not pay for it."""
    code = ("import sys; from enclose_env import enclose_v0; enclose_v0.parallel_env(n_robots=2).reset(seed=0); "
            "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_core_and_gymnasium_registration_load_without_pettingzoo():
    import subprocess
    import sys

    code = ("import sys, enclose_env, gymnasium; from enclose_env import EncloseCore, EnvConfig; "
            "assert 'Enclose-v0' in gymnasium.registry; print(sorted(m for m in ('pettingzoo', 'stable_baselines3', "
            "'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
