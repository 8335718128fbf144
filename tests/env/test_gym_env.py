"""The Gymnasium face: both env checkers without a single warning, registration, seeding, rewards,
and equality with the PettingZoo face."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import enclose_env  # noqa: F401  (registers Enclose-v0)
from enclose_env.envs.gym_env import EncloseGymEnv
from enclose_env.envs.parallel_env import INFO_FIELDS, EncloseParallelEnv


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_check_env_without_warnings(render_mode):
    env = gymnasium.make("Enclose-v0", horizon=40, init_position_noise=0.1, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning, including gymnasium's logger.warn, fails
        check_env(env.unwrapped)
    env.close()


def test_sb3_check_env_without_warnings():
    env = gymnasium.make("Enclose-v0", horizon=40, target="random").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)


def test_registered_spaces_and_info():
    env = gymnasium.make("Enclose-v0", n_robots=3, horizon=5)
    assert env.spec.id == "Enclose-v0" and env.spec.max_episode_steps is None
    assert env.observation_space.shape == (78,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (6,) and np.all(env.action_space.high == 1.0)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) == set(INFO_FIELDS) | {"rewards"}
    assert all(info[k].shape == (3,) for k in info)
    n = 0
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        n += 1
        done = term or trunc
        assert isinstance(r, float) and r == pytest.approx(float(np.sum(info["rewards"])))
    assert n == 5 and trunc and not term
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(6))


def test_mean_reward_and_bad_arguments():
    s, m = EncloseGymEnv(horizon=5), EncloseGymEnv(horizon=5, reward_reduction="mean")
    s.reset(seed=2)
    m.reset(seed=2)
    a = np.full(10, 0.3)
    _, rs, *_ , info = s.step(a)
    _, rm, *_ = m.step(a)
    assert rm == pytest.approx(rs / 5) and rm == pytest.approx(float(np.mean(info["rewards"])))
    with pytest.raises(ValueError, match="reward_reduction = 'max'"):
        EncloseGymEnv(reward_reduction="max")
    with pytest.raises(ValueError, match="render_mode"):
        EncloseGymEnv(render_mode="ansi")
    with pytest.raises(ValueError, match=r"action must have shape \(10,\)"):
        s.step(np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        s.step(np.full(10, np.nan))


def test_clipping_and_seed_equivalence_with_the_parallel_env():
    kw = dict(target="random", init_position_noise=0.3, horizon=30)
    g, g2 = EncloseGymEnv(**kw), EncloseGymEnv(**kw)
    p = EncloseParallelEnv(**kw)
    obs, _ = g.reset(seed=5)
    g2.reset(seed=5)
    pobs, _ = p.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert np.array_equal(obs, np.concatenate([pobs[a] for a in p.possible_agents]))
        a = rng.uniform(-2, 2, 10)
        obs, r, term, trunc, info = g.step(a)
        obs2, r2, *_ = g2.step(np.clip(a, -1, 1))
        assert np.array_equal(obs, obs2) and r == r2  # clipping = clipped input
        pobs, prew, *_ = p.step({f"robot_{i}": a[2 * i: 2 * i + 2] for i in range(5)})
        assert np.array_equal(info["rewards"], [prew[f"robot_{i}"] for i in range(5)])


def test_unseeded_reset_is_drawn_from_np_random():
    a, b = EncloseGymEnv(init_position_noise=0.5, horizon=5), EncloseGymEnv(init_position_noise=0.5, horizon=5)
    a.reset(seed=9)
    b.reset(seed=9)
    # the next unseeded resets continue the seeded generators: same for both
    assert np.array_equal(a.reset()[0], b.reset()[0])
    c = EncloseGymEnv(init_position_noise=0.5, horizon=5)
    c.np_random, _ = gymnasium.utils.seeding.np_random(123)
    d = EncloseGymEnv(init_position_noise=0.5, horizon=5)
    d.np_random, _ = gymnasium.utils.seeding.np_random(123)
    assert np.array_equal(c.reset()[0], d.reset()[0])  # first unseeded reset: seed from np_random




def test_docstring_example_runs():
    import doctest

    import enclose_env.envs.gym_env as mod

    res = doctest.testmod(mod)
    assert res.attempted > 0 and res.failed == 0


def test_the_readme_form_of_gymnasium_make_needs_no_import_first():
    import subprocess
    import sys

    code = ("import gymnasium; env = gymnasium.make('enclose_env:Enclose-v0', n_robots=3); "
            "obs, _ = env.reset(seed=0); print(obs.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith("(")
