"""The batched core: batch equals single env, subset reset, episode end, degenerate targets."""

import numpy as np
import pytest

from enclose_env import EncloseCore, EnvConfig
from enclose_env.core import OBS_CLIP, OBS_DIM


def rollout(core, seeds, steps, action_seed=7):
    rng = np.random.default_rng(action_seed)
    out = []
    obs, info = core.reset(seeds=seeds)
    out.append((obs.copy(), None, info))
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, (core.B, core.N, 2))  # some outside [-1, 1]: clipped
        obs, r, term, trunc, info = core.step(a)
        out.append((obs.copy(), r.copy(), info))
    return out


@pytest.mark.parametrize("extra", [{}, {"bearing_noise_std": 0.01, "range_noise_std": 0.05, "latency_steps": 2}])
def test_batched_equals_single_for_same_seed(extra):
    cfg = EnvConfig(target="random", horizon=60, init_position_noise=0.3, init_heading_noise=0.1, **extra)
    seeds = [11, 42, 7]
    batch = EncloseCore(cfg, 3)
    # env b in the batch gets actions row b: build identical per-env action streams
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (40, 3, cfg.n_robots, 2))
    ob, _ = batch.reset(seeds=seeds)
    traj_b = [ob]
    for a in acts:
        ob, r, *_ = batch.step(a)
        traj_b.append(ob)
    traj_b = np.stack(traj_b)
    for b, s in enumerate(seeds):
        single = EncloseCore(cfg, 1)
        o, _ = single.reset(seeds=[s])
        traj = [o]
        for a in acts:
            o, *_ = single.step(a[b : b + 1])
            traj.append(o)
        np.testing.assert_array_equal(np.stack(traj)[:, 0], traj_b[:, b])


def test_int_seed_gives_env_b_seed_plus_b():
    cfg = EnvConfig(target="random", horizon=10, init_position_noise=0.2)
    a = EncloseCore(cfg, 3)
    oa, _ = a.reset(seeds=100)
    b = EncloseCore(cfg, 1)
    ob, _ = b.reset(seeds=[102])
    np.testing.assert_array_equal(oa[2], ob[0])


def test_subset_reset_leaves_other_envs_untouched():
    cfg = EnvConfig(horizon=20, init_position_noise=0.1)
    core = EncloseCore(cfg, 4)
    core.reset(seeds=0)
    for _ in range(5):
        core.step(np.zeros((4, cfg.n_robots, 2)))
    before = core.robots.copy()
    mask = np.array([False, True, False, True])
    core.reset(seeds=[None, 5, None, 9], env_mask=mask)
    np.testing.assert_array_equal(core.robots[~mask], before[~mask])
    assert list(core.step_count) == [5, 0, 5, 0]


def test_truncation_at_horizon_and_step_after_end_raises():
    cfg = EnvConfig(horizon=3)
    core = EncloseCore(cfg, 2)
    core.reset(seeds=0)
    for k in range(3):
        _, _, term, trunc, _ = core.step(np.zeros((2, cfg.n_robots, 2)))
    assert trunc.all() and not term.any()
    with pytest.raises(RuntimeError, match="must be reset"):
        core.step(np.zeros((2, cfg.n_robots, 2)))


def test_collision_terminates_when_enabled():
    cfg = EnvConfig(horizon=50, robot_safety_radius=0.5, target_safety_radius=4.8, terminate_on_collision=True)
    core = EncloseCore(cfg, 1)
    core.reset(seeds=0)
    # robots drive at the target-ish (forward then the circle shrinks relative to target): just hold still
    ended = False
    for _ in range(50):
        _, r, term, trunc, info = core.step(np.zeros((1, cfg.n_robots, 2)))
        if term[0]:
            ended = True
            assert info["collision"].any() and not trunc[0]
            assert np.all(r[info["collision"]] <= -cfg.reward.collision)
            break
    assert ended


@pytest.mark.parametrize("v, w", [(0.0, 0.0), (0.0, 0.3)])
def test_target_at_rest_or_turning_on_the_spot_gives_finite_outputs(tmp_path, v, w):
    p = tmp_path / "t.csv"
    p.write_text("t,v,omega\n" + "".join(f"{k * 0.1:.1f},{v},{w}\n" for k in range(101)))
    cfg = EnvConfig(target="csv", target_csv=str(p), horizon=100, init_position_noise=0.2)
    core = EncloseCore(cfg, 2)
    for obs, r, info in rollout(core, 3, 100):
        assert obs.shape == (2, cfg.n_robots, OBS_DIM) and obs.dtype == np.float32
        assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= OBS_CLIP)
        if r is not None:
            assert np.all(np.isfinite(r))
        for key, val in info.items():
            assert np.all(np.isfinite(np.asarray(val, dtype=float))), key


def test_clipped_actions_equal_explicitly_clipped():
    cfg = EnvConfig(horizon=5)
    a, b = EncloseCore(cfg, 1), EncloseCore(cfg, 1)
    a.reset(seeds=0)
    b.reset(seeds=0)
    act = np.array([[[3.0, -2.0]] * cfg.n_robots])
    oa, ra, *_ = a.step(act)
    ob, rb, *_ = b.step(np.clip(act, -1, 1))
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)


def test_start_on_slots_headings_along_reference():
    core = EncloseCore(EnvConfig(), 1)
    _, info = core.reset(seeds=0)
    assert np.max(info["slot_distance"]) < 1e-9
    assert np.max(np.abs(info["scale_error"])) < 1e-9


def numpy_reference(core, prev, acts):
    """A plain numpy transcription of the step, observation and reward formulas, written apart
    from the compiled kernel: the kernel must agree with it to rounding."""
    from enclose_env.dynamics import unicycle_step
    from enclose_env.geometry import wrap_angle

    cfg = core.cfg
    n = cfg.n_robots
    per = {k: np.broadcast_to(np.asarray(getattr(cfg, k), dtype=float), (n,))
           for k in ("fov_half_angle", "max_speed", "max_turn_rate", "camera_offset")}  # per robot
    a = np.clip(acts, -1, 1)
    v, w = a[..., 0] * per["max_speed"], a[..., 1] * per["max_turn_rate"]
    x, y, phi = unicycle_step(prev[..., 0], prev[..., 1], prev[..., 2], v, w, cfg.dt)
    phi = wrap_angle(phi)
    tgt = core.target_state()
    dx, dy = tgt[:, None, 0] - x, tgt[:, None, 1] - y
    d = np.hypot(dx, dy)
    camera = core.theta0 + np.pi + per["camera_offset"]  # the paper's mounting, turned by the offset
    beta = wrap_angle(np.arctan2(dy, dx) - phi - camera)
    usable = per["fov_half_angle"] - np.arcsin(np.minimum(cfg.target_radius / d, 1.0))
    margin = usable - np.abs(beta)
    theta = wrap_angle(np.arctan2(-dy, -dx) - tgt[:, None, 2])
    slot = tgt[:, None, :2] + core.radii[:, None] * np.stack(
        [np.cos(tgt[:, None, 2] + core.theta0), np.sin(tgt[:, None, 2] + core.theta0)], -1
    )
    sd = slot - np.stack([x, y], -1)
    sdist = np.hypot(sd[..., 0], sd[..., 1])
    c, s = np.cos(phi), np.sin(phi)
    obs = np.stack(
        [
            beta / np.pi, margin / per["fov_half_angle"], d / 20, (c * dx + s * dy) / 20, (c * dy - s * dx) / 20,
            np.cos(tgt[:, None, 2] - phi), np.sin(tgt[:, None, 2] - phi),
            *(tgt[:, None, 3 + k] / per[sc] for k, sc in enumerate(["max_speed", "max_turn_rate"] * 2)),
            a[..., 0], a[..., 1], (c * sd[..., 0] + s * sd[..., 1]) / 20, (c * sd[..., 1] - s * sd[..., 0]) / 20,
            np.broadcast_to(np.cos(core.theta0), d.shape), np.broadcast_to(np.sin(core.theta0), d.shape),
            np.broadcast_to(core.radii / 20, d.shape), np.broadcast_to(core.step_count[:, None] / cfg.horizon, d.shape),
        ],
        axis=-1,
    ).clip(-10, 10)
    rw = cfg.reward
    excess = np.maximum(-margin, 0) / usable
    # collisions (Section IV-F) by brute force over every pair
    col = d < cfg.robot_safety_radius + cfg.target_safety_radius
    for i in range(core.N):
        for j in range(core.N):
            if i != j:
                col[:, i] |= np.hypot(x[:, i] - x[:, j], y[:, i] - y[:, j]) < 2 * cfg.robot_safety_radius
    reward = (
        -rw.fov * (margin < 0) - rw.fov_excess * np.minimum(excess, 10)
        - rw.formation * np.minimum(sdist / core.radii, 10) - rw.control * (a**2).sum(-1) - rw.collision * col
    )
    info = dict(bearing=beta, fov_margin=margin, d=d, theta=theta, slot_distance=sdist, collision=col)
    return np.stack([x, y, phi], -1), obs, reward, info


def own_fields(core):
    """The four per-robot constant columns after target_shared: beta_i / pi, delta_i / pi,
    max_speed_i / observation_scale, max_turn_rate_i / pi; (B, N, 4)."""
    cfg = core.cfg
    own = np.stack([np.broadcast_to(np.asarray(getattr(cfg, k), dtype=float), (cfg.n_robots,)) / s
                    for k, s in (("fov_half_angle", np.pi), ("camera_offset", np.pi),
                                 ("max_speed", cfg.observation_scale), ("max_turn_rate", np.pi))], axis=-1)
    return np.broadcast_to(own, (core.B, cfg.n_robots, 4))


class CameraReference:
    """The camera model written apart from the kernel: what each robot holds (numpy, per step)."""

    def __init__(self, core):
        self.core = core
        self.held = np.zeros((core.B, core.N, 7))
        self.seen = np.full((core.B, core.N), -1)
        self.shared = np.zeros((core.B, core.N))

    def apply(self, true_obs, visible):
        """true_obs (B, N, 19) as if every camera saw the target -> the camera-sensing obs (B, N, 26)."""
        cfg, k = self.core.cfg, self.core.step_count
        share = cfg.communication == "share"
        out = np.concatenate([true_obs, np.zeros(true_obs.shape[:2] + (3,)), own_fields(self.core)], axis=-1)
        for b in range(self.core.B):
            team = visible[b].any() and share
            for i in range(self.core.N):
                if visible[b, i] or team:  # noiseless: the team's fused position is the true one
                    self.held[b, i] = true_obs[b, i, :7]
                    self.seen[b, i], self.shared[b, i] = k[b], float(not visible[b, i])
                elif self.seen[b, i] >= 0:
                    out[b, i, :7] = self.held[b, i]
                else:
                    out[b, i, :7] = [0, 0, 0, 0, 0, 1, 0]
                out[b, i, 19] = float(visible[b, i])
                out[b, i, 20] = 10.0 if self.seen[b, i] < 0 else min((k[b] - self.seen[b, i]) * cfg.dt / 10.0, 10.0)
                out[b, i, 21] = 0.0 if self.seen[b, i] < 0 else self.shared[b, i]
        return out


@pytest.mark.parametrize(
    "radius, sensing",
    [(0.0, {"sensing": "full"}), (0.8, {"sensing": "full", "robot_safety_radius": 2.0, "target_safety_radius": 3.0}),
     (0.0, {}), (0.8, {"communication": "share"}), (0.0, {"camera_range": 4.9, "communication": "share"}),
     # a heterogeneous team: per-robot cameras (one mounted off-axis) and speed limits
     (0.3, {"fov_half_angle": (0.35, 0.5, 0.8, 0.5, 0.5), "camera_offset": (0.0, 0.0, 0.0, 0.3, -0.2),
            "max_speed": (1.0, 1.5, 2.0, 1.5, 0.8), "max_turn_rate": (0.5, 1.0, 1.5, 1.0, 2.0)}),
     (0.0, {"sensing": "full", "fov_half_angle": (0.3, 0.5, 0.7, 0.5, 0.9), "max_speed": (1.0, 1.5, 2.0, 1.5, 0.8)})],
)
def test_compiled_step_matches_numpy_transcription(radius, sensing):
    cfg = EnvConfig(target="random", horizon=40, init_position_noise=1.0, init_heading_noise=0.5, target_radius=radius,
                    **sensing)
    core = EncloseCore(cfg, 6)
    obs, _ = core.reset(seeds=3)
    cam = CameraReference(core)
    _, obs0, _, info0 = numpy_reference(core, core.robots, np.zeros((6, cfg.n_robots, 2)))  # a zero step stays put
    vis0 = (info0["fov_margin"] >= 0) & (info0["d"] <= (cfg.camera_range or np.inf))
    if cfg.sensing == "camera":
        np.testing.assert_allclose(obs, cam.apply(obs0, vis0), atol=2e-6)
    rng = np.random.default_rng(1)
    n_hidden = n_shared = n_col = 0
    for _ in range(40):
        prev = core.robots.copy()
        acts = rng.uniform(-1.3, 1.3, (6, cfg.n_robots, 2))
        obs, r, _, _, info = core.step(acts)
        pose, obs_ref, r_ref, info_ref = numpy_reference(core, prev, acts)
        visible = info_ref["fov_margin"] >= 0
        if cfg.camera_range is not None:
            visible &= info_ref["d"] <= cfg.camera_range
        if cfg.sensing == "camera":
            obs_ref = cam.apply(obs_ref, visible)
            n_hidden += int((~visible).sum())
            n_shared += int((obs_ref[..., 21] > 0).sum())
        else:
            visible[:] = True
            obs_ref = np.concatenate([obs_ref, np.broadcast_to([1.0, 0.0, 0.0], obs_ref.shape[:2] + (3,)),
                                      own_fields(core)], axis=-1)
        np.testing.assert_allclose(core.robots, pose, atol=1e-12)
        np.testing.assert_allclose(obs, obs_ref, atol=2e-6)  # float32 observations
        np.testing.assert_array_equal(info["target_visible"], visible)
        np.testing.assert_allclose(r, r_ref, atol=1e-10)
        n_col += int(info_ref["collision"].sum())
        np.testing.assert_array_equal(info.pop("collision"), info_ref.pop("collision"))
        for k, ref in info_ref.items():
            diff = info[k] - ref
            if k in ("bearing", "theta"):
                diff = (diff + np.pi) % (2 * np.pi) - np.pi
            assert np.max(np.abs(diff)) < 1e-10, k
    if cfg.sensing == "camera":
        assert n_hidden > 50  # the test exercises the hold (and, with share, the team's measurement)
        assert n_shared > 20 or cfg.communication == "none"
    if cfg.robot_safety_radius > 1:
        assert n_col > 20  # the collision term is exercised


def test_set_poses_places_masked_envs_and_validates():
    cfg = EnvConfig(horizon=10)
    core = EncloseCore(cfg, 2)
    core.reset(seeds=0)
    poses = core.robots.copy()
    poses[1, :, :2] += 1.0
    poses[1, :, 2] += 2 * np.pi  # wrapped back
    before0 = core.robots[0].copy()
    obs, info = core.set_poses(poses, env_mask=[False, True])
    np.testing.assert_array_equal(core.robots[0], before0)
    np.testing.assert_allclose(core.robots[1, :, :2], poses[1, :, :2])
    np.testing.assert_allclose(np.cos(core.robots[1, :, 2]), np.cos(poses[1, :, 2]), atol=1e-12)
    assert np.all(info["slot_distance"][1] > 1.0) and np.all(info["slot_distance"][0] < 1e-9)
    with pytest.raises(ValueError, match=r"poses must have shape \(2, 5, 3\)"):
        core.set_poses(poses[:1])
    poses[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        core.set_poses(poses)


def test_refused_step_leaves_the_state_as_it_was():
    core = EncloseCore(EnvConfig(horizon=5), 3)
    core.reset(seeds=0)
    core.step(np.zeros((3, 5, 2)))
    before = (core.robots.copy(), core.step_count.copy(), core.last_action.copy())
    bad = np.full((3, 5, 2), 0.5)
    bad[2, 4, 1] = np.inf  # the last robot of the last env: every earlier one would be stepped first
    with pytest.raises(ValueError, match="NaN or inf"):
        core.step(bad)
    for a, b in zip(before, (core.robots, core.step_count, core.last_action)):
        np.testing.assert_array_equal(a, b)
    obs, *_ = core.step(np.zeros((3, 5, 2)))  # and the env goes on
    assert list(core.step_count) == [2, 2, 2]
