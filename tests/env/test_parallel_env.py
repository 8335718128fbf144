"""The PettingZoo face: upstream API and seed tests, our whole-episode determinism, bad input,
degenerate targets, the expert's actions, and equality with the batched core."""

import warnings

import numpy as np
import pytest

with warnings.catch_warnings():  # pettingzoo.test imports its deprecated classic envs
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, state_test

from enclose_env import OBS_DIM, EncloseCore, EnvConfig
from enclose_env.envs.parallel_env import INFO_FIELDS, EncloseParallelEnv, env, parallel_env

SHORT = dict(horizon=60)


def rollout(e, seed, action_seed, n_steps=None):
    """Whole episode with seeded random actions; returns every output, in order."""
    rng = np.random.default_rng(action_seed)
    obs, infos = e.reset(seed=seed)
    out = [(obs, infos)]
    k = 0
    while e.agents and (n_steps is None or k < n_steps):
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in e.agents}
        out.append(e.step(acts))
        k += 1
    return out


def assert_same(x, y):
    if isinstance(x, dict):
        assert x.keys() == y.keys()
        for k in x:
            assert_same(x[k], y[k])
    elif isinstance(x, (tuple, list)):
        assert len(x) == len(y)
        for a, b in zip(x, y):
            assert_same(a, b)
    elif isinstance(x, np.ndarray):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    else:
        assert type(x) is type(y) and x == y


def test_parallel_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(EncloseParallelEnv(init_position_noise=0.2, **SHORT), num_cycles=100)


def test_parallel_seed_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: EncloseParallelEnv(target="random", init_position_noise=0.2, **SHORT))


def test_aec_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        api_test(env(init_position_noise=0.2, **SHORT), num_cycles=100)


def test_render_and_state_tests():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        render_test(lambda render_mode=None: env(render_mode=render_mode, n_robots=3, horizon=20))
        state_test(env(**SHORT), parallel_env(**SHORT))


def test_whole_episode_determinism_and_seed_sensitivity():
    kw = dict(target="random", init_position_noise=0.3, init_heading_noise=0.1, bearing_noise_std=0.01, **SHORT)
    a = rollout(EncloseParallelEnv(**kw), seed=7, action_seed=1)
    b = rollout(EncloseParallelEnv(**kw), seed=7, action_seed=1)
    assert len(a) == SHORT["horizon"] + 1
    assert_same(a, b)  # obs, rewards, terminations, truncations, infos: bit for bit
    c = rollout(EncloseParallelEnv(**kw), seed=8, action_seed=1)
    assert not np.array_equal(a[0][0]["robot_0"], c[0][0]["robot_0"])
    # re-seeding the same instance reproduces it too
    e = EncloseParallelEnv(**kw)
    rollout(e, seed=3, action_seed=2)
    assert_same(rollout(e, seed=7, action_seed=1), a)


def test_spaces_are_cached_and_bounded():
    e = EncloseParallelEnv(n_robots=3)
    assert e.possible_agents == ["robot_0", "robot_1", "robot_2"]
    for ag in e.possible_agents:
        assert e.observation_space(ag) is e.observation_space(ag)
        assert e.action_space(ag) is e.action_space(ag)
        sp = e.observation_space(ag)
        assert sp.shape == (OBS_DIM,) and sp.dtype == np.float32 and np.all(sp.high == 10.0)
        assert e.action_space(ag).shape == (2,) and np.all(e.action_space(ag).low == -1.0)
    with pytest.raises(ValueError, match="robot_9"):
        e.observation_space("robot_9")
    obs, _ = e.reset(seed=0)
    assert all(e.observation_space(a).contains(o) for a, o in obs.items())
    assert e.state_space.contains(e.state())
    assert np.array_equal(e.state(), np.concatenate([obs[a] for a in e.possible_agents]))
    assert e.metadata["name"] == "enclose_v0" and e.metadata["render_fps"] == pytest.approx(10.0)


def test_agents_removed_at_truncation_and_step_after_end_raises():
    e = EncloseParallelEnv(horizon=3)
    e.reset(seed=0)
    for k in range(3):
        _, rew, term, trunc, infos = e.step({a: np.zeros(2) for a in e.agents})
        assert set(infos) == set(rew) == set(e.possible_agents)
        assert all(isinstance(r, float) for r in rew.values())
        assert all(trunc.values()) == (k == 2) and not any(term.values())
    assert e.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})


def test_termination_on_collision_ends_every_agent():
    # robots 1 m from the target, robot + target safety radii 1.1 m: in collision from the start
    e = EncloseParallelEnv(n_robots=2, formation_radius=1.0, robot_safety_radius=0.6, target_safety_radius=0.5,
                           terminate_on_collision=True, horizon=10)
    e.reset(seed=0)
    _, rew, term, trunc, infos = e.step({a: np.zeros(2) for a in e.agents})
    assert all(term.values()) and not any(trunc.values())
    assert all(i["collision"] is True for i in infos.values())
    assert all(r <= -10.0 for r in rew.values())  # the collision weight is 10
    assert e.agents == []


def test_info_fields_are_python_scalars():
    e = EncloseParallelEnv(**SHORT)
    _, infos = e.reset(seed=0)
    _, *_, infos = e.step({a: np.zeros(2) for a in e.agents})
    for info in infos.values():
        assert set(info) == set(INFO_FIELDS)
        assert isinstance(info["in_fov"], bool) and isinstance(info["collision"], bool)
        assert isinstance(info["target_visible"], bool)
        assert isinstance(info["unseen_reason"], int) and info["unseen_reason"] in (0, 1, 2, 3)
        flags = ("in_fov", "collision", "target_visible", "unseen_reason")
        assert all(isinstance(info[k], float) for k in INFO_FIELDS if k not in flags)


@pytest.mark.parametrize("extra", [{}, {"sensing": "full"}, {"bearing_noise_std": 0.03, "latency_steps": 3},
                                   {"communication": "share"}, {"target": "evader"}])
def test_info_dicts_equal_the_cores_info_arrays(extra):
    """The per-agent info dicts (built from the kernel's blocks in a few conversions) hold exactly
    the core's info arrays, field by field and type by type, with delayed detections too."""
    e = EncloseParallelEnv(horizon=80, **extra)
    e.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        _, _, _, _, infos = e.step({a: rng.uniform(-1, 1, 2) for a in e.agents})
        for i, ag in enumerate(e.robot_agents):
            want = {k: e.core.last_info[k][0, i].item() for k in INFO_FIELDS}
            got = {k: infos[ag][k] for k in INFO_FIELDS}
            assert got == want and [type(v) for v in got.values()] == [type(v) for v in want.values()]


def test_bad_actions():
    e = EncloseParallelEnv(**SHORT)
    e.reset(seed=0)
    acts = {a: np.zeros(2) for a in e.agents}
    with pytest.raises(ValueError, match="NaN"):
        e.step({**acts, "robot_1": np.array([np.nan, 0.0])})
    with pytest.raises(ValueError, match=r"lack the live agent\(s\) \['robot_4'\]"):
        e.step({a: v for a, v in acts.items() if a != "robot_4"})
    with pytest.raises(ValueError, match="unknown or finished"):
        e.step({**acts, "robot_7": np.zeros(2)})
    with pytest.raises(ValueError, match=r"actions\['robot_0'\] must have shape \(2,\)"):
        e.step({**acts, "robot_0": np.zeros(3)})
    with pytest.raises(ValueError, match="render_mode"):
        EncloseParallelEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="unknown config key"):
        EncloseParallelEnv(fov=0.3)
    with pytest.raises(ValueError, match="fov_half_angle"):
        EncloseParallelEnv({"fov_half_angle": -1.0})
    with pytest.raises(ValueError, match="seed"):
        e.reset(seed=-1)


def test_out_of_range_actions_are_clipped():
    rng = np.random.default_rng(0)
    big = {f"robot_{i}": rng.uniform(-3, 3, 2) for i in range(5)}
    a, b = EncloseParallelEnv(**SHORT), EncloseParallelEnv(**SHORT)
    a.reset(seed=1)
    b.reset(seed=1)
    ra = a.step(big)
    rb = b.step({k: np.clip(v, -1, 1) for k, v in big.items()})
    assert_same(ra, rb)






def test_same_trajectory_as_the_batched_core():
    kw = dict(target="random", init_position_noise=0.2, **SHORT)
    e = EncloseParallelEnv(**kw)
    core = EncloseCore(EnvConfig(**kw), batch_size=3)
    obs, _ = e.reset(seed=11)
    cobs, _ = core.reset(seeds=[5, 11, 2])
    rng = np.random.default_rng(3)
    while e.agents:
        a = rng.uniform(-1, 1, (5, 2))
        assert np.array_equal(np.stack([obs[f"robot_{i}"] for i in range(5)]), cobs[1])
        obs, rew, *_ = e.step({f"robot_{i}": a[i] for i in range(5)})
        batch = rng.uniform(-1, 1, (3, 5, 2))
        batch[1] = a
        cobs, crew, *_ = core.step(batch)
        assert np.array_equal(np.array([rew[f"robot_{i}"] for i in range(5)]), crew[1])


def test_module_level_constructors():
    p = parallel_env(n_robots=2, **SHORT)
    assert isinstance(p, EncloseParallelEnv) and p.possible_agents == ["robot_0", "robot_1"]
    aec = env(n_robots=2, **SHORT)
    aec.reset(seed=0)
    assert aec.agent_selection == "robot_0"


def test_returned_arrays_are_not_reused_between_steps():
    e = EncloseParallelEnv(**SHORT)
    obs0, _ = e.reset(seed=0)
    keep = {a: o.copy() for a, o in obs0.items()}
    obs1, *_ = e.step({a: np.ones(2) for a in e.agents})
    e.step({a: -np.ones(2) for a in e.agents})
    assert all(np.array_equal(obs0[a], keep[a]) for a in keep)
    assert not any(np.shares_memory(obs0[a], obs1[a]) for a in keep)


def test_docstring_example_runs():
    import doctest

    import enclose_env.envs.parallel_env as mod

    assert doctest.testmod(mod).failed == 0


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=20, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    n_robots=st.integers(1, 7),
    fov=st.floats(0.05, 3.0),
    d0=st.floats(0.5, 20.0),
    target=st.sampled_from(["paper-ellipse", "line", "circle", "figure-eight", "random"]),
    r_frac=st.floats(0.0, 0.9),
    noise=st.floats(0.0, 0.2),
    latency=st.integers(0, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_any_config_and_any_actions_stay_finite_and_in_bounds(n_robots, fov, d0, target, r_frac, noise, latency, seed):
    e = EncloseParallelEnv(
        n_robots=n_robots, fov_half_angle=fov, formation_radius=d0, target=target, target_radius=r_frac * d0,
        init_position_noise=noise * d0, bearing_noise_std=noise, range_noise_std=noise, latency_steps=latency,
        horizon=25, robot_safety_radius=0.1,
    )
    obs, infos = e.reset(seed=seed)
    rng = np.random.default_rng(seed)
    while True:
        for ag in e.possible_agents:
            assert e.observation_space(ag).contains(obs[ag])
            assert all(np.isfinite(v) for v in infos[ag].values())
        if not e.agents:
            break
        obs, rew, _, _, infos = e.step({a: rng.uniform(-3, 3, 2) for a in e.agents})
        assert all(np.isfinite(r) and r <= 0.0 for r in rew.values())


def test_agent_robot_k_is_array_index_k_and_the_docs_say_robot_k_plus_one():
    from pathlib import Path

    e = EncloseParallelEnv(**SHORT)
    obs, _ = e.reset(seed=3)
    n = e.core.N
    assert e.agents == [f"robot_{k}" for k in range(n)]
    core = EncloseCore(EnvConfig(**SHORT), 1)
    ref, _ = core.reset(seeds=3)
    acts = {f"robot_{k}": np.array([0.1 * k, -0.05 * k], dtype=np.float32) for k in range(n)}
    obs, rew, *_ = e.step(acts)
    ref, ref_rew, *_ = core.step(np.array([[acts[f"robot_{k}"] for k in range(n)]], dtype=float))
    for k in range(n):
        np.testing.assert_array_equal(obs[f"robot_{k}"], ref[0, k])
        assert rew[f"robot_{k}"] == ref_rew[0, k]
    doc = (Path(__file__).resolve().parents[2] / "docs" / "environment.md").read_text()
    assert "`robot_k` is robot k + 1" in doc and "`robot_0` is robot 1" in doc
