"""Scenarios: the tests that also use `baselines` (the others: tests/env/test_scenarios.py)."""

from __future__ import annotations
import numpy as np
import pytest


shapely = pytest.importorskip("shapely")


from enclose_env import EncloseCore  # noqa: E402
from enclose_env.obstacles import Circle  # noqa: E402
from enclose_env.scenarios import scenario_config  # noqa: E402


def _shape(o):
    if isinstance(o, Circle):
        return None
    v = o.vertices
    return shapely.LineString(v) if len(v) == 2 else shapely.Polygon(v)


def test_ray_clearance_matches_shapely_and_the_corridor_squeezes_the_pentagon():
    from enclose_env.obstacles import ray_clearance
    from enclose_env.scenarios import corridor_walls

    rng = np.random.default_rng(5)
    walls = corridor_walls()
    obstacles = (*walls, Circle((50.0, 2.0), 0.7))
    poses = np.column_stack([rng.uniform(25, 75, 300), rng.uniform(-2.5, 2.5, 300), rng.uniform(-0.4, 0.4, 300)])
    angles = np.linspace(-np.pi, np.pi, 7, endpoint=False)
    rr, step, d_hi = 0.5, 0.01, 12.0
    d = ray_clearance(obstacles, poses, angles, rr, step=step, d_hi=d_hi)
    geoms = [shapely.Point(o.center) if isinstance(o, Circle) else _shape(o) for o in obstacles]
    radius = [o.radius if isinstance(o, Circle) else 0.0 for o in obstacles]

    def clearance(geom):  # distance to the nearest obstacle's boundary or inside, minus its radius
        return min(shapely.distance(geom, g) - r for g, r in zip(geoms, radius))

    for k in range(0, 300, 7):
        for i, a in enumerate(angles):
            u = np.array([np.cos(poses[k, 2] + a), np.sin(poses[k, 2] + a)])
            p0 = poses[k, :2]
            if d[k, i] > 0:  # the swept disc up to d is clear, to the grid's resolution
                assert clearance(shapely.LineString([p0, p0 + d[k, i] * u])) >= rr - step - 1e-9
            if d[k, i] < d_hi:  # one grid step further the disc touches an obstacle
                assert clearance(shapely.Point(p0 + (d[k, i] + step) * u)) < rr
    # the corridor's narrow part (8 m) fits the pentagon at <= (4 - 0.5) / sin(108 deg) = 3.68 m only
    cfg = scenario_config("corridor")
    mid = np.array([[50.0, 0.0, 0.0]])
    lim = ray_clearance(cfg.obstacles, mid, cfg.angles, cfg.robot_safety_radius, step=0.001)
    assert float(lim.min()) == pytest.approx(3.5 / np.sin(0.6 * np.pi), abs=2e-3)
    # and the rigid pentagon (d_0 = 5 m) driving through collides with the walls, from its poses
    core = EncloseCore(cfg.replace(horizon=1200), batch_size=1)
    from baselines.policies import rigid_formation_policy
    from enclose_env.rollout import rollout

    rec = rollout(core, rigid_formation_policy(), 0)
    pos = rec["poses"][:, 0, :, :2].reshape(-1, 2)
    wall_d = np.min([shapely.distance(shapely.points(pos), _shape(w)) for w in walls], axis=0)
    assert np.any(wall_d < cfg.robot_safety_radius) and rec["collision"].any()
