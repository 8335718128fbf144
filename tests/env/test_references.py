"""Reference trajectories (eq. 9-13, 17) checked against finite differences and the camera model."""

import numpy as np
import pytest

from enclose_env import EncloseCore, EnvConfig
from enclose_env import target as tg
from enclose_env.geometry import default_formation_angles, wrap_angle
from enclose_env.references import FormationState, compute_references

N = 5
TH0 = default_formation_angles(N)


def varying_formation(t):
    """d(t) = 5 + sin(0.1 t) + 0.3 i, theta_i(t) = theta_0i + 0.2 sin(0.05 t + i), analytic derivatives."""
    t = np.asarray(t, float)[:, None]
    i = np.arange(N)[None, :]
    d = 5 + np.sin(0.1 * t) + 0.3 * i
    dd = 0.1 * np.cos(0.1 * t) + 0 * i
    ddd = -0.01 * np.sin(0.1 * t) + 0 * i
    th = TH0 + 0.2 * np.sin(0.05 * t + i)
    thd = 0.01 * np.cos(0.05 * t + i)
    thdd = -0.0005 * np.sin(0.05 * t + i)
    return FormationState(d, dd, ddd, th, thd, thdd)


def refs_at(tm, t):
    return compute_references(tm.evaluate(t), varying_formation(t), TH0)


@pytest.mark.parametrize("motion", ["ellipse", "random"])
def test_closed_form_velocities_match_finite_differences_of_eq9(motion):
    tm = tg.paper_ellipse() if motion == "ellipse" else tg.smooth_random(np.random.default_rng(5))
    t = np.linspace(1.0, 199.0, 397)
    h = 1e-4
    r, rp, rm = refs_at(tm, t), refs_at(tm, t + h), refs_at(tm, t - h)
    st = tm.evaluate(t)
    f = varying_formation(t)
    # eq. 9: the position, written here independently
    np.testing.assert_allclose(r.x, st.x[:, None] + f.d * np.cos(st.phi[:, None] + f.theta), atol=1e-12)
    np.testing.assert_allclose(r.y, st.y[:, None] + f.d * np.sin(st.phi[:, None] + f.theta), atol=1e-12)
    # eq. 10-12: speed and heading from the position's finite difference
    vx, vy = (rp.x - rm.x) / (2 * h), (rp.y - rm.y) / (2 * h)
    np.testing.assert_allclose(r.v, np.hypot(vx, vy), atol=1e-6)
    assert np.max(np.abs(wrap_angle(r.phi - np.arctan2(vy, vx)))) < 1e-6
    # eq. 13: omega_r is the derivative of the heading
    np.testing.assert_allclose(r.omega, wrap_angle(rp.phi - rm.phi) / (2 * h), atol=1e-6)


def test_camera_projection_in_env_equals_analytic_beta_eq17():
    cfg = EnvConfig(horizon=2000)
    tm = tg.paper_ellipse()
    K = cfg.horizon + 1
    core = EncloseCore(cfg, batch_size=K)
    core.reset(seeds=0)
    ref = compute_references(tm.knots_state(), FormationState.constant(core.radii, TH0, K), TH0)
    core.step_count[:] = np.arange(K)
    core.robots[:] = ref.pose
    _, info = core._observe()
    # eq. 17 (with atan2 for the quadrant): theta_0i + beta_ri = atan2(v sin th - d (w + thd), dd + v cos th)
    v, w = tm.v[:, None], tm.omega[:, None]
    d, th = core.radii, TH0
    beta17 = wrap_angle(np.arctan2(v * np.sin(th) - d * w, 0.0 + v * np.cos(th)) - th)
    assert np.max(np.abs(wrap_angle(info["bearing"] - beta17))) < 1e-6




def test_remark1_target_at_rest_and_spinning_have_no_nan():
    K = 4
    zeros = np.zeros(K)
    rest = tg.TargetState(zeros, zeros, zeros + 0.3, zeros, zeros, zeros, zeros)
    r = compute_references(rest, FormationState.constant(np.full(N, 5.0), TH0, K), TH0)
    for arr in r:
        assert np.all(np.isfinite(arr))
    np.testing.assert_array_equal(r.v, 0.0)
    np.testing.assert_array_equal(r.omega, 0.0)
    # Remark 1: heading defined as phi_t + theta - theta_0, so every camera looks at the target
    np.testing.assert_allclose(r.bearing, 0.0, atol=1e-12)
    spin = tg.TargetState(zeros, zeros, zeros, zeros, zeros + 0.2, zeros, zeros)
    s = compute_references(spin, FormationState.constant(np.full(N, 5.0), TH0, K), TH0)
    np.testing.assert_allclose(s.v, 1.0)  # d * omega_t
    np.testing.assert_allclose(s.omega, 0.2)
    assert all(np.all(np.isfinite(a)) for a in s)
