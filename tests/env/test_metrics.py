"""Episode metrics against values computed by hand on small synthetic arrays."""

import json
import math

import numpy as np
import pytest

from enclose_env.metrics import EpisodeRecorder, format_intervals, summarize, violation_intervals

DT = 0.5
RADII = np.array([2.0, 4.0])
SCALE = np.array([1.5, 1.0])  # max_speed m/s, max_turn_rate rad/s


def synthetic():
    """T = 4 samples, B = 2 envs, N = 2 robots; env 1 is a copy of env 0 (valid masks differ later)."""
    T, B, N = 4, 2, 2
    a = {
        "in_fov": np.zeros((T, B, N), bool),
        "fov_margin": np.zeros((T, B, N)),
        "scale_error": np.zeros((T, B, N)),
        "angle_error": np.zeros((T, B, N)),
        "collision": np.zeros((T, B, N), bool),
    }
    a["in_fov"][:, :, 0] = np.array([1, 1, 0, 1], bool)[:, None]
    a["in_fov"][:, :, 1] = np.array([0, 0, 1, 1], bool)[:, None]
    a["fov_margin"][:, :, 0] = np.array([0.1, 0.2, -0.05, 0.3])[:, None]
    a["fov_margin"][:, :, 1] = np.array([-0.2, -0.1, 0.05, 0.1])[:, None]
    a["scale_error"][:, :, 0] = np.array([0.1, -0.3, 0.2, 0.0])[:, None]
    a["scale_error"][:, :, 1] = np.array([0.4, 0.4, -0.4, 0.4])[:, None]
    a["angle_error"][:, :, 0] = np.array([0.0, -0.1, 0.2, 0.1])[:, None]
    a["angle_error"][:, :, 1] = np.array([-0.5, 0.0, 0.0, 0.0])[:, None]
    a["collision"][:, :, 0] = np.array([1, 0, 0, 1], bool)[:, None]
    a["collision"][:, :, 1] = np.array([0, 1, 1, 0], bool)[:, None]
    act = np.zeros((T - 1, B, N, 2))
    act[:, :, 0] = np.array([[1.0, 0.0], [0.5, 0.5], [0.5, -0.5]])[:, None]
    act[:, :, 1] = np.array([[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])[:, None]  # 2.0 is clipped to 1.0
    a["actions"] = act
    return a


def test_summary_matches_hand_computed_values():
    s = summarize(synthetic(), dt=DT, radii=RADII, speed_scale=SCALE, theta0=[-math.pi / 2, math.pi / 2])[0]
    assert s["n_samples"] == 4 and s["n_steps"] == 3 and s["duration"] == pytest.approx(1.5)
    assert s["time_in_fov"] == pytest.approx([75.0, 50.0])
    assert s["time_in_fov_mean"] == pytest.approx(62.5)
    assert s["time_all_in_fov"] == pytest.approx(25.0)  # only the last sample has both in view
    assert s["min_fov_margin_deg"] == pytest.approx([-0.05 * 180 / math.pi, -0.2 * 180 / math.pi])
    assert s["min_fov_margin_deg_overall"] == pytest.approx(-0.2 * 180 / math.pi)
    assert s["scale_error_mean"] == pytest.approx([0.15, 0.4])
    assert s["scale_error_max"] == pytest.approx([0.3, 0.4])
    assert s["scale_error_rel_max_overall"] == pytest.approx(max(0.3 / 2, 0.4 / 4))
    assert s["scale_error_rel_mean_overall"] == pytest.approx((0.15 / 2 + 0.4 / 4) / 2)
    assert s["angle_error_mean_deg"] == pytest.approx([0.1 * 180 / math.pi, 0.125 * 180 / math.pi])
    assert s["angle_error_max_deg"] == pytest.approx([0.2 * 180 / math.pi, 0.5 * 180 / math.pi])
    # |a|^2 per step: robot 0: 1, 0.5, 0.5; robot 1 (clipped): 1, 0, 0
    assert s["control_effort"] == pytest.approx([2 / 3, 1 / 3])
    # |delta a| / dt: robot 0: (sqrt(0.5) + 1) / 2 / 0.5; robot 1: (1 + 0) / 2 / 0.5
    assert s["smoothness"] == pytest.approx([(math.sqrt(0.5) + 1.0), 1.0])
    assert s["peak_v"] == pytest.approx([1.5, 1.5])
    assert s["peak_omega_deg"] == pytest.approx([0.5 * 180 / math.pi, 0.0])
    assert s["collision_steps"] == [2, 2]
    assert s["collision_steps_overall"] == 4  # some robot collides at every sample
    assert s["collision_events"] == 1  # one continuous env-level collision
    assert s["collision_events_per_robot"] == 3  # robot 0 twice, robot 1 once
    assert s["fov_violation_intervals"] == [[[1.0, 1.0]], [[0.0, 0.5]]]
    assert s["theta0_deg"] == pytest.approx([-90.0, 90.0])
    json.dumps(s, allow_nan=False)  # JSON-able, no NaN


def test_valid_masks_restrict_each_env_to_its_episode():
    a = synthetic()
    a["valid"] = np.array([[1, 1], [1, 1], [1, 0], [1, 0]], bool)  # env 1 ended after sample 1
    a["action_valid"] = np.array([[1, 1], [1, 0], [1, 0]], bool)
    s0, s1 = summarize(a, dt=DT, radii=RADII, speed_scale=SCALE)
    assert s0["time_in_fov"] == pytest.approx([75.0, 50.0])
    assert s1["n_samples"] == 2 and s1["n_steps"] == 1
    assert s1["time_in_fov"] == pytest.approx([100.0, 0.0])
    assert s1["min_fov_margin_deg"] == pytest.approx([0.1 * 180 / math.pi, -0.2 * 180 / math.pi])
    assert s1["control_effort"] == pytest.approx([1.0, 1.0])
    assert s1["smoothness"] == pytest.approx([0.0, 0.0])  # a single command has no difference
    assert s1["fov_violation_intervals"] == [[], [[0.0, 0.5]]]


def test_recorder_gives_the_same_summary_as_the_arrays():
    a = synthetic()
    rec = EpisodeRecorder(2, 2, DT)
    first = {k: a[k][0] for k in ("in_fov", "fov_margin", "scale_error", "angle_error", "collision")}
    filler = {k: np.zeros((2, 2)) for k in ("bearing", "d", "theta", "slot_distance", "target_visible", "unseen_reason")}
    rec.record_reset({**first, **filler}, poses=np.zeros((2, 2, 3)))
    for k in range(3):
        info = {key: a[key][k + 1] for key in first}
        rec.record_step(a["actions"][k], {**info, **filler}, poses=np.full((2, 2, 3), float(k)))
    arr = rec.arrays()
    assert arr["in_fov"].shape == (4, 2, 2) and arr["poses"].shape == (4, 2, 2, 3)
    assert np.allclose(arr["times"], [0.0, 0.5, 1.0, 1.5])
    assert np.all(arr["actions"] <= 1.0)  # recorded as executed (clipped)
    assert rec.summarize(RADII, SCALE) == summarize(a, dt=DT, radii=RADII, speed_scale=SCALE)


def test_recorder_rejects_bad_input():
    rec = EpisodeRecorder(1, 2, 0.1)
    with pytest.raises(RuntimeError, match="record_reset"):
        rec.record_step(np.zeros((1, 2, 2)), {})
    with pytest.raises(ValueError, match="info lacks the key 'bearing'"):
        rec.record_reset({})
    with pytest.raises(ValueError, match=r"dt = 0.0 is outside the allowed range"):
        EpisodeRecorder(1, 2, 0.0)
    with pytest.raises(ValueError, match="batch_size"):
        EpisodeRecorder(0, 2, 0.1)
    with pytest.raises(ValueError, match=r"must be \(T - 1, 1, 2, 2\)"):
        a = synthetic()
        summarize({**{k: v[:, :1] for k, v in a.items() if k != "actions"}, "actions": np.zeros((3, 2, 2, 2))},
                  dt=DT, radii=RADII, speed_scale=SCALE)


def test_violation_intervals_and_format():
    t = 0.1 * np.arange(8)
    inside = np.array([0, 0, 1, 1, 0, 1, 0, 0], bool)
    iv = violation_intervals(inside, t)
    assert iv == [(0.0, 0.1), (pytest.approx(0.4), pytest.approx(0.4)), (pytest.approx(0.6), pytest.approx(0.7))]
    assert format_intervals(iv) == "0.0-0.1, 0.4-0.4, 0.6-0.7"
    assert violation_intervals(np.ones(5, bool), t[:5]) == []
    assert format_intervals([]) == "-"
