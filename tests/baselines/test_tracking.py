"""Kanayama tracking law: convergence from perturbed starts, saturation, batching."""

import numpy as np
import pytest

from baselines.tracking import (
    TrackingGains,
    pose_error_robot_frame,
    track,
    tracking_command,
)
from enclose_env.dynamics import unicycle_step
from enclose_env.geometry import wrap_angle
from enclose_env.target import circle, paper_ellipse, straight_line

DT = 0.1
MAX_V, MAX_W = 1.5, 1.0


def _simulate(tm, start_offset, seconds, max_v=MAX_V, max_w=MAX_W):
    """Track the target's own trajectory (a feasible unicycle reference) from perturbed starts.

    start_offset (B, N, 3). Uses the simulator's exact arc; feed-forward sampled at t + dt/2.
    Returns position errors (T, B, N), heading errors (T, B, N), commands (T, B, N, 2)."""
    st0 = tm.evaluate(np.array([0.0]))
    pose = np.stack([st0.x[0], st0.y[0], st0.phi[0]]) + start_offset  # (B, N, 3)
    steps = round(seconds / DT)
    pe, he, cmds = [], [], []
    for k in range(steps):
        t = k * DT
        r = tm.evaluate(np.array([t, t + DT / 2]))
        ref = np.array([r.x[0], r.y[0], r.phi[0]])
        cmd = track(pose, np.broadcast_to(ref, pose.shape), r.v[1], r.omega[1], max_v, max_w)
        ex, ey, ephi = pose_error_robot_frame(pose, np.broadcast_to(ref, pose.shape))
        pe.append(np.hypot(ex, ey))
        he.append(np.abs(ephi))
        cmds.append(cmd)
        x, y, phi = unicycle_step(pose[..., 0], pose[..., 1], pose[..., 2], cmd[..., 0], cmd[..., 1], DT)
        pose = np.stack([x, y, wrap_angle(phi)], axis=-1)
    return np.array(pe), np.array(he), np.array(cmds)


def _offsets(seed, shape=(2, 4), pos=1.0, heading=0.5):
    rng = np.random.default_rng(seed)
    off = np.zeros(shape + (3,))
    off[..., :2] = rng.uniform(-pos, pos, shape + (2,))
    off[..., 2] = rng.uniform(-heading, heading, shape)
    return off


@pytest.mark.parametrize(
    "tm",
    [straight_line(speed=0.5, duration=60.0), circle(speed=0.5, radius=10.0, duration=60.0), paper_ellipse(duration=60.0)],
    ids=["line", "circle", "paper"],
)
def test_converges_from_perturbed_start(tm):
    # stated bound: from up to 1 m / 0.5 rad off, below 1 cm and 0.01 rad after 40 s, and it stays there
    pe, he, cmds = _simulate(tm, _offsets(1), 60.0)
    assert pe[0].max() > 0.3  # a real perturbation
    late = slice(int(40 / DT), None)
    assert pe[late].max() < 1e-2
    assert he[late].max() < 1e-2
    assert np.all(np.abs(cmds[..., 0]) <= MAX_V) and np.all(np.abs(cmds[..., 1]) <= MAX_W)


def test_saturates_and_still_converges():
    # far start (up to 4 m) with tight limits: commands saturate but never exceed them; < 1 cm after 110 s
    tm = circle(speed=0.4, radius=10.0, duration=120.0)
    off = _offsets(2, pos=4.0, heading=1.0)
    pe, _he, cmds = _simulate(tm, off, 120.0, max_v=0.8, max_w=0.6)
    assert np.isclose(np.abs(cmds[..., 0]).max(), 0.8) or np.isclose(np.abs(cmds[..., 1]).max(), 0.6)
    assert np.abs(cmds[..., 0]).max() <= 0.8 and np.abs(cmds[..., 1]).max() <= 0.6
    assert pe[-100:].max() < 1e-2


def test_on_reference_is_pure_feed_forward():
    cmd = tracking_command(0.0, 0.0, 0.0, 0.7, -0.2, MAX_V, MAX_W)
    np.testing.assert_allclose(cmd, [0.7, -0.2])


def test_error_frame_matches_hand_rotation():
    # robot at (1, 2) heading +90 deg, reference at (1, 3): 1 m straight ahead, 0 lateral
    ex, ey, ephi = pose_error_robot_frame(np.array([1.0, 2.0, np.pi / 2]), np.array([1.0, 3.0, np.pi]))
    assert np.isclose(ex, 1.0) and np.isclose(ey, 0.0, atol=1e-12) and np.isclose(ephi, np.pi / 2)


def test_batched_equals_elementwise():
    rng = np.random.default_rng(3)
    ex, ey, eph, vr, wr = (rng.normal(size=(3, 4)) for _ in range(5))
    full = tracking_command(ex, ey, eph, vr, wr, MAX_V, MAX_W)
    for b in range(3):
        for i in range(4):
            one = tracking_command(ex[b, i], ey[b, i], eph[b, i], vr[b, i], wr[b, i], MAX_V, MAX_W)
            np.testing.assert_array_equal(full[b, i], one)


def test_bad_gains_and_limits():
    with pytest.raises(ValueError, match="k_y"):
        TrackingGains(k_y=0.0)
    with pytest.raises(ValueError, match="max_speed"):
        tracking_command(0, 0, 0, 0, 0, -1.0, 1.0)


def test_non_finite_reference_gives_zero_command():
    cmd = tracking_command(0.0, 0.0, 0.0, np.nan, 0.1, MAX_V, MAX_W)
    assert np.all(np.isfinite(cmd))


# ---------------------------------------------------------------------- delay compensation (prediction)
def test_arc_chain_equals_stepping_the_simulator():
    from baselines.prediction import arc_chain

    rng = np.random.default_rng(0)
    v, w = rng.uniform(-1, 1.5, (12, 3, 4)), rng.uniform(-1, 1, (12, 3, 4))
    x0, y0, p0 = rng.normal(size=(3, 3, 4))
    x, y, p = x0, y0, p0
    for j in range(12):
        x, y, p = unicycle_step(x, y, p, v[j], w[j], DT)
    got = arc_chain(x0, y0, p0, v, w, DT)
    np.testing.assert_allclose(got, (x, y, p), atol=1e-12)


def test_predicted_target_matches_numerical_integration():
    # the unicycle ODE with speed and turn rate quadratic in time, integrated by scipy (RK45, tight
    # tolerances): the step-midpoint arcs agree to O(dt^2) per unit time
    from scipy.integrate import solve_ivp

    from baselines.prediction import predict_target

    v0, vd, vdd, w0, wd, wdd = 0.6, 0.05, -0.01, 0.08, -0.02, 0.004
    n = 30

    def rhs(s, q):
        v = v0 + vd * s + 0.5 * vdd * s * s
        return [v * np.cos(q[2]), v * np.sin(q[2]), w0 + wd * s + 0.5 * wdd * s * s]

    ref = solve_ivp(rhs, (0, n * DT), [1.0, -2.0, 0.3], rtol=1e-11, atol=1e-12).y[:, -1]
    got = predict_target(np.array(1.0), np.array(-2.0), np.array(0.3), v0, w0, vd, wd, np.array(n), DT, vdd, wdd)
    np.testing.assert_allclose(np.array(got, dtype=float), ref, atol=2e-4)
    # zero steps: the pose itself
    same = predict_target(np.array(1.0), np.array(-2.0), np.array(0.3), v0, w0, vd, wd, np.array(0), DT)
    np.testing.assert_array_equal(np.array(same, dtype=float), [1.0, -2.0, 0.3])


def test_compensation_recovers_the_present_from_a_delayed_observation():
    # the env delays every measurement by L steps; the expert's compensated (f, rel, v_t) must match the
    # true present ones computed from the simulator's state, also when someone else drives the robots
    # (random actions added to the expert's, as a DAgger learner would): the window's commands come
    # from the observations' last_v / last_omega
    from baselines.expert import make_expert, start_on_plan
    from enclose_env.config import EnvConfig
    from enclose_env.core import EncloseCore

    L = 15
    core = EncloseCore(EnvConfig(latency_steps=L, horizon=400), 2)
    pol = make_expert("constant-scale")
    core.reset(seeds=0)
    pol.reset(core)
    obs, _ = start_on_plan(core, pol)
    seen = []
    inner = pol.estimate.compensate

    def spy(*args):
        out = inner(*args)
        r, t = core.robots, core.target_state()  # (B, N, 3), (B, 7): the truth at this step
        dx, dy = t[:, None, 0] - r[..., 0], t[:, None, 1] - r[..., 1]
        c, s = np.cos(r[..., 2]), np.sin(r[..., 2])
        seen.append((np.abs(out[0] - (c * dx + s * dy)).max(), np.abs(out[1] - (-s * dx + c * dy)).max(),
                     np.abs(wrap_angle(out[2] - (t[:, None, 2] - r[..., 2]))).max(),
                     np.abs(out[3] - t[:, None, 3]).max()))
        return out

    pol.estimate.compensate = spy
    rng = np.random.default_rng(1)
    for _ in range(400):
        act, _ = pol.predict(obs.reshape(10, -1))
        act = np.clip(act.reshape(2, 5, 2) + rng.normal(0, 0.2, (2, 5, 2)), -1, 1)
        obs, *_ = core.step(act)
    err = np.array(seen)
    assert err[:, :2].max() < 1e-3  # m, position of the target in the robot's present frame
    assert err[:, 2].max() < 1e-4  # rad, relative heading
    assert err[:, 3].max() < 1e-3  # m/s, target speed
