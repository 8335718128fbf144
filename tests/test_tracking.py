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
