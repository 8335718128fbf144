"""Bounded configuration, no silent infinities, budgets before allocation, and actions the Gymnasium
env refuses like the core (docs/reliability.md)."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import enclose_env  # noqa: F401  (registers Enclose-v0)
from enclose_env.config import (MAX_CURVATURE, MAX_DT, MAX_LENGTH, MAX_SPEED, MAX_TURN_RATE, MIN_DT, EnvConfig)
from enclose_env.core import EncloseCore
from enclose_env.metrics import NonFiniteError, summarize
from enclose_env.util import budget


def test_gym_env_refuses_complex_actions_like_the_core():
    env = gym.make("Enclose-v0", n_robots=2, horizon=5)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: a refusal
        with pytest.raises(ValueError, match=r"action must hold real numbers, got .*complex"):
            env.step(np.full(4, 0.5 + 1j))
        with pytest.raises(ValueError, match="action must hold real numbers"):
            env.step(["a", "b", "c", "d"])
    obs, *_ = env.step(np.zeros(4))  # the env still works
    assert np.all(np.isfinite(obs))


def test_a_million_robots_is_refused_before_anything_is_allocated():
    with pytest.raises(budget.ComputeBudgetError, match=r"robot pairs a step \(n_robots = 1000000\)"):
        gym.make("Enclose-v0", n_robots=10**6)
    with pytest.raises(ValueError, match="n_robots"):
        EncloseCore(EnvConfig(n_robots=20_000), batch_size=8)  # 3.2e9 pairs a step


def test_workers_are_capped_by_cores_and_memory(monkeypatch):
    cap, why = budget.max_workers()
    assert 1 <= cap <= budget.WORKERS_PER_CORE * budget.cores()
    assert budget.check_workers(cap) == cap
    with pytest.raises(budget.MemoryBudgetError, match=rf"workers = {cap + 1} is outside the allowed range \[1, {cap}\]"):
        budget.check_workers(cap + 1)
    monkeypatch.setenv(budget.MEMORY_ENV, "300M")  # two workers of 128 MiB
    assert budget.max_workers()[0] == 2
    with pytest.raises(budget.MemoryBudgetError, match="MAX_MEMORY=300M"):
        budget.check_workers(3)


def _summary_input(T=4, N=2):
    return {
        "in_fov": np.ones((T, 1, N), bool), "fov_margin": np.full((T, 1, N), 0.1),
        "scale_error": np.zeros((T, 1, N)), "angle_error": np.zeros((T, 1, N)),
        "collision": np.zeros((T, 1, N), bool), "actions": np.zeros((T - 1, 1, N, 2)),
    }


@pytest.mark.parametrize("key, value", [("scale_error", np.inf), ("fov_margin", np.nan), ("actions", -np.inf)])
def test_summaries_of_non_finite_records_are_refused_not_zeroed(key, value):
    arrays = _summary_input()
    arrays[key] = arrays[key].copy()
    arrays[key][1, 0, 1] = value
    with pytest.raises(NonFiniteError, match=rf"the episode's {key} at index \(1, 0, 1.*is -?(inf|nan)"):
        summarize(arrays, dt=0.1, radii=5.0, speed_scale=(1.5, 1.0))
    assert summarize(_summary_input(), dt=0.1, radii=5.0, speed_scale=(1.5, 1.0))[0]["scale_error_max_overall"] == 0.0


def _extreme(lo, hi):
    """A value at, beyond or inside a field's range (the extremes matter, not the middle)."""
    return st.sampled_from([lo, hi, hi * 1.0000001 if hi else 1e-300, -1.0, 0.0, 1e300, 2**70, math.nextafter(hi, 0)])


FIELDS = {
    "dt": _extreme(MIN_DT, MAX_DT),
    "max_speed": _extreme(0.0, MAX_SPEED),
    "max_turn_rate": _extreme(0.0, MAX_TURN_RATE),
    "init_position_noise": _extreme(0.0, MAX_LENGTH),
    "init_heading_noise": _extreme(0.0, math.pi),
    "range_noise_std": _extreme(0.0, MAX_LENGTH),
    "bearing_noise_std": _extreme(0.0, math.pi),
    "formation_radius": _extreme(0.0, MAX_LENGTH),
    "observation_scale": _extreme(0.0, MAX_LENGTH),
    "random_kappa_max": _extreme(0.0, MAX_CURVATURE),
    "target_response_time": _extreme(0.0, 1e4),
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=st.fixed_dictionaries({}, optional=FIELDS), target=st.sampled_from(["paper-ellipse", "random", "evader"]),
       speeds=st.tuples(st.sampled_from([1e-9, 0.3, MAX_SPEED, 1e300]), st.sampled_from([0.8, MAX_SPEED, 2**70])),
       seed=st.integers(0, 3))
def test_config_extremes_give_one_line_or_a_finite_run(values, target, speeds, seed):
    try:
        cfg = EnvConfig(n_robots=3, horizon=6, target=target, random_speed_range=speeds, **values)
    except ValueError as exc:
        assert "\n" not in str(exc)
        return
    core = EncloseCore(cfg, batch_size=1)
    obs, info = core.reset(seeds=[seed])
    rng = np.random.default_rng(seed)
    for _ in range(cfg.horizon):
        for arr in (obs, *info.values(), core.robots):
            assert np.all(np.isfinite(np.asarray(arr, dtype=float))), (values, target, speeds)
        obs, rew, term, trunc, info = core.step(rng.uniform(-1, 1, (1, 3, 2)))
        assert np.all(np.isfinite(rew))
