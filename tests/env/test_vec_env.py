"""EncloseVecEnv: SB3 conventions, seeding, auto-reset, equality with the PettingZoo env and the core,
and no per-slot Python work in step."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import VecMonitor

from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_DIM, OBS_FIELDS, EncloseCore
from enclose_env.envs.parallel_env import EncloseParallelEnv

torch.set_num_threads(1)

RANDOM_CFG = EnvConfig(target="random", horizon=30, init_position_noise=0.4, init_heading_noise=0.2)


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)


def test_spaces_and_shapes():
    env = EncloseVecEnv(RANDOM_CFG, n_envs=3)
    assert env.num_envs == 3 * 5
    assert env.observation_space.shape == (OBS_DIM,)
    assert env.action_space.shape == (2,)
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (15, OBS_DIM) and obs.dtype == np.float32
    assert env.observation_space.contains(obs[0])
    obs, rew, dones, infos = env.step(_actions(np.random.default_rng(0), 15))
    assert obs.shape == (15, OBS_DIM) and rew.shape == (15,) and dones.shape == (15,)
    assert rew.dtype == np.float32 and dones.dtype == bool
    assert len(infos) == 15 and all(isinstance(i, dict) for i in infos)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="n_envs"):
        EncloseVecEnv(n_envs=0)
    with pytest.raises(ValueError, match="render_mode"):
        EncloseVecEnv(render_mode="human")
    with pytest.raises(ValueError, match="seed"):
        EncloseVecEnv().seed(-1)
    with pytest.raises(ValueError, match="unknown config key"):
        EncloseVecEnv(not_a_field=1)


def test_malformed_actions_are_refused_with_the_expected_shape():
    env = EncloseVecEnv(RANDOM_CFG, n_envs=2)  # 10 slots
    env.seed(0)
    env.reset()
    before = env.core.robots.copy()
    good = np.zeros((10, 2), dtype=np.float32)
    bad = {
        "flat (20,)": (good.ravel(), r"shape \(20,\); expected a real float array of shape \(10, 2\)"),
        "transposed": (good.T, r"shape \(2, 10\)"),
        "one slot short": (good[:9], r"shape \(9, 2\)"),
        "complex": (good.astype(np.complex128), r"dtype complex128; expected .*\(10, 2\)"),
        "text": (np.full((10, 2), "a"), r"dtype <U1"),
        "bool": (np.zeros((10, 2), dtype=bool), r"dtype bool"),
        "object": (np.array([[None, 1.0]] * 10, dtype=object), r"dtype object"),
        "ragged": ([[0.0, 0.0], [0.0]], r"not an array|shape|dtype"),
    }
    for name, (act, msg) in bad.items():
        with pytest.raises(ValueError, match=msg) as info:
            env.step(act)
        assert "\n" not in str(info.value), name
    np.testing.assert_array_equal(env.core.robots, before)  # nothing was stepped
    # integers and lists of the right shape are numbers: accepted, as for any Box
    env.step(np.zeros((10, 2), dtype=np.int64))
    env.step(good.tolist())


def test_same_trajectories_as_pettingzoo_env():
    """Env b of the VecEnv seeded s is the PettingZoo env seeded s + b, step for step."""
    B, seed = 3, 11
    venv = EncloseVecEnv(RANDOM_CFG, n_envs=B)
    venv.seed(seed)
    obs = venv.reset()
    pz = [EncloseParallelEnv(RANDOM_CFG) for _ in range(B)]
    pz_obs = [p.reset(seed=seed + b)[0] for b, p in enumerate(pz)]
    agents = pz[0].possible_agents
    rng = np.random.default_rng(0)
    for _ in range(RANDOM_CFG.horizon - 1):  # stop before the auto-reset (checked separately)
        for b in range(B):
            ref = np.stack([pz_obs[b][a] for a in agents])
            np.testing.assert_array_equal(obs[b * 5 : (b + 1) * 5], ref)
        act = _actions(rng, B * 5)
        obs, rew, dones, _ = venv.step(act)
        for b in range(B):
            pz_obs[b], r, _, _, _ = pz[b].step({a: act[b * 5 + i] for i, a in enumerate(agents)})
            np.testing.assert_array_equal(rew[b * 5 : (b + 1) * 5], np.array([r[a] for a in agents], np.float32))
        assert not dones.any()


def test_auto_reset_terminal_observation_and_truncation():
    cfg = RANDOM_CFG.replace(horizon=5)
    venv = EncloseVecEnv(cfg, n_envs=2)
    venv.seed(3)
    venv.reset()
    core = EncloseCore(cfg, 1)  # the reference: env 1 of the VecEnv is a B = 1 core seeded 4
    core.reset(seeds=[4])
    rng = np.random.default_rng(1)
    for _ in range(5):
        act = _actions(rng, 10)
        obs, _, dones, infos = venv.step(act)
        ref_obs, *_ = core.step(act[5:].reshape(1, 5, 2))
    assert dones.all()
    for k in range(10):
        assert infos[k]["TimeLimit.truncated"] is True
        assert infos[k]["terminal_observation"].shape == (OBS_DIM,)
    np.testing.assert_array_equal(np.stack([infos[k]["terminal_observation"] for k in range(5, 10)]), ref_obs[0])
    # the returned observation is the reset one: env 1 continues its own generator (new random target)
    ref_reset, _ = core.reset()
    np.testing.assert_array_equal(obs[5:], ref_reset[0])
    assert np.all(venv.core.step_count == 0)
    # the next step has empty infos again, and the old infos were not mutated
    _, _, dones, infos2 = venv.step(_actions(rng, 10))
    assert not dones.any() and all(len(i) == 0 for i in infos2)
    assert "terminal_observation" in infos[0]


def test_partial_auto_reset_only_resets_finished_envs():
    """With termination on collision, the envs that end are reset and the others keep running."""
    cfg = EnvConfig(
        target="random", horizon=50, init_position_noise=1.5, target_safety_radius=4.2, terminate_on_collision=True
    )
    mixed = None
    for seed in range(40):
        venv = EncloseVecEnv(cfg, n_envs=4)
        venv.seed(seed)
        venv.reset()
        obs, _, dones, infos = venv.step(np.zeros((20, 2), np.float32))
        d = dones.reshape(4, 5)[:, 0]
        if d.any() and not d.all():
            mixed = (venv, obs, dones, infos, d)
            break
    assert mixed is not None, "no seed in 0..39 gave a mixed termination pattern"
    venv, obs, dones, infos, d = mixed
    assert np.array_equal(venv.core.step_count, np.where(d, 0, 1))
    for k in np.flatnonzero(dones):
        assert infos[k]["TimeLimit.truncated"] is False
        assert obs[k, OBS_FIELDS.index("time_fraction")] == 0.0  # a fresh episode
    for k in np.flatnonzero(~dones):
        assert infos[k] == {}




def test_vec_monitor_records_episodes():
    env = VecMonitor(EncloseVecEnv(RANDOM_CFG.replace(horizon=4), n_envs=2))
    env.seed(0)
    env.reset()
    for _ in range(4):
        _, _, dones, infos = env.step(np.zeros((10, 2), np.float32))
    assert dones.all()
    assert all(i["episode"]["l"] == 4 for i in infos)


def test_get_set_attr_env_method_and_wrappers():
    env = EncloseVecEnv(RANDOM_CFG, n_envs=2)
    assert env.get_attr("render_mode") == [None] * 10
    assert env.get_attr("horizon", indices=[0, 3]) == [30, 30]  # from the core
    env.set_attr("dt", 0.1)
    env.seed(0)
    env.reset()
    res = env.env_method("target_state", indices=[0, 1])
    assert len(res) == 2 and res[0].shape == (2, 7)
    assert env.env_is_wrapped(VecMonitor) == [False] * 10


def test_render_rgb_array():
    env = EncloseVecEnv(RANDOM_CFG, n_envs=1, render_mode="rgb_array")
    env.seed(0)
    env.reset()
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.std() > 0  # something was drawn




def _count_calls(env: EncloseVecEnv, act: np.ndarray) -> int:
    calls = 0

    def prof(frame, event, arg):
        nonlocal calls
        if event in ("call", "c_call"):
            calls += 1

    sys.setprofile(prof)
    try:
        env.step(act)
    finally:
        sys.setprofile(None)
    return calls


def test_step_has_no_per_slot_python_loop():
    """The number of Python/C calls in one step does not grow with the number of slots (5 vs 500)."""
    counts = []
    for B in (1, 100):
        env = EncloseVecEnv(RANDOM_CFG.replace(horizon=100), n_envs=B)
        env.seed(0)
        env.reset()
        act = np.zeros((B * 5, 2), np.float32)
        env.step(act)  # warm caches
        counts.append(_count_calls(env, act))
    assert counts[1] <= counts[0] + 5, counts
