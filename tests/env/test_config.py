"""Every invalid config value raises a ValueError naming the field, the value and the range."""

import math

import pytest

from enclose_env import EnvConfig, EncloseCore, RewardWeights

BAD = [
    ({"n_robots": 0}, r"n_robots = 0 is outside the allowed range \[1, 1000000\]"),
    ({"n_robots": 2.5}, r"n_robots must be an integer, got 2.5"),
    ({"fov_half_angle": 0.0}, r"fov_half_angle = 0.0 is outside the allowed range \[0.0001, 3.14"),
    ({"fov_half_angle": math.pi}, r"fov_half_angle = 3.14\d* is outside the allowed range"),
    ({"fov_half_angle": float("nan")}, r"fov_half_angle.*nan"),
    ({"formation_radius": 0.0}, r"formation_radius = 0.0 is outside the allowed range \(0"),
    ({"formation_radius": -1.0}, r"formation_radius = -1.0"),
    ({"formation_radius": float("inf")}, r"formation_radius.*inf"),
    ({"dt": 0.0}, r"dt = 0.0 is outside the allowed range \[0.0001, 10.0\]"),
    ({"dt": float("nan")}, r"dt.*nan"),
    ({"horizon": 0}, r"horizon = 0 is outside the allowed range \[1, 1000000000\]"),
    ({"max_speed": -1.0}, r"max_speed = -1.0"),
    ({"formation_radii": (5.0, 5.0)}, r"formation_radii must have n_robots = 5 entries, got 2"),
    ({"formation_radii": (5.0, 5.0, -1.0, 5.0, 5.0)}, r"formation_radii\[2\] = -1.0"),
    ({"formation_angles": (0.0, 1.0, 2.0, 3.0, 4.0)}, r"formation_angles\[4\] = 4.0"),
    ({"target_radius": 6.0}, r"target_radius = 6.0 must be smaller than every formation radius"),
    ({"target": "spiral"}, r"target = 'spiral' is not one of"),
    ({"target": "csv"}, r"target_csv must name a CSV file"),
    ({"latency_steps": -1}, r"latency_steps = -1"),
    ({"velocity_source": "oracle"}, r"velocity_source = 'oracle' is not one of"),
    ({"init_heading_noise": 4.0}, r"init_heading_noise = 4.0"),
    # every number is bounded: values that overflowed a run to inf, or raised OverflowError/TypeError
    ({"max_speed": 1e300}, r"max_speed = 1e\+300 is outside the allowed range \(0.0, 1000.0\]"),
    ({"init_position_noise": 1e300}, r"init_position_noise = 1e\+300 is outside the allowed range \[0.0, 1000000.0\]"),
    ({"random_speed_range": (0.3, 1e300)}, r"random_speed_range\[1\] = 1e\+300 is outside the allowed range"),
    ({"dt": 2**70}, r"dt = 1180591620717411303424 is outside the allowed range \[0.0001, 10.0\]"),
    ({"range_noise_std": 2**70}, r"range_noise_std = 1180591620717411303424 is outside the allowed range"),
    ({"max_turn_rate": 1e9}, r"max_turn_rate = 1000000000.0 is outside the allowed range"),
    ({"random_kappa_max": 1e9}, r"random_kappa_max = 1000000000.0 is outside"),
    ({"velocity_noise_std": (1e9, 0.0)}, r"velocity_noise_std\[0\] = 1000000000.0 is outside"),
    ({"horizon": 10**400}, r"horizon = 1000.* is outside the allowed range"),
    ({"n_robots": 10**7}, r"n_robots = 10000000 is outside the allowed range \[1, 1000000\]"),
]


@pytest.mark.parametrize("kwargs, pattern", BAD)
def test_bad_values_raise_with_name_value_and_range(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        EnvConfig(**kwargs)


def test_unknown_keys_list_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['fov'\]; known keys: .*fov_half_angle"):
        EnvConfig.from_dict({"fov": 0.5})
    with pytest.raises(ValueError, match=r"unknown reward key\(s\) \['speed'\]"):
        EnvConfig.from_dict({"reward": {"speed": 1.0}})
    with pytest.raises(ValueError, match=r"unknown config key"):
        EnvConfig().replace(radius=3.0)


def test_reward_weights_validated():
    with pytest.raises(ValueError, match=r"fov"):
        RewardWeights(fov=float("nan"))


def test_from_dict_roundtrip_and_lists():
    cfg = EnvConfig.from_dict({"n_robots": 3, "formation_radii": [4.0, 5.0, 6.0], "reward": {"fov": 2.0}})
    assert cfg.formation_radii == (4.0, 5.0, 6.0) and cfg.reward.fov == 2.0
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_core_rejects_bad_batch_and_actions():
    with pytest.raises(ValueError, match=r"batch_size must be an integer >= 1, got 0"):
        EncloseCore(EnvConfig(), 0)
    import numpy as np

    core = EncloseCore(EnvConfig(horizon=5), 2)
    core.reset(seeds=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 5, 2\)"):
        core.step(np.zeros((2, 5)))
    bad = np.zeros((2, 5, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        core.step(bad)
    with pytest.raises(ValueError, match=r"env_mask must have shape \(2,\)"):
        core.reset(env_mask=[True])
