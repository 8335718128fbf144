"""Heterogeneous teams: per-robot camera half-angles, mounting offsets and speed limits.

The planner's answers for a mixed team are checked against each robot solved alone with its own
camera, and against a brute-force search that knows nothing of the planner's formulas: the robot's
reference path is built from the target's pose, its heading from finite differences of that path, and
its image angle from the geometry (camera at theta_0i + pi + delta_i from the heading).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.constraints import InfeasiblePlanError, planning_fov_half_angle
from baselines.expert import make_expert, start_on_plan
from baselines.strategies import make_plan, plan_for_config
from baselines.tracking import tracking_command
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_FIELDS, EncloseCore, make_target
from enclose_env.rollout import rollout

DEG = math.pi / 180
BETAS = np.radians([20.0, 30.0, 45.0, 30.0, 30.0])
OFFSETS = np.radians([0.0, 0.0, 0.0, 10.0, 0.0])  # robot 4's camera is mounted 10 deg off the paper's axis
MIXED = EnvConfig(fov_half_angle=tuple(BETAS), camera_offset=tuple(OFFSETS),
                  max_speed=(1.5, 1.5, 2.0, 1.5, 1.2), max_turn_rate=(1.0, 0.8, 1.0, 1.2, 1.0))
COL = {name: k for k, name in enumerate(OBS_FIELDS)}


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def brute_force_bearing(tm, t, d: float, theta, theta0: float, offset: float) -> np.ndarray:
    """Image angle (T, K) of a robot held at constant polar coordinates (d, theta (K,)) in the target's
    frame: path from the target's pose, heading from central differences of the path, camera at
    theta0 + pi + offset from the heading. No planner formula is used."""
    st = tm.evaluate(t)
    ang = st.phi[:, None] + np.asarray(theta, dtype=float)[None, :]
    px, py = st.x[:, None] + d * np.cos(ang), st.y[:, None] + d * np.sin(ang)
    heading = np.arctan2(np.gradient(py, t, axis=0), np.gradient(px, t, axis=0))
    los = np.arctan2(st.y[:, None] - py, st.x[:, None] - px)
    return _wrap(los - heading - (theta0 + np.pi + offset))


def brute_force_constant_angle(tm, t, d, theta0, beta, offset, step_deg=0.05):
    """The constant angle closest to theta0 keeping |bearing| <= beta at every sample, by scanning a
    grid of step_deg; None when no grid angle works."""
    dev = np.radians(np.arange(-120.0, 120.0 + 1e-9, step_deg))
    dev = dev[np.argsort(np.abs(dev), kind="stable")]
    for chunk in np.array_split(dev, 24):
        ok = np.all(np.abs(brute_force_bearing(tm, t, d, theta0 + chunk, theta0, offset)) <= beta, axis=0)
        if ok.any():
            return float(theta0 + chunk[np.argmax(ok)])
    return None


# ---------------------------------------------------------------------- config
def test_per_robot_fields_accept_one_value_or_one_per_robot():
    cfg = EnvConfig.from_dict({"fov_half_angle": [0.3, 0.4, 0.5, 0.5, 0.5], "max_speed": 2.0,
                               "camera_offset": [0, 0, 0.1, 0, 0]})
    assert cfg.fov_half_angle == (0.3, 0.4, 0.5, 0.5, 0.5) and cfg.max_speed == 2.0
    np.testing.assert_array_equal(cfg.fov_half_angles, [0.3, 0.4, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(cfg.max_speeds, [2.0] * 5)
    np.testing.assert_allclose(cfg.planning_half_angles, [0.3, 0.4, 0.4, 0.5, 0.5])
    assert cfg.heterogeneous and not EnvConfig().heterogeneous
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg  # round trip through YAML/JSON-like dicts
    assert planning_fov_half_angle(EnvConfig()) == EnvConfig().fov_half_angle  # one camera: unchanged


@pytest.mark.parametrize("kw, words", [
    ({"fov_half_angle": (0.3, 0.4)}, ["fov_half_angle", "n_robots = 5", "2"]),
    ({"fov_half_angle": (0.3, 0.4, 3.5, 0.5, 0.5)}, ["fov_half_angle[2]", "3.5", "3.14159"]),
    ({"max_speed": (1.0, 1.0, 1.0, -1.0, 1.0)}, ["max_speed[3]", "-1.0", "(0.0, 1000.0]"]),
    ({"max_turn_rate": 0.0}, ["max_turn_rate", "0.0", "(0.0, 1000.0]"]),
    ({"camera_offset": (0, 0, 0, 0, 4.0)}, ["camera_offset[4]", "4.0", "3.14159"]),
    ({"fov_half_angle": ("a", 0.4, 0.5, 0.5, 0.5)}, ["fov_half_angle", "'a'"]),
])
def test_per_robot_fields_bad_values_name_the_entry_and_the_range(kw, words):
    with pytest.raises(ValueError) as exc:
        EnvConfig(**kw)
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_planning_refuses_an_offset_that_leaves_no_window():
    cfg = EnvConfig(camera_offset=(0, 0, 0, 0.6, 0))  # 34 deg off a 30 deg camera
    with pytest.raises(ValueError, match=r"camera_offset\[3\] = 0.6 rad .*robot 4"):
        plan_for_config(cfg, "constant-angles", None, kappa_max=0.1)


# ---------------------------------------------------------------------- core
def test_each_robot_moves_with_its_own_limits_and_observes_its_own_constants():
    cfg = MIXED.replace(horizon=5)
    core = EncloseCore(cfg, 2)
    obs, _ = core.reset(seeds=0)
    before = core.robots.copy()
    obs, *_ = core.step(np.tile([1.0, 0.0], (2, 5, 1)))  # full speed ahead, no turn: a straight chord
    step = np.hypot(*(core.robots[..., :2] - before[..., :2]).transpose(2, 0, 1))
    np.testing.assert_allclose(step, np.broadcast_to(np.array(cfg.max_speed) * cfg.dt, (2, 5)), atol=1e-12)
    np.testing.assert_allclose(obs[0, :, COL["fov_half_angle"]], BETAS / np.pi, atol=1e-7)
    np.testing.assert_allclose(obs[0, :, COL["camera_offset"]], OFFSETS / np.pi, atol=1e-7)
    np.testing.assert_allclose(obs[0, :, COL["max_speed"]], np.array(cfg.max_speed) / cfg.observation_scale, atol=1e-7)
    np.testing.assert_allclose(obs[0, :, COL["max_turn_rate"]], np.array(cfg.max_turn_rate) / np.pi, atol=1e-7)
    # the told target speed is relative to each robot's own limit
    v_t = core.target_state()[0, 3]
    np.testing.assert_allclose(obs[0, :, COL["target_v"]], v_t / np.array(cfg.max_speed), rtol=1e-6)
    # the offset camera turns the image angle by -delta: same pose, same target, bearing shifted
    plain = EncloseCore(cfg.replace(camera_offset=0.0), 2)
    plain.reset(seeds=0)
    plain.step(np.tile([1.0, 0.0], (2, 5, 1)))
    np.testing.assert_array_equal(plain.robots, core.robots)
    diff = _wrap(plain.last_info["bearing"] - core.last_info["bearing"])
    np.testing.assert_allclose(diff, np.broadcast_to(OFFSETS, (2, 5)), atol=1e-12)


def test_renderer_draws_each_wedge_with_its_own_width_and_axis():
    from enclose_env.viz.rendering import Renderer

    core = EncloseCore(MIXED.replace(horizon=5))
    core.reset(seeds=[0])
    r = Renderer(core, size_px=120)
    r.reset()
    r.rgb_array()
    for i, w in enumerate(r._layers[0]["wedges"]):
        assert w.theta2 - w.theta1 == pytest.approx(2 * math.degrees(BETAS[i]))
        axis = 0.5 * (w.theta1 + w.theta2)
        expect = math.degrees(core.robots[0, i, 2] + core.cfg.angles[i] + np.pi + OFFSETS[i])
        assert (axis - expect + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-9)


def test_tracking_saturates_each_robot_at_its_own_limits():
    cmd = tracking_command(np.full(3, 50.0), 0.0, 0.0, 0.0, np.full(3, 9.0), np.array([0.5, 1.0, 2.0]),
                           np.array([0.2, 0.4, 0.8]))
    np.testing.assert_allclose(cmd, [[0.5, 0.2], [1.0, 0.4], [2.0, 0.8]])


# ---------------------------------------------------------------------- planner vs per-robot feasibility
@pytest.fixture(scope="module")
def paper():
    cfg = EnvConfig()
    tm = make_target(cfg)
    t = np.arange(0.0, 200.0 + 1e-9, 0.05)
    return cfg, tm, t


def test_constant_angles_of_a_mixed_team_equal_each_robot_alone_and_brute_force(paper):
    cfg, tm, t = paper
    team = plan_for_config(MIXED, "constant-angles", tm)
    assert team.fov_half_angle == pytest.approx(tuple(MIXED.planning_half_angles))
    for i in range(5):
        solo = make_plan("constant-angles", tm, formation_radii=[5.0], formation_angles=[cfg.angles[i]],
                         fov_half_angle=float(MIXED.planning_half_angles[i]))
        assert team.angles[i] == pytest.approx(solo.angles[0], abs=1e-12)  # robot i alone: same answer
        b = brute_force_bearing(tm, t, 5.0, [team.angles[i]], cfg.angles[i], OFFSETS[i])[:, 0]
        assert np.all(np.abs(b) <= BETAS[i] + 1e-4), i  # in its own camera, offset included
        bf = brute_force_constant_angle(tm, t, 5.0, cfg.angles[i], BETAS[i], OFFSETS[i])
        dev_plan, dev_bf = abs(_wrap(team.angles[i] - cfg.angles[i])), abs(_wrap(bf - cfg.angles[i]))
        if OFFSETS[i] == 0:
            assert dev_plan == pytest.approx(dev_bf, abs=0.06 * DEG), i  # the closest angle, to the grid
        else:  # the planner keeps the symmetric window beta - |delta|: feasible, never closer than the optimum
            assert dev_plan >= dev_bf - 0.06 * DEG


def test_a_robot_with_too_narrow_a_camera_is_named_and_brute_force_agrees(paper):
    cfg, tm, t = paper
    betas = np.radians([30.0, 30.0, 4.0, 30.0, 30.0])
    with pytest.raises(InfeasiblePlanError) as exc:
        make_plan("constant-angles", tm, formation_radii=np.full(5, 5.0), formation_angles=cfg.angles,
                  fov_half_angle=betas)
    assert exc.value.robots == [2]
    alone = [brute_force_constant_angle(tm, t, 5.0, cfg.angles[i], betas[i], 0.0, step_deg=0.2) for i in range(5)]
    assert [a is None for a in alone] == [False, False, True, False, False]


def test_constant_scale_is_set_by_the_narrowest_camera(paper):
    cfg, tm, t = paper
    team = make_plan("constant-scale", tm, formation_radii=np.full(5, 5.0), formation_angles=cfg.angles,
                     fov_half_angle=BETAS)
    solo = [make_plan("constant-scale", tm, formation_radii=[5.0], formation_angles=[cfg.angles[i]],
                      fov_half_angle=float(BETAS[i])).meta["d_c"] for i in range(5)]
    assert team.meta["d_c"] == pytest.approx(min(solo), rel=1e-12)
    for i in range(5):  # brute force: every robot in its own FOV at the team's scale
        b = brute_force_bearing(tm, t, team.meta["d_c"], [cfg.angles[i]], cfg.angles[i], 0.0)[:, 0]
        assert np.max(np.abs(b)) <= BETAS[i] + 1e-6


@pytest.mark.parametrize("strategy", ["variable-angles", "reachable-angles"])
def test_per_robot_angle_plans_equal_each_robot_planned_alone(paper, strategy):
    cfg, tm, t = paper
    team = make_plan(strategy, tm, formation_radii=np.full(5, 5.0), formation_angles=cfg.angles, fov_half_angle=BETAS)
    ft = team.formation(t)
    for i in range(5):
        solo = make_plan(strategy, tm, formation_radii=[5.0], formation_angles=[cfg.angles[i]],
                         fov_half_angle=float(BETAS[i]))
        np.testing.assert_allclose(ft.theta[:, i], solo.formation(t).theta[:, 0], atol=1e-9)
    r = team.references(tm, t)
    assert np.all(np.abs(r.bearing) <= BETAS + 1e-9)


@pytest.mark.parametrize("strategy", ["variable-scale", "combined"])
def test_shared_scale_plans_keep_every_camera_in_view(paper, strategy):
    """The scale is shared, so no robot can be planned alone; the check is each robot's own camera,
    on a grid 4x finer than the planner's."""
    cfg, tm, _ = paper
    team = make_plan(strategy, tm, formation_radii=np.full(5, 5.0), formation_angles=cfg.angles, fov_half_angle=BETAS)
    fine = np.linspace(0.0, 200.0, 8001)
    r = team.references(tm, fine)
    assert np.all(np.abs(r.bearing) <= BETAS + 1e-9)
    homog = make_plan(strategy, tm, formation_radii=np.full(5, 5.0), formation_angles=cfg.angles,
                      fov_half_angle=float(BETAS.min()))  # every camera as narrow as the narrowest
    assert np.mean(team.formation(fine).d) >= np.mean(homog.formation(fine).d) - 1e-9


# ---------------------------------------------------------------------- closed loop, from poses
@pytest.mark.parametrize("strategy", ["constant-scale", "variable-scale", "constant-angles", "variable-angles",
                                      "combined"])
def test_experts_keep_every_mixed_camera_in_view(strategy):
    cfg = MIXED.replace(horizon=1000)  # the first curvature peak of the ellipse and half the loop
    core = EncloseCore(cfg, 1)
    res = rollout(core, make_expert(strategy), 0, start=start_on_plan)
    a = res.arrays
    assert a["in_fov"][:, 0].all(), (strategy, a["in_fov"][:, 0].mean(axis=0))
    # recomputed from the poses, independently of the core's flags: each robot, its own camera
    tgt, pose = res.arrays["target"][:, 0], res.arrays["poses"][:, 0]
    los = np.arctan2(tgt[:, None, 1] - pose[..., 1], tgt[:, None, 0] - pose[..., 0])
    bearing = _wrap(los - pose[..., 2] - (cfg.angles + np.pi + OFFSETS))
    assert np.all(np.abs(bearing) <= BETAS)
    speed = np.abs(a["actions"][:, 0, :, 0]) * np.array(cfg.max_speed)
    assert np.all(speed <= np.array(cfg.max_speed) + 1e-12)


def test_episode_file_and_viewer_data_carry_each_camera(tmp_path):
    """The saved episode keeps the per-robot values; the viewer draws each wedge from them."""
    from enclose_env.io.episode import load_episode, save_episode
    from enclose_env.viz.html_view import episode_page_data

    core = EncloseCore(MIXED.replace(horizon=20), 1)
    res = rollout(core, make_expert("constant-angles"), 0, start=start_on_plan)
    path = save_episode(tmp_path / "mixed.npz", res, policy="expert:constant-angles", seed=0)
    ep = load_episode(path)
    assert ep.meta["fov_half_angle"] == pytest.approx(list(BETAS))
    assert ep.meta["max_speed"] == pytest.approx(list(MIXED.max_speed))
    assert EnvConfig.from_dict(ep.meta["config"]) == MIXED.replace(horizon=20)
    data = episode_page_data(path)
    assert data["fov_half_angles"] == pytest.approx(list(BETAS))
    expect = _wrap(MIXED.angles + np.pi + OFFSETS)
    assert _wrap(np.array(data["camera_angle"]) - expect) == pytest.approx(np.zeros(5), abs=1e-12)
    assert "20.0/30.0/45.0/30.0/30.0" in " ".join(data["header"]["lines"])


def test_the_rigid_formation_runs_with_any_camera_mounting():
    """Only planning needs |delta_i| < beta_i; the rigid formation plans nothing."""
    cfg = EnvConfig(camera_offset=(0.0, 0.0, 0.0, math.pi, 0.0), horizon=30)  # robot 4 looks backwards
    core = EncloseCore(cfg, 1)
    res = rollout(core, make_expert("rigid"), 0)
    in_fov = res.arrays["in_fov"][:, 0]
    assert not in_fov[:, 3].any() and in_fov[:, [0, 1, 2, 4]].all()
