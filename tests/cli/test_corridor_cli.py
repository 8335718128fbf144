"""Corridor: the tests that also use `enclose_cli` (the others: tests/baselines/test_corridor.py)."""

from __future__ import annotations
import math
import numpy as np
import pytest


shapely = pytest.importorskip("shapely")


from enclose_env.core import EncloseCore  # noqa: E402
from enclose_env.scenarios import scenario_config  # noqa: E402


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


def test_expert_goes_through_in_view_and_without_collisions(corridor):
    from baselines.policy_spec import make_analytic_policy as make_policy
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
