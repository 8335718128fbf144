"""The FOV safety filter (enclose_env.safety): its QP against an independent solver, its barrier's rate
against the simulation, the guarantee on random actions (checked from the poses), the identity where
the constraint is inactive, batched = single, and the wrappers on the faces."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from enclose_env._layout import O_TARGET_VISIBLE
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.envs.gym_env import EncloseGymEnv
from enclose_env.envs.parallel_env import EncloseParallelEnv
from enclose_env.envs.safety_wrappers import SafetyFilterGymEnv, SafetyFilterParallelEnv, SafetyFilterVecEnv
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.geometry import camera_angles, wrap_angle
from enclose_env.rollout import rollout
from enclose_env.safety import FovSafetyFilter, SafetyFilteredPolicy, project_box_polygon
from enclose_env.sensing import usable_half_angle


def test_the_closed_form_qp_equals_an_independent_solver():
    rng = np.random.default_rng(3)
    n = 300
    a = rng.uniform(-1, 1, (n, 2))
    g = rng.normal(0, 2, (n, 2))
    g[:20, 0] = 0.0  # one coordinate without influence
    c = rng.normal(0, 2, n)
    x, active, infeasible = project_box_polygon(a, g[:, None], c[:, None])
    for k in range(n):
        inside = g[k] @ a[k] + c[k] >= 0
        assert active[k] == (not inside)
        if inside:
            assert np.array_equal(x[k], a[k])
            continue
        best = np.abs(g[k]).sum() + c[k]  # max of g.x + c over the box
        if best < 0:
            assert infeasible[k]
            assert np.array_equal(x[k], a[k])  # an empty set: the proposal goes through
            continue
        assert not infeasible[k]
        res = minimize(lambda z, k=k: np.sum((z - a[k]) ** 2), a[k], jac=lambda z, k=k: 2 * (z - a[k]),
                       bounds=[(-1, 1), (-1, 1)], method="SLSQP", options={"ftol": 1e-12, "maxiter": 200},
                       constraints=[{"type": "ineq", "fun": lambda z, k=k: g[k] @ z + c[k], "jac": lambda z, k=k: g[k]}])
        assert res.success
        assert g[k] @ x[k] + c[k] >= -1e-9
        assert np.all(np.abs(x[k]) <= 1 + 1e-12)
        assert np.sum((x[k] - a[k]) ** 2) <= np.sum((res.x - a[k]) ** 2) + 1e-7


def _true_barrier(core: EncloseCore, margin: float) -> np.ndarray:
    """h from the poses (B, N): usable half-angle minus |bearing| minus margin, computed here."""
    tgt = core.target_state()
    dx = tgt[:, None, 0] - core.robots[..., 0]
    dy = tgt[:, None, 1] - core.robots[..., 1]
    cam = camera_angles(core.theta0, core.cfg.camera_offsets)
    beta = wrap_angle(np.arctan2(dy, dx) - core.robots[..., 2] - cam)
    r = np.hypot(dx, dy)
    return usable_half_angle(core.fov_half_angles, core.cfg.target_radius, r) - np.abs(beta) - margin


@pytest.mark.parametrize("target_radius", [0.0, 1.0])
def test_the_barrier_rate_is_what_the_simulation_does(target_radius):
    """g . a + b against the finite difference of h over a tiny control period of the simulation."""
    dt = 1e-4
    cfg = EnvConfig(target="figure-eight", dt=dt, horizon=5, target_radius=target_radius, camera_offset=0.2,
                    init_position_noise=0.5, init_heading_noise=0.1)
    core = EncloseCore(cfg, 16)
    obs, _ = core.reset(seeds=4)
    f = FovSafetyFilter(cfg, rate=1.0, margin=0.0)
    G, C, h = f.constraint(obs.astype(np.float64))
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (16, cfg.n_robots, 2))
    seen = obs[..., O_TARGET_VISIBLE] > 0.5  # an unseen target's observation holds no measurement
    assert seen.sum() > 20
    h0 = _true_barrier(core, 0.0)
    np.testing.assert_allclose(h[seen], h0[seen], atol=2e-6)  # the observation's float32 rounding
    core.step(a)
    rate = (_true_barrier(core, 0.0) - h0) / dt
    beta = obs[..., 0] * np.pi  # the side of the FOV the target is on picks the constraint
    side = np.where(beta >= 0.0, 0, 1)
    pred_all = np.einsum("bnjk,bnk->bnj", G, a) + C
    predicted = np.take_along_axis(pred_all, side[..., None], axis=-1)[..., 0] - 1.0 * h
    np.testing.assert_allclose(predicted[seen], rate[seen], atol=5e-3 + 2e-3 * np.abs(rate).max())
    r_now = np.hypot(*(core.target_state()[:, None, :2] - core.robots[..., :2]).transpose(2, 0, 1))
    r_rate = (r_now - obs[..., 2] * cfg.observation_scale) / dt  # the range barrier's rate
    h_r = obs[..., 2] * cfg.observation_scale - f.min_range(np.abs(obs[..., 7]) * cfg.max_speed)
    np.testing.assert_allclose((pred_all[..., 2] - h_r)[seen], r_rate[seen], atol=2e-2)


TARGETS = ["paper-ellipse", "figure-eight", "circle", "random", "line"]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(target=st.sampled_from(TARGETS), seed=st.integers(0, 10_000), radius=st.sampled_from([0.0, 0.5, 1.0]),
       fov_deg=st.floats(15.0, 60.0), offset_deg=st.floats(-10.0, 10.0), latency=st.sampled_from([0, 3, 5]))
def test_random_actions_through_the_filter_never_lose_a_target_in_view(target, seed, radius, fov_deg, offset_deg, latency):
    """Per step: a robot that sees its target (in its measurement, delayed by ``latency`` steps: the
    filter predicts the present from it), in a state within the filter's feasibility condition, still
    has it in its usable FOV after the step, whatever the proposed action (checked from the poses)."""
    fov = math.radians(fov_deg)
    offset = math.radians(offset_deg) if abs(offset_deg) < fov_deg / 2 else 0.0
    cfg = EnvConfig(target=target, horizon=150, target_radius=radius, fov_half_angle=fov, camera_offset=offset,
                    latency_steps=latency)
    core = EncloseCore(cfg, 8)
    f = FovSafetyFilter(cfg)
    rng = np.random.default_rng(seed)
    obs, _ = core.reset(seeds=seed)
    checked = 0
    for _ in range(cfg.horizon):
        h_before = _true_barrier(core, 0.0)
        tgt = core.target_state()
        r = np.hypot(tgt[:, None, 0] - core.robots[..., 0], tgt[:, None, 1] - core.robots[..., 1])
        feasible = (np.abs(tgt[:, 3:4]) <= 0.9 * f.feasible_speed(r)) & (r >= f.min_range(np.abs(tgt[:, 3:4]).max()))
        watched = (h_before >= 0.0) & feasible & (obs[..., O_TARGET_VISIBLE] > 0.5)
        res = f.filter(obs, rng.uniform(-1.5, 1.5, (8, cfg.n_robots, 2)))
        assert not np.any(res.infeasible & watched)
        obs, *_ = core.step(res.actions)
        lost = watched & (_true_barrier(core, 0.0) < 0.0)
        assert not lost.any(), f"robots {np.argwhere(lost).tolist()} lost the target"
        checked += int(watched.sum())
    assert checked > 0


def test_the_filter_is_the_identity_where_the_constraint_is_inactive():
    cfg = EnvConfig(target="paper-ellipse", horizon=50)
    core = EncloseCore(cfg, 4)
    obs, _ = core.reset(seeds=0)
    f = FovSafetyFilter(cfg)
    a = np.zeros((4, cfg.n_robots, 2))  # standing still with the target at the camera's centre
    res = f.filter(obs, a)
    assert not res.active.any() and np.array_equal(res.actions, a)
    rng = np.random.default_rng(1)
    for _ in range(30):
        prop = rng.uniform(-1, 1, a.shape)
        res = f.filter(obs, prop)
        G, C, _ = f.constraint(obs)
        inside = np.all(np.einsum("bnjk,bnk->bnj", G, prop) + C >= 0, axis=-1)
        assert np.array_equal(res.active, ~inside)
        assert np.array_equal(res.actions[inside], prop[inside])
        obs, *_ = core.step(res.actions)


def test_batched_equals_single():
    cfg = EnvConfig(target="random", horizon=40, init_position_noise=0.3)
    core = EncloseCore(cfg, 6)
    obs, _ = core.reset(seeds=11)
    f = FovSafetyFilter(cfg)
    rng = np.random.default_rng(2)
    for _ in range(20):
        prop = rng.uniform(-1, 1, (6, cfg.n_robots, 2))
        batched = f.filter(obs, prop)
        flat = f.filter(obs.reshape(6 * cfg.n_robots, -1), prop.reshape(-1, 2))
        np.testing.assert_array_equal(flat.actions.reshape(prop.shape), batched.actions)
        for b in range(6):
            one = f.filter(obs[b], prop[b])
            np.testing.assert_array_equal(one.actions, batched.actions[b])
            np.testing.assert_array_equal(one.active, batched.active[b])
        obs, *_ = core.step(batched.actions)


def test_bad_settings_and_inputs_are_refused_with_the_range():
    cfg = EnvConfig()
    with pytest.raises(ValueError, match=r"rate = 0.0 is outside the allowed range"):
        FovSafetyFilter(cfg, rate=0.0)
    with pytest.raises(ValueError, match=r"rate = 20.0 .*rate \* dt must stay below 1"):
        FovSafetyFilter(cfg, rate=20.0)
    with pytest.raises(ValueError, match=r"margin = 1.0 is outside the allowed range \[0, 0.5236\)"):
        FovSafetyFilter(cfg, margin=1.0)
    f = FovSafetyFilter(cfg)
    with pytest.raises(ValueError, match="multiple of n_robots = 5"):
        f.filter(np.zeros((3, 26), np.float32), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        f.filter(np.zeros((5, 26), np.float32), np.full((5, 2), np.nan))


def test_a_filtered_policy_in_the_rollout_records_the_flags():
    class Spinner:  # turns as fast as it can: the filter must hold it back
        def predict(self, observation, deterministic=True):
            a = np.zeros((len(observation), 2))
            a[:, 1] = 1.0
            return a, None

    cfg = EnvConfig(target="circle", horizon=100)
    bare = rollout(EncloseCore(cfg, 2), Spinner(), seeds=0)
    safe = rollout(EncloseCore(cfg, 2), SafetyFilteredPolicy(Spinner(), FovSafetyFilter(cfg)), seeds=0)
    assert "filter_active" not in bare.arrays
    assert safe["filter_active"].shape == (100, 2, cfg.n_robots)
    assert safe["filter_active"].any()
    s_bare, s_safe = bare.summarize()[0], safe.summarize()[0]
    assert s_bare["time_in_fov_mean"] < 50.0
    assert s_safe["time_in_fov_mean"] == 100.0
    assert 0.0 < s_safe["filter_active_percent"] <= 100.0
    assert s_safe["filter_infeasible_steps"] == 0


def test_the_vec_env_wrapper_filters_what_the_robots_execute():
    venv = SafetyFilterVecEnv(EncloseVecEnv(EnvConfig(target="figure-eight", horizon=30), n_envs=3))
    venv.seed(0)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    seen_flag = False
    for _ in range(40):  # past the horizon: the auto-reset keeps the wrapper's observations current
        prop = rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
        expected = venv.safety_filter.filter(obs, prop)
        obs, rew, dones, infos = venv.step(prop)
        np.testing.assert_array_equal(venv.last_filter.actions, expected.actions)
        if not dones.any():  # a reset clears last_action
            np.testing.assert_allclose(venv.core.last_action.reshape(-1, 2), np.clip(expected.actions, -1, 1))
        for k, inf in enumerate(infos):
            assert inf.get("filter_active", False) == bool(expected.active[k])
            seen_flag |= bool(inf.get("filter_active", False))
        assert venv.last_info["filter_active"].shape == (3, 5)
    assert seen_flag
    with pytest.raises(TypeError, match="wraps an EncloseVecEnv directly"):
        from stable_baselines3.common.vec_env import VecNormalize

        SafetyFilterVecEnv(VecNormalize(EncloseVecEnv(n_envs=1)))


def test_the_parallel_and_gym_wrappers_carry_the_flags():
    env = SafetyFilterParallelEnv(EncloseParallelEnv(target="circle", horizon=20))
    obs, infos = env.reset(seed=1)
    assert all(infos[a]["filter_active"] is False for a in env.possible_agents)
    turn = {a: np.array([0.0, 1.0], np.float32) for a in env.agents}
    obs, rew, term, trunc, infos = env.step(turn)
    assert any(infos[a]["filter_active"] for a in env.agents)
    assert env.last_filter.actions[:, 1].min() < 1.0  # held back
    genv = SafetyFilterGymEnv(EncloseGymEnv(target="circle", horizon=20))
    o, info = genv.reset(seed=1)
    o, r, te, tr, info = genv.step(np.tile([0.0, 1.0], 5).astype(np.float32))
    assert info["filter_active"].shape == (5,) and info["filter_active"].any()


def test_the_polygon_projection_equals_an_independent_solver_with_three_constraints():
    rng = np.random.default_rng(5)
    n = 200
    a = rng.uniform(-1, 1, (n, 2))
    G = rng.normal(0, 1, (n, 3, 2))
    C = rng.normal(0.3, 1, (n, 3))
    x, active, infeasible = project_box_polygon(a, G, C)
    solved = 0
    for k in range(n):
        cons = [{"type": "ineq", "fun": lambda z, k=k, j=j: G[k, j] @ z + C[k, j], "jac": lambda z, k=k, j=j: G[k, j]}
                for j in range(3)]
        res = minimize(lambda z, k=k: np.sum((z - a[k]) ** 2), np.zeros(2), jac=lambda z, k=k: 2 * (z - a[k]),
                       bounds=[(-1, 1), (-1, 1)], method="SLSQP", constraints=cons, options={"ftol": 1e-12, "maxiter": 300})
        feasible_there = res.success and np.all(G[k] @ res.x + C[k] >= -1e-7)
        if not active[k]:
            assert np.array_equal(x[k], a[k]) and np.all(G[k] @ a[k] + C[k] >= 0)
        elif infeasible[k]:
            assert not feasible_there  # SLSQP finds no feasible point either
        else:
            assert np.all(G[k] @ x[k] + C[k] >= -1e-7) and np.all(np.abs(x[k]) <= 1)
            if feasible_there:
                assert np.sum((x[k] - a[k]) ** 2) <= np.sum((res.x - a[k]) ** 2) + 1e-7
                solved += 1
    assert solved > 20 and infeasible.any()


@pytest.mark.parametrize("target", ["circle", "random"])
def test_through_latency_the_filter_sees_the_present_geometry(target):
    """With a measurement delay the barrier the filter computes (from the delayed measurement, its own
    executed actions and the target's measured rates) equals the barrier from the true poses now."""
    cfg = EnvConfig(target=target, horizon=60, latency_steps=5)
    core = EncloseCore(cfg, 16)
    f = FovSafetyFilter(cfg)
    rng = np.random.default_rng(0)
    obs, _ = core.reset(seeds=2)
    worst = 0.0
    for k in range(40):
        _, _, h = f.constraint(obs)
        seen = obs[..., O_TARGET_VISIBLE] > 0.5
        err = np.abs(h - _true_barrier(core, f.effective_margin))[seen]
        worst = max(worst, float(err.max(initial=0.0)))
        obs, *_ = core.step(f.filter(obs, rng.uniform(-1, 1, (16, cfg.n_robots, 2))).actions)
    assert worst < (1e-5 if target == "circle" else 2e-3), worst


def test_the_noise_margin_is_the_sensor_noise_times_sigmas():
    cfg = EnvConfig(bearing_noise_std=math.radians(2.0))
    f = FovSafetyFilter(cfg, margin=math.radians(1.0), noise_sigmas=2.0)
    assert f.effective_margin == pytest.approx(math.radians(5.0))
    assert FovSafetyFilter(EnvConfig()).effective_margin == pytest.approx(math.radians(1.0))
    with pytest.raises(ValueError, match=r"noise_sigmas = -1 is outside the allowed range \[0, 10\]"):
        FovSafetyFilter(cfg, noise_sigmas=-1)
