"""The evasive target: Assumption 1 by construction, the scripted laws, the target agent's API."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.evader import TURN_GAIN, target_observation_fields
from enclose_env.envs.parallel_env import EncloseParallelEnv, env as aec_env

SHORT = {"target": "evader", "target_agent": True, "horizon": 60, "init_position_noise": 0.3}


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@settings(max_examples=25, deadline=None)
@given(
    v_min=st.floats(0.05, 1.0), v_span=st.floats(0.0, 1.5), kappa=st.floats(0.01, 1.0),
    response=st.sampled_from([0.0, 0.1, 0.5, 2.0, 7.0]), seed=st.integers(0, 2**31 - 1),
)
def test_assumption_1_holds_for_any_action_sequence(v_min, v_span, kappa, response, seed):
    cfg = EnvConfig(target="evader", horizon=80, random_speed_range=(v_min, v_min + v_span), random_kappa_max=kappa,
                    target_response_time=response)
    core = EncloseCore(cfg, batch_size=3)
    core.reset(seeds=0)
    rng = np.random.default_rng(seed)
    for _ in range(cfg.horizon):  # actions beyond [-1, 1] too: they are clipped
        core.step(np.zeros((3, cfg.n_robots, 2)), rng.uniform(-3, 3, (3, 2)))
    tab = core.target_table  # (B, K + 1, 7)
    v, w = tab[..., 3], tab[..., 4]
    assert np.all(v >= v_min - 1e-12) and np.all(v <= v_min + v_span + 1e-12)
    assert np.all(np.abs(w) <= kappa * v * (1 + 1e-9) + 1e-15)
    if response > 0:  # continuous velocities: bounded change per step
        dt = cfg.dt
        assert np.all(np.abs(np.diff(v, axis=1)) <= v_span * dt / response * (1 + 1e-9) + 1e-12)
        k = w / (kappa * v)
        assert np.all(np.abs(np.diff(k, axis=1)) <= 2 * dt / response * (1 + 1e-9) + 1e-12)
    # the path itself, from the poses alone: each step is an arc whose turn over its length is
    # within the curvature bound (arc length from the chord: s = c (h / sin h), h = half the turn)
    dphi = _wrap(np.diff(tab[..., 2], axis=1))
    chord = np.hypot(np.diff(tab[..., 0], axis=1), np.diff(tab[..., 1], axis=1))
    h = 0.5 * dphi
    arc = chord * np.where(np.abs(h) > 1e-12, h / np.sin(np.where(h == 0, 1.0, h)), 1.0)
    assert np.all(np.abs(dphi) <= kappa * arc * (1 + 1e-7) + 1e-12)


def _one_env_with_robots(law, robots_xy, heading=0.0, kappa=50.0):
    """Env with the target at the origin heading ``heading`` and robots placed at ``robots_xy``: a
    large curvature bound, so the scripted law's turn does not saturate and reveals its aim."""
    n = len(robots_xy)
    cfg = EnvConfig(target=law, n_robots=n, horizon=10, random_speed_range=(0.5, 0.5), random_kappa_max=kappa,
                    robot_safety_radius=0.0, target_safety_radius=0.0)
    core = EncloseCore(cfg, 1)
    core.reset(seeds=0)
    core.target_table[0, 0, 2] = heading
    poses = np.zeros((1, n, 3))
    poses[0, :, :2] = robots_xy
    core.set_poses(poses)
    return core


def _aim(core):
    """The heading the scripted law steers toward, recovered from its unsaturated turn command."""
    a = core.evader.scripted(core)[0]
    assert abs(a[1]) < 1.0  # not saturated
    v_max, kappa = core.cfg.random_speed_range[1], core.cfg.random_kappa_max
    return core.target_table[0, 0, 2] + a[1] * kappa * v_max / TURN_GAIN


@pytest.mark.parametrize("seed", range(20))
def test_flee_aims_away_from_the_nearest_robot_and_moves_away(seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-8, 8, (4, 2))
    heading = rng.uniform(-np.pi, np.pi)
    core = _one_env_with_robots("evader", xy, heading)
    near = xy[np.argmin(np.hypot(*xy.T))]
    away = math.atan2(-near[1], -near[0])  # brute force: the direction opposite the nearest robot
    assert abs(_wrap(_aim(core) - away)) < 1e-9
    # and with the robots standing still it gets farther from that robot than a target that goes straight
    straight = _one_env_with_robots("evader", xy, heading)
    for _ in range(10):
        core.step(np.zeros((1, 4, 2)))
        straight.step(np.zeros((1, 4, 2)), np.array([[1.0, 0.0]]))
    d = [np.hypot(*(c.target_state()[0, :2] - near)) for c in (core, straight)]
    assert d[0] >= d[1] - 1e-12


@pytest.mark.parametrize("seed", range(20))
def test_gap_aims_at_the_bisector_of_the_largest_gap(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(1, 7))
    xy = rng.uniform(-8, 8, (n, 2))
    core = _one_env_with_robots("evader-gap", xy, rng.uniform(-np.pi, np.pi))
    bearings = np.arctan2(xy[:, 1], xy[:, 0])
    # brute force: the direction on a fine grid farthest (in angle) from every robot's bearing
    grid = np.linspace(-np.pi, np.pi, 360_001)
    clearance = np.min(np.abs(_wrap(grid[:, None] - bearings[None])), axis=1)
    best = grid[np.argmax(clearance)]
    assert abs(_wrap(_aim(core) - best)) < 2e-5


def test_batched_equals_single_bit_for_bit():
    cfg = EnvConfig(target="evader", horizon=120, init_position_noise=0.5)
    rng = np.random.default_rng(3)
    ta = rng.uniform(-1, 1, (cfg.horizon, 4, 2))
    ra = rng.uniform(-1, 1, (cfg.horizon, 4, cfg.n_robots, 2))
    for scripted in (True, False):
        batch = EncloseCore(cfg, 4)
        batch.reset(seeds=[10, 11, 12, 13])
        singles = [EncloseCore(cfg, 1) for _ in range(4)]
        for b, s in enumerate(singles):
            s.reset(seeds=[10 + b])
        for k in range(cfg.horizon):
            ob, *_ = batch.step(ra[k], None if scripted else ta[k])
            for b, s in enumerate(singles):
                os_, *_ = s.step(ra[k, b : b + 1], None if scripted else ta[k, b : b + 1])
                assert np.array_equal(os_[0], ob[b])
                assert np.array_equal(s.evader.obs[0], batch.evader.obs[b])
        for b, s in enumerate(singles):
            assert np.array_equal(s.target_table[0], batch.target_table[b])
            assert np.array_equal(s.robots[0], batch.robots[b])


def test_target_reward_and_observation():
    core = EncloseCore(EnvConfig(target="evader", horizon=200, init_position_noise=1.0), 2)
    _, info = core.reset(seeds=0)
    fields = target_observation_fields(core.N)
    assert core.evader.obs.shape == (2, len(fields)) == (2, 5 * core.N + 3)
    for _ in range(200):
        _, _, _, _, info = core.step(np.random.default_rng(0).uniform(-1, 1, (2, core.N, 2)))
        assert np.array_equal(core.evader.reward, -(info["unseen_reason"] == 0).sum(axis=1))
        sees = core.evader.obs[:, [fields.index(f"robot_{j}_sees") for j in range(1, core.N + 1)]]
        assert np.array_equal(sees, (info["unseen_reason"] == 0).astype(np.float32))
        assert np.all(np.isfinite(core.evader.obs)) and np.all(np.abs(core.evader.obs) <= 10)
    # robot j's position in the target's frame, from the world poses
    tgt = core.target_state()
    c, s = np.cos(tgt[:, 2]), np.sin(tgt[:, 2])
    dx, dy = core.robots[..., 0] - tgt[:, :1], core.robots[..., 1] - tgt[:, 1:2]
    fx = (c[:, None] * dx + s[:, None] * dy) / core.cfg.observation_scale
    np.testing.assert_allclose(core.evader.obs[:, 0 : 5 * core.N : 5], fx, atol=1e-6)


def test_bad_target_input_is_refused_before_anything_moves():
    with pytest.raises(ValueError, match="target_agent"):
        EnvConfig(target_agent=True)
    with pytest.raises(ValueError, match="preview_steps"):
        EnvConfig(target="evader", preview_steps=2)
    with pytest.raises(ValueError, match="target_response_time"):
        EnvConfig(target="evader", target_response_time=-1.0)
    core = EncloseCore(EnvConfig(target="evader", horizon=5), 2)
    core.reset(seeds=0)
    before = core.target_table.copy(), core.robots.copy()
    for bad in ([[np.nan, 0.0], [0.0, 0.0]], np.zeros((3, 2)), [["a", 0], [0, 0]]):
        with pytest.raises(ValueError, match="target_actions"):
            core.step(np.zeros((2, 5, 2)), bad)
    with pytest.raises(ValueError, match="NaN"):
        core.step(np.full((2, 5, 2), np.nan), np.zeros((2, 2)))
    assert np.array_equal(core.target_table, before[0]) and np.array_equal(core.robots, before[1])
    line = EncloseCore(EnvConfig(horizon=5), 1)
    line.reset(seeds=0)
    with pytest.raises(ValueError, match="target_actions"):
        line.step(np.zeros((1, 5, 2)), np.zeros((1, 2)))


def test_pettingzoo_api_with_the_target_agent():
    from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different (observation space sizes|shapes).*")
        warnings.filterwarnings("ignore", message=".*<descriptor>_<number>.*")
        parallel_api_test(EncloseParallelEnv(**SHORT), num_cycles=100)
        parallel_seed_test(lambda: EncloseParallelEnv(**SHORT))
        api_test(aec_env(**SHORT), num_cycles=50)
    e = EncloseParallelEnv(**SHORT)
    assert e.possible_agents[-1] == "target" and e.observation_space("target").shape == (5 * 5 + 3,)


def test_parallel_env_episode_is_reproducible_and_the_target_agent_steers():
    def run(seed, turn):
        e = EncloseParallelEnv(**SHORT)
        obs, _ = e.reset(seed=seed)
        out = []
        while e.agents:
            acts = {a: np.zeros(2, np.float32) for a in e.agents}
            acts["target"] = np.array([1.0, turn], np.float32)
            obs, rew, *_ = e.step(acts)
            out.append((obs["target"].copy(), rew["target"]))
        return out, e.core.target_state()[0]

    a, ta = run(5, 1.0)
    b, tb = run(5, 1.0)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b))
    _, tc = run(5, -1.0)
    assert ta[4] > 0 > tc[4]  # a full left turn command turns left, a right one right
    assert all(r <= 0 and float(r) == int(r) for _, r in a)


