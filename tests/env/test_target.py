"""Target motion (eq. 1): generators against their analytic curves, integration, validation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from enclose_env import target as tg


def test_paper_ellipse_matches_readme_formula_and_quoted_figures():
    tm = tg.paper_ellipse()
    t = tm.t
    assert t.size == 2001 and t[-1] == pytest.approx(200.0)
    np.testing.assert_allclose(tm.x, 80 / np.pi * np.sin(np.pi * t / 100), atol=1e-12)
    np.testing.assert_allclose(tm.y, -40 / np.pi * np.cos(np.pi * t / 100), atol=1e-12)
    # the paper's quoted figures: top speed about 0.8 m/s, top turn rate about 3.5 deg/s
    assert tm.v.max() == pytest.approx(0.8, abs=1e-12)
    assert math.degrees(np.abs(tm.omega).max()) == pytest.approx(3.6, abs=1e-9)
    # largest curvature pi/20 (README), at t = 50 and 150 s
    assert tm.max_curvature == pytest.approx(np.pi / 20, rel=1e-12)
    peaks = t[np.argsort(tm.curvature())[-2:]]
    assert sorted(np.round(peaks)) == [50.0, 150.0]
    assert np.all(tm.omega > 0)  # counter-clockwise


def test_pose_integration_reproduces_analytic_ellipse():
    ref = tg.paper_ellipse()
    re = tg.TargetMotion.from_velocity_profile(
        ref.t, ref.v, ref.omega, ref.vdot, ref.omegadot, x0=ref.x[0], y0=ref.y[0], phi0=ref.phi[0]
    )
    assert np.max(np.hypot(re.x - ref.x, re.y - ref.y)) < 1e-8
    assert np.max(np.abs(re.phi - ref.phi)) < 1e-10


def test_evaluate_between_knots_matches_ode_integration():
    tm = tg.smooth_random(np.random.default_rng(3), duration=60.0)
    times = np.array([0.05, 7.33, 21.111, 59.95])
    st = tm.evaluate(times)

    def rhs(t, s):
        q = tm.evaluate(np.array([t]))
        return [q.v[0] * np.cos(s[2]), q.v[0] * np.sin(s[2]), q.omega[0]]

    sol = solve_ivp(rhs, (0.0, 60.0), [tm.x[0], tm.y[0], tm.phi[0]], t_eval=times, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(st.x, sol.y[0], atol=1e-6)
    np.testing.assert_allclose(st.y, sol.y[1], atol=1e-6)
    np.testing.assert_allclose(st.phi, sol.y[2], atol=1e-8)


def test_hermite_velocity_profile_is_c1_and_derivatives_consistent():
    tm = tg.figure_eight()
    ts = np.linspace(1.0, 199.0, 777)
    h = 1e-5
    st = tm.evaluate(ts)
    fwd, bwd = tm.evaluate(ts + h), tm.evaluate(ts - h)
    np.testing.assert_allclose((fwd.v - bwd.v) / (2 * h), st.vdot, atol=1e-5)
    np.testing.assert_allclose((fwd.omega - bwd.omega) / (2 * h), st.omegadot, atol=1e-5)
    np.testing.assert_allclose((fwd.phi - bwd.phi) / (2 * h), st.omega, atol=1e-6)
    np.testing.assert_allclose((fwd.x - bwd.x) / (2 * h), st.v * np.cos(st.phi), atol=1e-6)


def test_line_and_circle_closed_forms():
    ln = tg.straight_line(speed=0.5, duration=20.0, heading=0.3)
    np.testing.assert_allclose(ln.x, 0.5 * ln.t * np.cos(0.3), atol=1e-12)
    np.testing.assert_allclose(ln.y, 0.5 * ln.t * np.sin(0.3), atol=1e-12)
    ci = tg.circle(speed=0.5, radius=20.0, duration=200.0)
    assert np.all(np.abs(ci.curvature() - 1 / 20.0) < 1e-12)
    # every pose at distance 20 from the circle's centre
    cx, cy = ci.x[0] - 20 * np.sin(ci.phi[0]), ci.y[0] + 20 * np.cos(ci.phi[0])
    np.testing.assert_allclose(np.hypot(ci.x - cx, ci.y - cy), 20.0, atol=1e-9)


def test_smooth_random_is_seeded_and_bounded():
    a = tg.smooth_random(np.random.default_rng(11), kappa_max=0.1)
    b = tg.smooth_random(np.random.default_rng(11), kappa_max=0.1)
    c = tg.smooth_random(np.random.default_rng(12), kappa_max=0.1)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)
    assert a.max_curvature <= 0.1
    a.check_curvature_bound(0.1)
    assert a.v.min() >= 0.3 - 1e-12 and a.v.max() <= 0.8 + 1e-12


def test_curvature_bound_violation_is_reported():
    with pytest.raises(ValueError, match=r"curvature .* exceeds the bound kappa_max"):
        tg.paper_ellipse().check_curvature_bound(0.1)
    with pytest.raises(ValueError, match="kappa_max"):
        tg.paper_ellipse().check_curvature_bound(float("nan"))


def test_degenerate_profiles_rest_and_spin_have_finite_curvature_semantics():
    t = np.arange(0.0, 10.0, 0.1)
    rest = tg.TargetMotion.from_velocity_profile(t, np.zeros_like(t), np.zeros_like(t))
    assert rest.max_curvature == 0.0 and np.all(rest.x == 0.0)
    spin = tg.TargetMotion.from_velocity_profile(t, np.zeros_like(t), np.full_like(t, 0.2))
    assert spin.max_curvature == np.inf  # violates any bound, as Assumption 1 says
    np.testing.assert_allclose(spin.phi, 0.2 * t, atol=1e-12)


def _write(tmp_path, text):
    p = tmp_path / "target.csv"
    p.write_text(text)
    return p


def test_csv_loader_roundtrip(tmp_path):
    t = np.arange(0.0, 20.0, 0.5)
    rows = "\n".join(f"{a},{0.5},{0.01}" for a in t)
    tm = tg.from_csv(_write(tmp_path, "t,v,omega\n" + rows + "\n"))
    np.testing.assert_allclose(tm.phi, 0.01 * t, atol=1e-12)
    # constant v, omega: an arc of radius 50
    np.testing.assert_allclose(tm.x, 50 * np.sin(0.01 * t), atol=1e-9)


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("t,v\n0,1\n1,1\n", r"lacks column\(s\) \['omega'\]"),
        ("t,v,omega\n0,1,0\n1,1,0\n0.5,1,0\n", r"line 4: t = 0.5 is not greater"),
        ("t,v,omega\n0,1,0\n1,nan,0\n", r"line 3: column 'v' must be finite"),
        ("t,v,omega\n0,1,0\n1,abc,0\n", r"line 3: column 'v' is not a number"),
        ("t,v,omega\n0,1,0\n", r"at least 2 data rows"),
    ],
)
def test_csv_bad_input(tmp_path, text, pattern):
    with pytest.raises(ValueError, match=pattern):
        tg.from_csv(_write(tmp_path, text))


def test_profile_validation():
    with pytest.raises(ValueError, match=r"strictly increasing"):
        tg.TargetMotion.from_velocity_profile([0, 1, 1], [1, 1, 1], [0, 0, 0])
    with pytest.raises(ValueError, match=r"omega\[1\] must be finite"):
        tg.TargetMotion.from_velocity_profile([0, 1, 2], [1, 1, 1], [0, np.inf, 0])


def test_velocities_match_evaluate_between_knots():
    target = tg.smooth_random(np.random.default_rng(11), duration=50.0)
    tt = np.random.default_rng(12).uniform(-1.0, 51.0, 500)  # some outside the span: clipped
    v, w = target.velocities(tt)
    st = target.evaluate(tt)
    assert np.allclose(v, st.v, atol=1e-13) and np.allclose(w, st.omega, atol=1e-13)
