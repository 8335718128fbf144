"""The corridor: the variable-scale plan keeps d(t) <= d_max(t) from the walls under the FOV
constraints, and the expert following it goes through with the target in every camera and no
collision. Everything is checked from positions with shapely (distances to the walls, lines of
sight) and with the bearing recomputed from the poses, not from the planner's or the env's numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from baselines.constraints import InfeasiblePlanError  # noqa: E402
from baselines.strategies import make_plan, plan_for_config  # noqa: E402
from enclose_env.core import EncloseCore  # noqa: E402
from enclose_env.obstacles import Circle  # noqa: E402
from enclose_env.scenarios import corridor_walls, scenario_config  # noqa: E402
from enclose_env.target import make_target  # noqa: E402


def _walls(obstacles):
    return [shapely.LineString(o.vertices) for o in obstacles]


def _wall_distance(xy: np.ndarray, walls) -> np.ndarray:
    """(..., 2) points -> (...) distance to the nearest wall (shapely)."""
    pts = shapely.points(xy.reshape(-1, 2))
    return np.min([shapely.distance(pts, w) for w in walls], axis=0).reshape(xy.shape[:-1])


@pytest.fixture(scope="module")
def corridor():
    cfg = scenario_config("corridor")
    tm = EncloseCore(cfg, batch_size=1).target_motion(0)
    return cfg, tm


def test_plan_keeps_every_disc_off_the_walls_between_the_samples_too(corridor):
    cfg, tm = corridor
    plan = plan_for_config(cfg, "variable-scale", tm, times=tm.t)
    m = plan.meta
    assert m["n_obstacles"] == 6 and m["a"] > 0
    # the narrow part (8 m) fits the pentagon at (4 - 0.5 - margin) / sin(108 deg) at most
    assert m["d_wall_min"] == pytest.approx((4.0 - 0.5 - m["obstacle_margin"]) / math.sin(0.6 * math.pi), abs=0.011)
    # on a grid 4x finer than the samples, from the reference positions: every robot's centre is at
    # least R_r from every wall, and the target is in every reference camera (bearing from poses)
    t = np.linspace(tm.t[0], tm.t[-1], 4 * (tm.t.size - 1) + 1)
    ref = plan.references(tm, t)
    dist = _wall_distance(ref.pose[..., :2], _walls(cfg.obstacles))
    assert dist.min() >= cfg.robot_safety_radius + 0.9 * m["obstacle_margin"]
    tgt = tm.evaluate(t)
    look = np.arctan2(tgt.y[:, None] - ref.pose[..., 1], tgt.x[:, None] - ref.pose[..., 0])
    cam = ref.pose[..., 2] + np.asarray(plan.camera_angles)[None, :]
    bearing = np.abs(np.arctan2(np.sin(look - cam), np.cos(look - cam)))
    assert bearing.max() < cfg.fov_half_angle
    # it shrinks only where it must: the prescribed d_0 = 5 m before and after the passage
    d = plan.formation(t).d.max(axis=1)
    x = tgt.x
    assert np.allclose(d[x < 25.0], 5.0, atol=2e-3) and np.allclose(d[x > 80.0], 5.0, atol=2e-3)
    narrow = (x > 43.2) & (x < 58.0)  # robots 1 and 4 sit 1.1 m behind the target
    assert d[narrow].max() <= m["d_wall_min"] + 1e-9


def test_expert_goes_through_in_view_and_without_collisions(corridor):
    from enclose_cli.policies import make_policy
    from enclose_cli.simulate import plan_start
    from enclose_env.rollout import rollout

    cfg, _ = corridor
    core = EncloseCore(cfg, batch_size=1)
    rec = rollout(core, make_policy("expert:variable-scale"), 0, start=plan_start)
    pos, tgt = rec["poses"][:, 0], rec["target"][:, 0, :3]
    assert tgt[-1, 0] > 90.0  # the target went all the way through
    walls = _walls(cfg.obstacles)
    # zero collisions: every robot's disc clear of every wall and of the other robots, at every sample
    assert _wall_distance(pos[..., :2], walls).min() > cfg.robot_safety_radius
    gap = np.hypot(*(pos[:, :, None, :2] - pos[:, None, :, :2]).transpose(3, 0, 1, 2))
    assert (gap + 1e9 * np.eye(cfg.n_robots)).min() > 2 * cfg.robot_safety_radius
    # 100 % in view: the bearing recomputed from the poses, and every line of sight clear of the walls
    look = np.arctan2(tgt[:, None, 1] - pos[..., 1], tgt[:, None, 0] - pos[..., 0])
    cam = pos[..., 2] + core.camera[None, :]
    bearing = np.abs(np.arctan2(np.sin(look - cam), np.cos(look - cam)))
    assert bearing.max() < cfg.fov_half_angle
    sight = shapely.linestrings(np.stack([pos[..., :2], np.broadcast_to(tgt[:, None, :2], pos[..., :2].shape)],
                                         axis=-2).reshape(-1, 2, 2))
    assert not any(shapely.intersects(sight, w).any() for w in walls)
    assert rec["in_fov"].all() and not rec["collision"].any()  # and the env agrees


def test_walls_that_leave_less_room_than_collision_avoidance_are_named():
    # 2.5 m wide between x = 40 and 60 m: robots 1 and 4 (theta_0 = -108, 108 deg) would sit at most
    # (1.25 - 0.55) / sin(108 deg) = 0.74 m out, but eq. 45 needs d >= (R_t + R_r) = 1 m
    walls = corridor_walls((30.0, 40.0, 60.0, 70.0), (18.0, 2.5, 2.5, 18.0))
    kw = dict(formation_radii=5.0, formation_angles=np.radians([-108.0, -36.0, 36.0, 108.0, 180.0]),
              fov_half_angle=math.radians(30.0), robot_safety_radius=0.5, target_safety_radius=0.5)
    with pytest.raises(InfeasiblePlanError) as err:
        make_plan("variable-scale", make_target("line"), obstacles=walls, **kw)
    e = err.value
    assert e.robots == [0, 3] and "collision avoidance (eq. 45) needs d >= 1 m" in str(e)
    assert e.times.min() > 70.0 and e.times.max() < 130.0  # x = 0.5 t within the narrow part
    # the FOV: a target of radius 2 m fills a 30 deg half-angle closer than 2 / sin(30 deg) = 4 m, but
    # the 8 m passage allows robots 1 and 4 at most (4 - 0.55) / sin(108 deg) = 3.63 m
    with pytest.raises(InfeasiblePlanError, match=r"the target's size \(R = 2 m, eq. 44\) needs d >= 4 m") as err:
        make_plan("variable-scale", make_target("line"), obstacles=corridor_walls(), target_radius=2.0, **kw)
    assert err.value.robots == [0, 3] and 84.0 < err.value.times.min() < err.value.times.max() < 121.0
    # a pillar on the target's path: no disc fits between the target and it
    with pytest.raises(InfeasiblePlanError, match="the target passes within 0.55 m"):
        make_plan("variable-scale", make_target("line"), obstacles=(Circle((50.0, 0.3), 0.5),), **kw)


def test_only_the_strategies_that_plan_around_obstacles_take_them():
    walls = corridor_walls()
    kw = dict(formation_radii=5.0, formation_angles=np.radians([-108.0, -36.0, 36.0, 108.0, 180.0]),
              fov_half_angle=math.radians(30.0))
    with pytest.raises(ValueError, match="does not plan around obstacles.*variable-scale"):
        make_plan("constant-angles", make_target("line"), obstacles=walls, **kw)
    # config mappings are accepted, and without obstacles nothing changes
    as_dicts = [{"kind": "polygon", "vertices": [list(v) for v in w.vertices]} for w in walls]
    p = make_plan("variable-scale", make_target("line"), obstacles=as_dicts, **kw)
    assert p.meta["n_obstacles"] == 6
    free = make_plan("variable-scale", make_target("paper-ellipse"), **kw)
    again = make_plan("variable-scale", make_target("paper-ellipse"), obstacles=(), **kw)
    assert free.meta["a"] == again.meta["a"] and "n_obstacles" not in again.meta


# ------------------------------------------------------------------------------ the CLI
def test_cli_plan_and_simulate_in_the_corridor(tmp_path):
    import json

    from click.testing import CliRunner

    from enclose_cli.main import main

    r = CliRunner()
    res = r.invoke(main, ["plan", "--scenario", "corridor", "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["strategy"] == "variable-scale" and info["scenario"] == "corridor" and info["n_obstacles"] == 6
    assert info["d_wall_min"] == pytest.approx(3.45 / math.sin(0.6 * math.pi), abs=0.011)
    # a strategy that ignores obstacles is refused in a scene that has them; walls too tight: exit 3
    bad = r.invoke(main, ["plan", "--scenario", "corridor", "--strategy", "constant-angles"])
    assert bad.exit_code == 2 and "does not plan around obstacles" in bad.output
    tight = r.invoke(main, ["plan", "--scenario", "corridor", "--robot-safety-radius", "2.5"])
    assert tight.exit_code == 3 and "the obstacles allow a scale of at most" in tight.output
    # the same scene in simulate: the expert goes through, the rigid formation hits the walls
    out = {}
    for policy in ("expert:variable-scale", "rigid"):
        res = r.invoke(main, ["simulate", "--scenario", "corridor", "--policy", policy, "--json"])
        assert res.exit_code == 0, res.output
        out[policy] = json.loads(res.output)
    exp, rigid = out["expert:variable-scale"], out["rigid"]
    assert exp["config"]["target"] == "line" and len(exp["config"]["obstacles"]) == 6
    assert exp["metrics"]["time_all_in_fov"] == 100.0 and exp["metrics"]["collision_steps_overall"] == 0
    assert rigid["metrics"]["collision_steps_overall"] > 0
    # --target overrides the scene's motion and keeps its walls
    res = r.invoke(main, ["simulate", "--scenario", "corridor", "--target", "circle", "--horizon", "5", "--json"])
    cfg = json.loads(res.output)["config"]
    assert cfg["target"] == "circle" and len(cfg["obstacles"]) == 6
