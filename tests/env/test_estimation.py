"""Target velocity estimation from each robot's own relative measurements (Section IV-G)."""

import numpy as np
import pytest

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.estimation import TargetVelocityEstimator

SCALE = np.array([1.5, 1.0, 1.5, 1.0])  # obs normalisation of (v, omega, vdot, omegadot) at default limits










def test_ignores_the_true_velocity_columns():
    cfg = EnvConfig(velocity_source="estimated")
    rng = np.random.default_rng(0)
    meas = np.concatenate([rng.normal(0, 0.2, (2, 5, 1)), rng.uniform(3, 6, (2, 5, 1)), rng.normal(0, 1, (2, 5, 1)), np.zeros((2, 5, 4))], axis=-1)
    vel = rng.normal(0, 0.5, (2, 5, 2))
    a, b = TargetVelocityEstimator(cfg, 2), TargetVelocityEstimator(cfg, 2)
    for k in range(5):
        garbage = meas.copy()
        garbage[..., 3:] = rng.normal(0, 100, (2, 5, 4))
        np.testing.assert_array_equal(a.update(meas, vel, None), b.update(garbage, vel, None))


def test_reset_mask_only_touches_selected_envs():
    cfg = EnvConfig(velocity_source="estimated")
    rng = np.random.default_rng(1)
    a, b = TargetVelocityEstimator(cfg, 2), TargetVelocityEstimator(cfg, 2)
    for k in range(10):
        meas = np.concatenate([rng.normal(0, 0.1, (2, 5, 1)), np.full((2, 5, 1), 5.0), rng.normal(0, 0.1, (2, 5, 5))], axis=-1)
        vel = rng.normal(0, 0.5, (2, 5, 2))
        mask = np.array([False, True]) if k == 6 else None
        if mask is not None:
            b.reset(mask)
        ea, eb = a.update(meas, vel, None), b.update(meas, vel, None)
        np.testing.assert_array_equal(ea[0], eb[0])
        if k == 6:
            assert not np.allclose(ea[1], eb[1])


def test_bad_input():
    cfg = EnvConfig()
    with pytest.raises(ValueError, match="batch_size"):
        TargetVelocityEstimator(cfg, 0)
    with pytest.raises(ValueError, match="q_position"):
        TargetVelocityEstimator(cfg, 1, q_position=-1.0)
    est = TargetVelocityEstimator(cfg, 1)
    with pytest.raises(ValueError, match="own_vel"):
        est.update(np.zeros((1, 5, 7)), np.zeros((1, 5, 3)))


def _arc_measurements(steps, vdot=0.01, omega=0.05, v0=0.5):
    """A target on a spiral (v = v0 + vdot t, constant omega) seen from a robot at rest at the origin
    with heading 0: exact (beta, range, rel_heading) and the true (v, omega, vdot, omegadot)."""
    cfg = EnvConfig(n_robots=1, formation_angles=(np.pi,), velocity_source="estimated")
    dt = cfg.dt
    x, y, phi = 5.0, 0.0, 0.0
    meas, true = [], []
    for k in range(steps):
        v = v0 + vdot * k * dt
        d = np.hypot(x, y)
        beta = np.arctan2(y, x) - 0.0  # camera of theta_0 = pi sits at wrap(pi + pi) = 0
        meas.append([beta, d, phi, 0, 0, 0, 0])
        true.append([v, omega, vdot, 0.0])
        x += v * dt * np.cos(phi + 0.5 * omega * dt)  # exact enough at this dt for the test's bounds
        y += v * dt * np.sin(phi + 0.5 * omega * dt)
        phi += omega * dt
    return cfg, np.array(meas)[:, None, None, :], np.array(true)


def test_dropout_predicts_through_and_recovers():
    cfg, meas, true = _arc_measurements(400)
    est = TargetVelocityEstimator(cfg, 1)
    still = np.zeros((1, 1, 2))
    out = []
    gap = range(200, 240)  # 4 s without a measurement
    for k in range(400):
        out.append(est.update(meas[k], still, None, np.array([[k not in gap]]))[0, 0].copy())
    out = np.array(out)
    before = out[199]
    assert abs(before[0] - true[199, 0]) < 0.01
    # during the gap the speed estimate keeps growing with the last acceleration (not frozen) ...
    assert out[239, 0] > before[0] + 0.5 * 0.01 * 2.0
    # ... and stays near the truth; after the gap the filter is back on it
    assert np.max(np.abs(out[list(gap), 0] - true[list(gap), 0])) < 0.03
    assert np.max(np.abs(out[300:, :2] - true[300:, :2])) < 0.01


def test_never_measured_robot_reports_no_estimate_and_starts_at_its_first_measurement():
    cfg, meas, true = _arc_measurements(120)
    est = TargetVelocityEstimator(cfg, 1)
    still = np.zeros((1, 1, 2))
    for k in range(20):
        assert np.all(est.update(meas[k], still, None, np.array([[False]])) == 0.0)
    for k in range(20, 120):
        out = est.update(meas[k], still, None, np.array([[True]]))
    assert np.max(np.abs(out[0, 0, :2] - true[-1, :2])) < 0.01


def test_camera_dropouts_in_the_core_keep_estimates_finite_and_bounded():
    # robots turning on the spot lose the target again and again; estimates stay finite and bounded
    cfg = EnvConfig(horizon=300, velocity_source="estimated", bearing_noise_std=0.005)
    core = EncloseCore(cfg, 2)
    core.reset(seeds=0)
    seen = []
    for k in range(300):
        a = np.zeros((2, 5, 2))
        a[..., 1] = 0.3 * np.sin(0.05 * k)
        obs, _, _, _, info = core.step(a)
        seen.append(info["target_visible"].copy())
        assert np.all(np.isfinite(obs)) and np.all(np.abs(obs[..., 7:11]) < 10)
    seen = np.array(seen)
    assert seen.any() and not seen.all()
