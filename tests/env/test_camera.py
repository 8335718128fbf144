"""Camera sensing: what a robot knows of the target when its camera does not see it."""

import math

import numpy as np
import pytest

from enclose_env import EncloseCore, EnvConfig
from enclose_env.core import MASKED_FIELDS, OBS_CLIP, OBS_DIM, OBS_FIELDS, TARGET_AGE_SCALE, UNKNOWN_TARGET

COL = {n: k for k, n in enumerate(OBS_FIELDS)}
MASKED = [COL[n] for n in MASKED_FIELDS]
VIS, AGE, SHARED = COL["target_visible"], COL["target_age"], COL["target_shared"]


def turn_robot_0(core, steps, rate=1.0):
    """Robot 0 turns on the spot, the others stand still; yields (obs, info) per step."""
    a = np.zeros((core.B, core.N, 2))
    a[:, 0, 1] = rate
    for _ in range(steps):
        obs, _, _, _, info = core.step(a)
        yield obs, info


def test_default_is_camera_sensing_and_the_masked_fields_are_the_measured_ones():
    cfg = EnvConfig()
    assert cfg.sensing == "camera" and cfg.communication == "none" and cfg.camera_range is None
    assert MASKED_FIELDS == ("bearing", "fov_margin", "range", "target_fx", "target_fy",
                             "target_cos_heading", "target_sin_heading")
    assert OBS_DIM == 26


@pytest.mark.parametrize("extra", [{}, {"bearing_noise_std": 0.01, "range_noise_std": 0.05}])
def test_turned_away_robot_holds_exactly_its_last_sighting(extra):
    core = EncloseCore(EnvConfig(horizon=100, **extra), 1)
    obs, info = core.reset(seeds=0)
    assert info["target_visible"].all() and np.all(obs[0, :, VIS] == 1.0)
    last, lost_at, blind_steps = obs[0, 0].copy(), None, 0
    for k, (obs, info) in enumerate(turn_robot_0(core, 40), start=1):
        o = obs[0, 0]
        assert bool(info["target_visible"][0, 0]) == bool(info["in_fov"][0, 0])  # no camera_range
        if info["target_visible"][0, 0]:
            assert o[VIS] == 1.0 and o[AGE] == 0.0
            last, lost_at = o.copy(), None
            continue
        blind_steps += 1
        if lost_at is None:
            lost_at = k
            assert np.all(obs[0, 1:, VIS] == 1.0)  # the others, standing still, still see it

        assert o[VIS] == 0.0 and o[SHARED] == 0.0
        np.testing.assert_array_equal(o[MASKED], last[MASKED])  # bit for bit the last measurement
        assert o[AGE] == pytest.approx((k - lost_at + 1) * core.dt / TARGET_AGE_SCALE, rel=1e-6)
        # what is not camera-measured moves on: the told velocity, own command, slot, time
        assert o[COL["time_fraction"]] == pytest.approx(k / 100)
    assert blind_steps > 10


def test_robot_that_never_saw_the_target_reads_the_unknown_value():
    core = EncloseCore(EnvConfig(horizon=20), 2)
    core.reset(seeds=0)
    poses = core.robots.copy()
    poses[1, 2, 2] += math.pi  # env 1, robot 3 looks away from the start
    obs, info = core.set_poses(poses, env_mask=[False, True])
    unknown = np.array([UNKNOWN_TARGET[n] for n in MASKED_FIELDS], dtype=np.float32)
    for _ in range(3):
        assert not info["target_visible"][1, 2] and info["target_visible"][0].all()
        np.testing.assert_array_equal(obs[1, 2, MASKED], unknown)
        assert obs[1, 2, AGE] == OBS_CLIP and obs[1, 2, VIS] == 0.0 and obs[1, 2, SHARED] == 0.0
        obs, _, _, _, info = core.step(np.zeros((2, 5, 2)))
    # a reset forgets: the same robot seen again after the reset
    obs, info = core.reset(seeds=0)
    assert info["target_visible"].all() and np.all(obs[..., AGE] == 0.0)


def true_relative(core, b, i, target=None):
    """The target's position (/ observation_scale) and heading in robot i's frame, from the world state
    (``target``: x, y, phi of the target to use instead of the current one)."""
    x, y, phi = core.robots[b, i]
    tx, ty, tphi = core.target_state()[b, :3] if target is None else target
    c, s = math.cos(phi), math.sin(phi)
    sc = core.cfg.observation_scale
    return np.array([(c * (tx - x) + s * (ty - y)) / sc, (-s * (tx - x) + c * (ty - y)) / sc,
                     math.cos(tphi - phi), math.sin(tphi - phi)])


@pytest.mark.parametrize("latency", [0, 2])
def test_share_gives_a_blind_robot_the_teams_measurement(latency):
    # the others stand still, so their (delayed) measurements are exact: the team's target is the
    # true one L steps ago, and robot 1 gets it in its own current frame
    core = EncloseCore(EnvConfig(horizon=60, communication="share", latency_steps=latency), 1)
    core.reset(seeds=0)
    cols = [COL["target_fx"], COL["target_fy"], COL["target_cos_heading"], COL["target_sin_heading"]]
    n_shared = 0
    targets = [core.target_state()[0, :3].copy()]
    for obs, info in turn_robot_0(core, 40):
        targets.append(core.target_state()[0, :3].copy())
        if info["target_visible"][0, 0] or not info["target_visible"][0, 1:].any():
            continue
        n_shared += 1
        o = obs[0, 0]
        assert o[VIS] == 0.0 and o[SHARED] == 1.0
        assert o[AGE] == pytest.approx(latency * core.dt / TARGET_AGE_SCALE, abs=1e-7)
        expect = true_relative(core, 0, 0, targets[max(len(targets) - 1 - latency, 0)])
        np.testing.assert_allclose(o[cols], expect, atol=2e-5 if latency else 2e-6)
        d = np.hypot(*expect[:2]) * core.cfg.observation_scale
        assert o[COL["range"]] * core.cfg.observation_scale == pytest.approx(d, abs=1e-3)
    assert n_shared > 10


def test_share_with_nobody_seeing_holds_the_last_team_measurement():
    core = EncloseCore(EnvConfig(horizon=60, communication="share"), 1)
    core.reset(seeds=0)
    a = np.zeros((1, 5, 2))
    a[0, :, 1] = 1.0  # everyone turns: soon nobody sees the target
    held = None
    for _ in range(30):
        obs, _, _, _, info = core.step(a)
        if not info["target_visible"][0].any():
            if held is None:
                held = obs[0].copy()
            np.testing.assert_array_equal(obs[0][:, MASKED], held[:, MASKED])
    assert held is not None


def test_camera_range_limits_detection():
    near = EncloseCore(EnvConfig(horizon=10, camera_range=6.0), 1)
    far = EncloseCore(EnvConfig(horizon=10, camera_range=4.0), 1)  # the formation sits at 5 m
    _, info = near.reset(seeds=0)
    assert info["target_visible"].all()
    obs, info = far.reset(seeds=0)
    assert info["in_fov"].all() and not info["target_visible"].any()
    assert np.all(obs[..., AGE] == OBS_CLIP)
    with pytest.raises(ValueError, match="camera_range"):
        EnvConfig(camera_range=0.0)
    with pytest.raises(ValueError, match="sensing"):
        EnvConfig(sensing="eyes")
    with pytest.raises(ValueError, match="communication"):
        EnvConfig(communication="radio")


def test_latency_delays_measurement_and_detection_together():
    # noise-free latency L: what a robot knows at step k is what it would know without latency at
    # k - L (the measurement and its detection travel together), only older by L dt
    L = 3
    cfgs = [EnvConfig(horizon=80, latency_steps=lat) for lat in (0, L)]
    cores = [EncloseCore(c, 1) for c in cfgs]
    runs = []
    for core in cores:
        core.reset(seeds=0)
        runs.append([o[0].copy() for o, _ in turn_robot_0(core, 50, rate=0.7)])
    keep = MASKED + [VIS, SHARED]
    n_blind = 0
    for k in range(L, 50):
        now, past = runs[1][k], runs[0][k - L]
        np.testing.assert_allclose(now[:, keep], past[:, keep], atol=3e-6)
        np.testing.assert_allclose(now[:, AGE], past[:, AGE] + L * 0.1 / TARGET_AGE_SCALE, atol=1e-6)
        n_blind += int(now[0, VIS] == 0)
    assert n_blind > 10


def test_full_sensing_measures_always():
    core = EncloseCore(EnvConfig(horizon=50, sensing="full"), 1)
    core.reset(seeds=0)
    for obs, info in turn_robot_0(core, 30):
        assert np.all(obs[0, :, VIS] == 1.0) and info["target_visible"].all()
        np.testing.assert_allclose(obs[0, 0, [COL["target_fx"], COL["target_fy"]]], true_relative(core, 0, 0)[:2],
                                   atol=2e-6)
    assert not info["in_fov"][0, 0]


def test_preview_is_the_told_future_motion():
    cfg = EnvConfig(horizon=2000, preview_steps=5)
    np.testing.assert_array_equal(cfg.preview_offsets, [20, 40, 60, 80, 100])  # 2, 4, ..., 10 s
    core = EncloseCore(cfg, 1)
    assert core.obs_dim == OBS_DIM + 10 and core.obs_fields[OBS_DIM:OBS_DIM + 2] == ("preview_v_1", "preview_omega_1")
    obs, _ = core.reset(seeds=0)
    tm = core.target_motion()
    for k in range(0, 30):
        for j, off in enumerate(cfg.preview_offsets):
            t = min((k + off), cfg.horizon) * cfg.dt
            v, w = np.interp(t, tm.t, tm.v), np.interp(t, tm.t, tm.omega)
            assert obs[0, 0, OBS_DIM + 2 * j] == pytest.approx(v / cfg.max_speed, abs=1e-6)
            assert obs[0, 3, OBS_DIM + 2 * j + 1] == pytest.approx(w / cfg.max_turn_rate, abs=1e-6)
        obs, *_ = core.step(np.zeros((1, 5, 2)))
    # near the end the preview holds the last sample
    end = EncloseCore(EnvConfig(horizon=30, preview_steps=2), 1)
    obs, _ = end.reset(seeds=0)
    last = end.target_table[0, -1]
    assert obs[0, 0, OBS_DIM + 2] == pytest.approx(last[3] / 1.5, abs=1e-6)
    with pytest.raises(ValueError, match="preview_steps"):
        EnvConfig(preview_steps=-1)


def test_faces_carry_the_camera_fields():
    import gymnasium

    from enclose_env.envs.parallel_env import EncloseParallelEnv

    pz = EncloseParallelEnv(horizon=30, preview_steps=3)
    gym = gymnasium.make("Enclose-v0", horizon=30, preview_steps=3)
    core = EncloseCore(EnvConfig(horizon=30, preview_steps=3), 1)
    o_pz, _ = pz.reset(seed=4)
    o_gym, _ = gym.reset(seed=4)
    o_core, _ = core.reset(seeds=[4])
    assert pz.observation_space("robot_0").shape == (32,) and gym.observation_space.shape == (160,)
    a = np.zeros((5, 2))
    a[0, 1] = 1.0
    for _ in range(20):
        o_pz, _, _, _, inf_pz = pz.step({f"robot_{i}": a[i] for i in range(5)})
        o_gym, *_ = gym.step(a.reshape(-1).astype(np.float32))
        o_core, *_ = core.step(a[None])
    np.testing.assert_array_equal(np.stack([o_pz[f"robot_{i}"] for i in range(5)]), o_core[0])
    np.testing.assert_array_equal(o_gym, o_core[0].reshape(-1))
    assert inf_pz["robot_0"]["target_visible"] is False and o_core[0, 0, VIS] == 0.0
