"""Obstacles, collisions and occlusion against shapely (an independent geometry library), and the
scenario registry."""

from __future__ import annotations

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from enclose_env import EncloseCore, EnvConfig  # noqa: E402
from enclose_env._kernels import OBS_FIELDS  # noqa: E402
from enclose_env.obstacles import Circle, Polygon  # noqa: E402
from enclose_env.scenarios import SCENARIOS, scenario_config  # noqa: E402

VIS = OBS_FIELDS.index("target_visible")
EPS = 1e-9  # shapely distances this close to a threshold are ambiguous in floating point: skipped


def _random_obstacles(rng: np.random.Generator, centre: np.ndarray, n: int) -> list:
    out = []
    for _ in range(n):
        c = centre + rng.uniform(-8, 8, 2)
        kind = rng.integers(3)
        if kind == 0:
            out.append(Circle((float(c[0]), float(c[1])), float(rng.uniform(0.2, 2.0))))
        elif kind == 1:  # a convex polygon: the hull of random points
            pts = c + rng.uniform(-2, 2, (int(rng.integers(3, 8)), 2))
            hull = shapely.convex_hull(shapely.multipoints(pts))
            if hull.geom_type != "Polygon" or hull.area < 1e-3:
                continue
            out.append(Polygon(tuple(map(tuple, np.asarray(hull.exterior.coords)[:-1]))))
        else:  # a wall segment
            d = rng.uniform(-3, 3, 2)
            out.append(Polygon(((float(c[0] - d[0]), float(c[1] - d[1])), (float(c[0] + d[0]), float(c[1] + d[1])))))
    return out


def _shape(o):
    if isinstance(o, Circle):
        return None
    v = o.vertices
    return shapely.LineString(v) if len(v) == 2 else shapely.Polygon(v)


def test_occlusion_and_collision_match_shapely_on_random_layouts():
    rng = np.random.default_rng(2024)
    n_sets, B, N = 30, 120, 4
    checked_occluded = checked_clear = checked_hit = 0
    for s in range(n_sets):
        rr = float(rng.choice([0.0, 0.3, 0.7]))
        probe = EncloseCore(EnvConfig(n_robots=N, target="line", horizon=2), batch_size=1)
        probe.reset(seeds=0)
        centre = probe.target_state()[0, :2]
        obstacles = _random_obstacles(rng, centre, int(rng.integers(1, 9)))
        cfg = EnvConfig(n_robots=N, target="line", horizon=2, fov_half_angle=3.14, robot_safety_radius=rr,
                        target_safety_radius=0.2, obstacles=tuple(obstacles), occlusion=True, formation_radius=4.0)
        core = EncloseCore(cfg, batch_size=B)
        core.reset(seeds=s)
        poses = np.concatenate([centre + rng.uniform(-9, 9, (B, N, 2)), rng.uniform(-np.pi, np.pi, (B, N, 1))], -1)
        obs, info = core.set_poses(poses)
        tgt = core.target_state()[:, :2]  # (B, 2)
        p = core.robots[..., :2]  # (B, N, 2)
        pts = shapely.points(p.reshape(-1, 2))
        segs = shapely.linestrings(np.stack([p, np.broadcast_to(tgt[:, None], p.shape)], axis=2).reshape(-1, 2, 2))
        # collision: target, other robots, obstacles, each by shapely distances
        d_obs = np.full(B * N, np.inf)  # distance to the nearest obstacle minus its radius (0 inside)
        block = np.full(B * N, np.inf)  # distance of the line of sight to the nearest obstacle minus radius
        for o in obstacles:
            g = _shape(o)
            if g is None:
                c = shapely.Point(o.center)
                d_obs = np.minimum(d_obs, shapely.distance(pts, c) - o.radius)
                block = np.minimum(block, shapely.distance(segs, c) - o.radius)
            else:
                d_obs = np.minimum(d_obs, shapely.distance(pts, g))
                block = np.minimum(block, shapely.distance(segs, g))
        d_obs, block = d_obs.reshape(B, N), block.reshape(B, N)
        d_tgt = shapely.distance(pts, shapely.points(np.repeat(tgt, N, axis=0))).reshape(B, N)
        d_rob = np.full((B, N), np.inf)
        los_rob = np.full((B, N), np.inf)  # the line of sight's distance to the nearest other robot
        for j in range(N):
            pj = shapely.points(np.repeat(p[:, j], N, axis=0))
            dj = shapely.distance(pts, pj).reshape(B, N)
            lj = shapely.distance(segs, pj).reshape(B, N)
            dj[:, j], lj[:, j] = np.inf, np.inf
            d_rob, los_rob = np.minimum(d_rob, dj), np.minimum(los_rob, lj)
        inside = d_obs <= 0.0
        hit = inside | (d_obs < rr) | (d_tgt < rr + 0.2) | (d_rob < 2 * rr)
        ambiguous = (np.abs(d_obs - rr) < EPS) & ~inside
        if rr == 0.0:  # only the inside of an obstacle collides
            hit = inside | (d_tgt < 0.2)
            ambiguous = np.abs(d_obs) < EPS
        ok = ~ambiguous
        np.testing.assert_array_equal(info["collision"][ok], hit[ok])
        checked_hit += int(hit[ok].sum())
        occluded = (block <= 0.0) | ((los_rob < rr) if rr > 0 else False)
        amb = (np.abs(block) < EPS) | ((np.abs(los_rob - rr) < EPS) if rr > 0 else False)
        sel = info["in_fov"] & ~amb
        np.testing.assert_array_equal(info["target_visible"][sel], ~occluded[sel])
        np.testing.assert_array_equal(info["unseen_reason"][sel], np.where(occluded[sel], 2, 0))
        np.testing.assert_array_equal(info["unseen_reason"][~info["in_fov"]], 1)
        np.testing.assert_array_equal(obs[..., VIS] == 1.0, info["target_visible"])
        checked_occluded += int(occluded[sel].sum())
        checked_clear += int((~occluded[sel]).sum())
    # the layouts exercise both outcomes many times
    assert checked_occluded > 1000 and checked_clear > 1000 and checked_hit > 1000


def _one_robot_core(**kw):
    cfg = EnvConfig(n_robots=2, target="line", horizon=20, formation_radius=5.0, **kw)
    core = EncloseCore(cfg, batch_size=1)
    core.reset(seeds=0)
    return core


def test_obstacle_collision_flag_reward_and_termination():
    free = _one_robot_core()
    tgt = free.target_state()[0]
    blocker = Circle((float(free.robots[0, 0, 0]), float(free.robots[0, 0, 1])), 0.3)  # robot 1 starts inside
    core = _one_robot_core(obstacles=(blocker,), terminate_on_collision=True)
    a = np.zeros((1, 2, 2))
    _, r_free, term_free, _, info_free = free.step(a)
    _, r, term, _, info = core.step(a)
    assert not info_free["collision"].any() and info["collision"][0].tolist() == [True, False]
    assert r_free[0, 0] - r[0, 0] == pytest.approx(core.cfg.reward.collision)
    assert r[0, 1] == pytest.approx(r_free[0, 1])
    assert term[0] and not term_free[0]
    assert np.isfinite(tgt).all()


def test_occlusion_by_wall_reason_and_modes():
    base = _one_robot_core()
    p = base.robots[0, 0, :2]
    t = base.target_state()[0, :2]
    m = 0.5 * (p + t)
    n = np.array([-(t - p)[1], (t - p)[0]]) / np.linalg.norm(t - p)
    wall = Polygon((tuple(m - 2 * n), tuple(m + 2 * n)))  # across robot 1's line of sight only
    cam = _one_robot_core(obstacles=(wall,), occlusion=True)
    _, info = cam.set_poses(cam.robots.copy())
    assert info["in_fov"][0].all()
    assert info["target_visible"][0].tolist() == [False, True] and info["unseen_reason"][0].tolist() == [2, 0]
    off = _one_robot_core(obstacles=(wall,), occlusion=False)  # obstacles without occlusion: seen
    assert off.last_info["target_visible"][0].all()
    full = _one_robot_core(obstacles=(wall,), occlusion=True, sensing="full")
    assert full.last_info["target_visible"][0].all() and (full.last_info["unseen_reason"] == 0).all()
    noisy = _one_robot_core(obstacles=(wall,), occlusion=True, bearing_noise_std=0.01)  # the measured path
    assert noisy.last_info["target_visible"][0].tolist() == [False, True]
    ranged = _one_robot_core(obstacles=(wall,), occlusion=True, camera_range=1.0)  # out of range comes first
    assert ranged.last_info["unseen_reason"][0].tolist() == [3, 3]
    box = Polygon(((-100, -100), (100, -100), (100, 100), (-100, 100)))  # robots and target inside a solid
    buried = _one_robot_core(obstacles=(box,), occlusion=True)
    assert (buried.last_info["unseen_reason"] == 2).all() and buried.last_info["collision"].all()
    for _ in range(5):  # stepping keeps every output finite
        o, r, *_ = cam.step(np.zeros((1, 2, 2)))
        assert np.isfinite(o).all() and np.isfinite(r).all()


def test_config_obstacles_roundtrip_and_errors():
    cfg = scenario_config("pillars")
    again = EnvConfig.from_dict(cfg.to_dict())
    assert again == cfg and len(again.obstacles) == 8
    cw = Polygon(((0, 0), (0, 1), (1, 1), (1, 0)))  # clockwise in, counter-clockwise stored
    assert cw.vertices == ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0))
    d = EnvConfig(obstacles=[{"kind": "circle", "center": [1, 2], "radius": 0.5}]).obstacles[0]
    assert d == Circle((1.0, 2.0), 0.5)
    with pytest.raises(ValueError, match="not convex"):
        Polygon(((0, 0), (2, 0), (1, 0.2), (2, 2), (0, 2)))
    with pytest.raises(ValueError, match="radius"):
        Circle((0, 0), -1)
    with pytest.raises(ValueError, match="kind"):
        EnvConfig(obstacles=[{"kind": "star"}])
    with pytest.raises(ValueError, match="zero length"):
        Polygon(((1, 1), (1, 1)))
    with pytest.raises(ValueError, match="occlusion"):
        EnvConfig(occlusion="yes")


def test_scenario_registry():
    assert {"open", "pillars"} <= set(SCENARIOS)
    with pytest.raises(ValueError, match="scenario = 'nowhere' is not one of"):
        scenario_config("nowhere")
    cfg = scenario_config("pillars", horizon=30, n_robots=3)
    assert cfg.horizon == 30 and cfg.n_robots == 3 and cfg.occlusion
    core = EncloseCore(cfg, batch_size=2)
    obs, info = core.reset(seeds=1)
    for _ in range(29):
        obs, r, term, trunc, info = core.step(np.zeros((2, 3, 2)))
        assert np.isfinite(obs).all() and np.isfinite(r).all()
    assert set(np.unique(info["unseen_reason"])) <= {0, 1, 2, 3}


def _count(frame: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> int:
    return int(np.sum(np.all(np.abs(frame.astype(int) - np.array(rgb)) <= tol, axis=-1)))


def test_rendering_draws_obstacles_and_occluded_lines_of_sight():
    from enclose_env.viz.rendering import Renderer

    base = _one_robot_core()
    p, t = base.robots[0, 0, :2], base.target_state()[0, :2]
    m = 0.5 * (p + t)
    n = np.array([-(t - p)[1], (t - p)[0]]) / np.linalg.norm(t - p)
    block = Polygon(tuple(map(tuple, [m - 0.6 * n - 0.3 * (t - p) / 5, m + 0.6 * n - 0.3 * (t - p) / 5,
                                      m + 0.6 * n + 0.3 * (t - p) / 5, m - 0.6 * n + 0.3 * (t - p) / 5])))
    frames = {}
    corners = tuple(Circle((float(t[0] + sx * 6.5), float(t[1] + sy * 6.5)), 1.0) for sx in (-1, 1) for sy in (-1, 1))
    for name, kw in {"free": {}, "blocked": {"obstacles": (block, *corners), "occlusion": True}}.items():
        core = _one_robot_core(**kw)
        r = Renderer(core, inset=False, world_bounds=(t[0] - 8, t[0] + 8, t[1] - 8, t[1] + 8))
        r.reset()
        frames[name] = r.rgb_array()
        r.close()
    grey, red = (0xB9, 0xB9, 0xB9), (0xD6, 0x27, 0x28)
    assert _count(frames["blocked"], grey, 2) > 3000 + _count(frames["free"], grey, 2)  # 4 discs of ~4000 px
    assert _count(frames["blocked"], red, 30) > 30 + _count(frames["free"], red, 30)


