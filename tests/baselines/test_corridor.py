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


# ------------------------------------------------------------------------------ mixed cameras
def _obstacle_distance(xy: np.ndarray, obstacles) -> np.ndarray:
    """(..., 2) points -> (...) distance to the nearest obstacle's boundary or inside (0), shapely:
    circles as discs, polygons (walls: two vertices) as shapes."""
    pts = shapely.points(xy.reshape(-1, 2))
    shapes = [shapely.Point(o.center).buffer(o.radius, quad_segs=256) if isinstance(o, Circle)
              else (shapely.LineString(o.vertices) if len(o.vertices) == 2 else shapely.Polygon(o.vertices))
              for o in obstacles]
    return np.min([shapely.distance(pts, s) for s in shapes], axis=0).reshape(xy.shape[:-1])


@pytest.mark.parametrize("scene", ["corridor", "pillars"])
def test_mixed_cameras_plan_and_simulate_around_obstacles(scene):
    """Per-robot half-angles (30, 32, 30, 34, 30 deg) with the scene's obstacles: the plan keeps
    every reference disc off the obstacles and the target inside each robot's own FOV, and the expert
    following it sees the target throughout without a collision; all checked from the poses."""
    from baselines.expert import plan_for_env
    from baselines.expert import start_on_plan
    from baselines.policy_spec import make_analytic_policy
    from enclose_env.rollout import reset_perturbation, rollout

    betas = np.radians([30.0, 32.0, 30.0, 34.0, 30.0])
    cfg = scenario_config(scene, fov_half_angle=tuple(betas))
    core = EncloseCore(cfg, batch_size=1)
    core.reset(seeds=0)
    plan = plan_for_env(core, 0, "variable-scale")
    assert plan.feasible and plan.meta["n_obstacles"] == len(cfg.obstacles)
    assert np.allclose(plan.fov_half_angle, betas)  # the plan keeps the cameras it was given
    tm = core.target_motion(0)
    t = np.linspace(tm.t[0], tm.t[-1], 2 * (tm.t.size - 1) + 1)  # the samples and their midpoints
    ref = plan.references(tm, t)
    tgt = tm.evaluate(t)
    assert _obstacle_distance(ref.pose[..., :2], cfg.obstacles).min() >= cfg.robot_safety_radius + 0.9 * plan.meta[
        "obstacle_margin"]

    def bearings(pose, tx, ty):
        """|beta_ti| from plane geometry: the direction to the target against each camera's axis,
        theta_0i + pi from the robot's heading (no mounting offsets here)."""
        look = np.arctan2(ty[:, None] - pose[..., 1], tx[:, None] - pose[..., 0])
        cam = pose[..., 2] + np.asarray(cfg.angles)[None, :] + math.pi
        return np.abs(np.arctan2(np.sin(look - cam), np.cos(look - cam)))

    b_ref = bearings(ref.pose, tgt.x, tgt.y)
    assert np.all(b_ref <= betas[None, :])
    # closed loop: the expert on this plan, from its reference poses at t = 0
    rec = rollout(core, make_analytic_policy("expert:variable-scale"), 0,
                  start=lambda c, p: start_on_plan(c, p, reset_perturbation(c)))
    pos, tr = rec["poses"][:, 0], rec["target"][:, 0, :3]
    assert pos.shape[0] == cfg.horizon + 1
    assert _obstacle_distance(pos[..., :2], cfg.obstacles).min() > cfg.robot_safety_radius
    assert np.all(bearings(pos, tr[:, 0], tr[:, 1]) <= betas[None, :])
    assert rec["in_fov"].all() and not rec["collision"].any()  # and the env agrees
