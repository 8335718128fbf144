"""Section III constraints checked against brute force on the camera geometry, not against themselves.

The reference here is direct geometry: a robot at d (cos th, sin th) in the target frame moves with
p' = (v + ddot cos th - d W sin th, ddot sin th + d W cos th), W = omega + thdot (eq. 10 rotated),
its heading is atan2(p'), its camera sits at theta_0 + pi, and the target's image angle is
``enclose_env.references.projection_angle`` of the vector robot -> target.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import constraints as C
from enclose_env.geometry import camera_angles, default_formation_angles
from enclose_env.references import FormationState, compute_references, projection_angle
from enclose_env.target import TargetState, paper_ellipse

BETA = math.radians(30.0)
TH0 = default_formation_angles(5)


def geometric_beta(v, w, d, ddot, th, thdot, th0):
    """Image angle of the target for a robot on a polar slot (broadcasting), by plain geometry."""
    W = w + thdot
    px = v + ddot * np.cos(th) - d * W * np.sin(th)
    py = ddot * np.sin(th) + d * W * np.cos(th)
    heading = np.arctan2(py, px)  # target frame
    return projection_angle(-d * np.cos(th), -d * np.sin(th), heading, camera_angles(th0))


def test_projection_angles_match_geometry_and_references():
    rng = np.random.default_rng(0)
    T, N = 50, 5
    v = rng.uniform(0.2, 1.0, T)
    w = rng.uniform(-0.1, 0.1, T)
    d = rng.uniform(1, 6, (T, N))
    ddot = rng.uniform(-0.2, 0.2, (T, N))
    th = TH0 + rng.uniform(-0.5, 0.5, (T, N))
    thd = rng.uniform(-0.05, 0.05, (T, N))
    b = C.projection_angles(v, w, d, ddot, th, thd, TH0)
    g = geometric_beta(v[:, None], w[:, None], d, ddot, th, thd, TH0)
    assert np.max(np.abs(np.angle(np.exp(1j * (b - g))))) < 1e-12
    # and the references module (eq. 9-13 in the world frame) agrees
    z = np.zeros(T)
    st = TargetState(rng.uniform(-5, 5, T), rng.uniform(-5, 5, T), rng.uniform(-3, 3, T), v, w, z, z)
    r = compute_references(st, FormationState(d, ddot, 0 * d, th, thd, 0 * d), TH0)
    assert np.max(np.abs(np.angle(np.exp(1j * (b - r.bearing))))) < 1e-9
    # Case 1 (eq. 19) is the same with theta = theta_0
    b1 = C.case1_projection(v, w, d, ddot, TH0)
    g1 = geometric_beta(v[:, None], w[:, None], d, ddot, TH0, 0.0, TH0)
    assert np.max(np.abs(b1 - g1)) < 1e-12


def test_case2_kappa_robots_brute_force():
    """Eq. 20 (sign kept): the smallest 1/d keeping |beta| <= beta, found on a fine d grid."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        v = rng.uniform(0.2, 1.0)
        w = rng.uniform(-0.2, 0.2)
        th0 = rng.uniform(-math.pi, math.pi)
        beta = rng.uniform(0.2, 1.2)
        k = C.kappa_robots(np.array([v]), np.array([w]), np.array([th0]), beta)[0, 0]
        d = np.geomspace(1e-3, 1e3, 200001)
        ok = np.abs(geometric_beta(v, w, d, 0.0, th0, 0.0, th0)) <= beta
        # feasible for every d up to the first violation
        first_bad = np.flatnonzero(~ok)
        d_lim = d[first_bad[0] - 1] if first_bad.size else np.inf
        assert k <= 1 / d_lim * (1 + 1e-3) + 1e-12
        if first_bad.size:
            assert k >= 1 / d[first_bad[0]] * (1 - 1e-3)
            assert np.all(ok[: first_bad[0]])
        else:
            assert k == pytest.approx(0.0, abs=1e-3)


def test_kappa_L_paper_value_and_wc_bounds():
    tm = paper_ellipse()
    st = tm.knots_state()
    kL = C.kappa_limit(tm.max_curvature, BETA)
    assert kL == pytest.approx(math.pi / 10, rel=1e-12)  # printed 0.31 1/m
    assert 1 / kL == pytest.approx(10 / math.pi, rel=1e-12)  # printed d_c = 3.2 m
    kwc = C.kappa_wc(st.v, st.omega, TH0, BETA)
    worst = C.kappa_worst_case(st.v, st.omega, BETA)
    assert np.all(kwc <= worst + 1e-15)
    assert np.max(worst) == pytest.approx(kL, rel=1e-12)
    # eq. 22-23: for a robot at theta_0 = beta (eq. 23) the exact bound reaches kappa_L
    k_at23 = C.kappa_robots(st.v, st.omega, np.array([BETA, math.pi - BETA]), BETA)  # omega_t > 0 here
    assert np.max(k_at23) == pytest.approx(kL, rel=1e-9)
    # peaks near t = 50 s and 150 s (Fig. 5)
    peaks = tm.t[np.argsort(kwc)[-1]]
    assert min(abs(peaks - 50), abs(peaks - 150)) < 1.0


def test_kappa_with_target_size_brute_force():
    """Eq. 44: smallest kappa with kappa sin(beta - asin(R kappa)) >= |kappa_t|, by grid search."""
    for R, kt in [(0.3, 0.05), (0.5, 0.1), (1.0, 0.02)]:
        k = float(C.kappa_for_curvature(kt, BETA, R))
        grid = np.linspace(1e-4, math.sin(BETA) / R, 400001)
        ok = grid * np.sin(BETA - np.arcsin(np.clip(R * grid, 0, 1))) >= kt
        assert k == pytest.approx(grid[np.argmax(ok)], rel=1e-3)
        # and the FOV at that scale with the size-reduced half-angle is exactly tight
        d = 1 / k
        worst_th0 = BETA - C.target_size_angle(R, d)  # eq. 23 with beta - beta_R (omega_t > 0)
        b = geometric_beta(1.0, kt, d, 0.0, worst_th0, 0.0, worst_th0)
        assert abs(b) == pytest.approx(C.effective_fov(BETA, R, d), abs=1e-9)
    assert C.kappa_upper(BETA, 0.5) == pytest.approx(math.sin(BETA) / 0.5)
    assert math.isinf(float(C.kappa_for_curvature(10.0, BETA, 1.0)))


def test_case4_bounds_brute_force():
    """Eq. 27-28: for |rho| < 1 the feasible constant angles form exactly [theta_low, theta_up]."""
    rng = np.random.default_rng(2)
    grid = np.linspace(-2 * math.pi, 2 * math.pi, 200001)
    for _ in range(25):
        th0 = rng.uniform(-math.pi, math.pi)
        beta = rng.uniform(0.2, 1.0)
        rho = rng.uniform(-0.95, 0.95)
        low, up, ok = C.theta_bounds(np.array([[rho]]), np.array([th0]), beta)
        assert ok[0, 0]
        feas = np.abs(geometric_beta(1.0, rho, 1.0, 0.0, grid, 0.0, th0)) <= beta
        # the component of the feasible set that contains the unwrapped interval's midpoint
        mid = 0.5 * (low[0, 0] + up[0, 0])
        j = int(np.argmin(np.abs(grid - mid)))
        assert feas[j]
        lo_j = j
        while lo_j > 0 and feas[lo_j - 1]:
            lo_j -= 1
        hi_j = j
        while hi_j < grid.size - 1 and feas[hi_j + 1]:
            hi_j += 1
        step = grid[1] - grid[0]
        assert grid[lo_j] == pytest.approx(low[0, 0], abs=2 * step)
        assert grid[hi_j] == pytest.approx(up[0, 0], abs=2 * step)


def test_bounds_with_varying_scale_brute_force():
    """eq. 27 generalised to ddot != 0 (Proposition 1, thetadot = 0): sin(theta - gamma) =
    rho cos gamma + sigma sin gamma with sigma = ddot / v bounds exactly the feasible interval."""
    rng = np.random.default_rng(3)
    grid = np.linspace(-2 * math.pi, 2 * math.pi, 200001)
    for _ in range(15):
        th0 = rng.uniform(-math.pi, math.pi)
        beta = rng.uniform(0.2, 1.0)
        rho, sigma = rng.uniform(-0.6, 0.6, 2)
        low, up, ok = C.theta_bounds(np.array([[rho]]), np.array([th0]), beta, np.array([[sigma]]))
        assert ok[0, 0]
        feas = np.abs(geometric_beta(1.0, rho, 1.0, sigma, grid, 0.0, th0)) <= beta
        step = grid[1] - grid[0]
        for edge, inside in ((low[0, 0], +1), (up[0, 0], -1)):
            j = int(np.argmin(np.abs(grid - edge)))
            assert feas[j + 3 * inside] and not feas[j - 3 * inside]
        assert np.all(feas[(grid > low[0, 0] + 2 * step) & (grid < up[0, 0] - 2 * step)])


def test_paper_theta_c_and_eq32():
    tm = paper_ellipse()
    st = tm.knots_state()
    k = C.signed_curvature(st.v, st.omega)
    low, up, ok = C.theta_bounds(5.0 * k[:, None], TH0, BETA)
    assert ok.all()
    tmin, tmax = C.constant_angle_range(low, up)
    thc = C.choose_constant_angles(TH0, tmin, tmax)
    expected = [-108.00, -36.00, 57.36, 102.29, 167.14]
    assert np.degrees(thc) == pytest.approx(expected, abs=0.005)
    # Fig. 6: robots at -108 and -36 deg respect the bounds throughout, the others do not
    inside = (TH0 >= tmin) & (TH0 <= tmax)
    assert inside.tolist() == [True, True, False, False, False]
    # the paper's test at d_0 = 8 m: eq. 32 fails for robots 2, 3, 5 (1-based); robot 4's interval empties
    low8, up8, ok8 = C.theta_bounds(8.0 * k[:, None], TH0, BETA)
    eq32 = C.case4_existence(8.0 * k[:, None], TH0, BETA)
    assert (~eq32.all(axis=0)).tolist() == [False, True, True, False, True]
    tmin8, tmax8 = C.constant_angle_range(low8, up8)
    assert tmin8[3] > tmax8[3]
    assert (~ok8.all(axis=0) | (tmin8 > tmax8)).tolist() == [False, True, True, True, True]


def test_constant_angles_exact_vs_brute_force():
    """Strategy C's angle is the feasible constant angle closest to theta_0 on a 0.1 deg grid checked
    at every 4th time sample (and the result at every sample); at d_0 = 8 m robots 3-5 have none (the paper's eq. 32 also flags robot 2,
    which in fact has valid angles, because eq. 27 has no root on its unconstrained side)."""
    tm = paper_ellipse()
    st = tm.knots_state()
    k = C.signed_curvature(st.v, st.omega)
    v, w = st.v[::4], st.omega[::4]
    grid = np.radians(np.arange(-180.0, 180.0, 0.1))
    for d0 in (5.0, 8.0):
        thc, ok = C.exact_constant_angles(d0 * k.min(), d0 * k.max(), TH0, BETA)
        for i in range(5):
            b = geometric_beta(v[:, None], w[:, None], d0, 0.0, grid[None, :], 0.0, TH0[i])
            feas = np.all(np.abs(b) <= BETA, axis=0)
            assert ok[i] == bool(np.any(feas)), (d0, i)
            if ok[i]:
                dev = np.abs(np.angle(np.exp(1j * (grid[feas] - TH0[i]))))
                assert abs(np.angle(np.exp(1j * (thc[i] - TH0[i])))) == pytest.approx(dev.min(), abs=math.radians(0.11))
                bb = geometric_beta(st.v, st.omega, d0, 0.0, thc[i], 0.0, TH0[i])
                assert np.all(np.abs(bb) <= BETA)
        if d0 == 8.0:
            assert ok.tolist() == [True, True, False, False, False]


def test_infeasible_error_message():
    err = C.InfeasiblePlanError("constant-angles", "eq. 32 fails", robots=[2, 1], times=[1.0, 1.1, 1.2, 5.0],
                                formation_angles=TH0)
    msg = str(err)
    assert isinstance(err, ValueError)
    assert err.robots == [1, 2]
    assert "robot 2" in msg and "robot 3" in msg and "robot 1 " not in msg
    assert "1.00-1.20" in msg and "5.00" in msg
    for word in ("beta", "d_0", "curvature"):
        assert word in msg


def test_collision_limits():
    # eq. 45 on a regular pentagon: d >= 2 R_r / (2 sin(pi / 5))
    lam, pairs = C.scale_collision_limit(np.full(5, 1.0), TH0, 0.4, 0.0)
    assert lam == pytest.approx(0.8 / (2 * math.sin(math.pi / 5)))
    assert len(pairs) == 5
    lam_t, _ = C.scale_collision_limit(np.full(5, 2.0), TH0, 0.1, 0.5)
    assert lam_t == pytest.approx(max(0.6 / 2.0, 0.2 / (2 * 2.0 * math.sin(math.pi / 5))))
    # eq. 46: neighbours closer than 2 asin(d_min / (2 d0)) in angle are flagged
    d0, rr = 5.0, 0.5
    lim = 2 * math.asin(2 * rr / (2 * d0))
    th = np.array([[0.0, lim * 0.99, 2.0, 4.0]])
    bad, pairs = C.angle_collision_pairs(th, d0, rr)
    assert pairs == [0] and bad[0, 0] and not bad[0, 1:].any()
    th_ok = np.array([[0.0, lim * 1.01, 2.0, 4.0]])
    assert C.angle_collision_pairs(th_ok, d0, rr)[1] == []


def test_signed_curvature_edge_cases():
    k = C.signed_curvature(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.5, -0.2]))
    assert k[0] == 0.0 and math.isinf(k[1]) and k[2] == pytest.approx(-0.2)
    with pytest.raises(ValueError, match="v_t"):
        C.signed_curvature(np.array([-1.0]), np.array([0.0]))
    with pytest.raises(ValueError, match="fov_margin"):
        C.kappa_limit(0.1, 0.5, fov_margin=0.6)
