"""Every strategy's references checked independently of the planner (Section IV).

The checks use only the target motion, the plan's d(t), theta(t) and ``plan.references``: eq. 9
geometry for positions, fine-step integration of the unicycle model (eq. 7) with v_ri, omega_ri,
finite differences for the heading (eq. 11), and the camera geometry
(``enclose_env.references.projection_angle``) for the FOV.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from scipy.integrate import cumulative_simpson

from baselines import constraints as C
from baselines.strategies import (
    ONLINE,
    STRATEGIES,
    GaussianFormationPlan,
    InfeasiblePlanError,
    make_plan,
    plan_for_config,
    variable_scale_plan,
)
from enclose_env.config import EnvConfig
from enclose_env.geometry import camera_angles, default_formation_angles
from enclose_env.references import projection_angle
from enclose_env.target import paper_ellipse, smooth_random

BETA = math.radians(30.0)
TH0 = default_formation_angles(5)
PAPER = dict(formation_radii=5.0, formation_angles=TH0, fov_half_angle=BETA)


@pytest.fixture(scope="module")
def ellipse():
    return paper_ellipse()


@pytest.fixture(scope="module")
def paper_plans(ellipse):
    return {s: make_plan(s, ellipse, **PAPER) for s in STRATEGIES}


def check_references(plan, target, *, target_radius=0.0, fov_margin=0.0, window=None, substeps=10):
    """Independent checks of a plan's references; returns the least FOV margin (rad)."""
    t = target.t if window is None else target.t[(target.t >= window[0]) & (target.t <= window[1])]
    st = target.evaluate(t)
    f = plan.formation(t)
    r = plan.references(target, t)
    for arr in (r.x, r.y, r.phi, r.v, r.omega, r.bearing):
        assert np.all(np.isfinite(arr))
    # eq. 9: on the polar slot around the target
    assert np.allclose(r.x, st.x[:, None] + f.d * np.cos(st.phi[:, None] + f.theta), atol=1e-9)
    assert np.allclose(r.y, st.y[:, None] + f.d * np.sin(st.phi[:, None] + f.theta), atol=1e-9)
    # eq. 11: heading along the path, speed = |path derivative| (central differences)
    h = 1e-4
    tp, tm_ = np.clip(t + h, target.t[0], target.t[-1]), np.clip(t - h, target.t[0], target.t[-1])
    rp, rm = plan.references(target, tp), plan.references(target, tm_)
    dx = (rp.x - rm.x) / (tp - tm_)[:, None]
    dy = (rp.y - rm.y) / (tp - tm_)[:, None]
    inner = (t - h >= target.t[0]) & (t + h <= target.t[-1])  # central differences only
    moving = (r.v > 1e-3) & inner[:, None]
    dphi = np.angle(np.exp(1j * (np.arctan2(dy, dx) - r.phi)))
    assert np.max(np.abs(dphi[moving])) < 1e-4
    assert np.allclose(np.hypot(dx, dy)[inner], r.v[inner], atol=1e-5)
    # eq. 7: integrating (v_ri, omega_ri) with a fine step reproduces the reference poses
    tf = np.linspace(t[0], t[-1], (t.size - 1) * substeps + 1)
    rf = plan.references(target, tf)
    phi = rf.phi[0] + cumulative_simpson(rf.omega, x=tf, axis=0, initial=0.0)
    x = rf.x[0] + cumulative_simpson(rf.v * np.cos(phi), x=tf, axis=0, initial=0.0)
    y = rf.y[0] + cumulative_simpson(rf.v * np.sin(phi), x=tf, axis=0, initial=0.0)
    knots = slice(None, None, substeps)
    assert np.max(np.abs(np.angle(np.exp(1j * (phi[knots] - r.phi))))) < 1e-4
    assert np.max(np.hypot(x[knots] - r.x, y[knots] - r.y)) < 2e-3
    # FOV: the target's angle in each reference camera, from the geometry itself, at the samples
    # and at 3 points between each pair of them
    tq = np.concatenate([t, (t[:-1, None] + np.array([0.23, 0.5, 0.81]) * np.diff(t)[:, None]).ravel()])
    sq, rq, fq = target.evaluate(tq), plan.references(target, tq), plan.formation(tq)
    beta = projection_angle(sq.x[:, None] - rq.x, sq.y[:, None] - rq.y, rq.phi, camera_angles(plan.formation_angles))
    usable = plan.fov_half_angle - fov_margin - (np.arcsin(target_radius / fq.d) if target_radius > 0 else 0.0)
    assert np.all(np.abs(beta) <= usable + 1e-9), np.degrees(np.max(np.abs(beta) - usable))
    return float(np.min(usable - np.abs(beta)))


# ---------------------------------------------------------------------- the paper's numbers
def test_paper_numbers(paper_plans):
    A, Cp = paper_plans["constant-scale"], paper_plans["constant-angles"]
    assert A.meta["kappa_L"] == pytest.approx(math.pi / 10, rel=1e-12)
    assert A.meta["d_c"] == pytest.approx(10 / math.pi, rel=1e-12)
    assert np.allclose(A.formation(np.array([0.0, 50.0])).d, 10 / math.pi)
    assert np.degrees(Cp.meta["theta_c"]) == pytest.approx([-108.00, -36.00, 57.36, 102.29, 167.14], abs=0.005)
    assert np.allclose(Cp.formation(np.array([3.0])).d, 5.0)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_paper_scenario_references(paper_plans, ellipse, strategy):
    plan = paper_plans[strategy]
    assert plan.strategy == strategy and plan.feasible
    assert plan.meta["online"] == ONLINE[strategy]
    margin = check_references(plan, ellipse, window=(30.0, 70.0))  # around the first curvature peak
    assert margin >= -1e-9
    # the plan is tight where the paper says it is (touches the FOV limit within 0.2 deg)
    full = plan.references(ellipse)
    assert np.max(np.abs(full.bearing)) <= BETA + 1e-9
    assert np.max(np.abs(full.bearing)) > BETA - math.radians(0.2)
    # and between the samples (controllers evaluate at t + dt/2 and anywhere else)
    tt = np.concatenate([ellipse.t[:-1] + 0.05, np.arange(0.0, 200.0, 0.013)])
    st = ellipse.evaluate(tt)
    r = plan.references(ellipse, tt)
    b = projection_angle(st.x[:, None] - r.x, st.y[:, None] - r.y, r.phi, camera_angles(TH0))
    assert np.max(np.abs(b)) <= BETA + 1e-9


def test_online_strategies_from_curvature_bound_alone(ellipse):
    kmax = math.pi / 20
    A = make_plan("constant-scale", None, kappa_max=kmax, **PAPER)
    assert A.meta["d_c"] == pytest.approx(10 / math.pi)
    check_references(A, ellipse, window=(40, 60))
    # the ellipse turns one way; a signed range [0, kappa_max] gives the paper's angles ...
    Cp = make_plan("constant-angles", None, kappa_max=kmax, kappa_min=0.0, **PAPER)
    assert np.degrees(Cp.meta["theta_c"]) == pytest.approx([-108.00, -36.00, 57.36, 102.29, 167.14], abs=0.005)
    check_references(Cp, ellipse, window=(40, 60))
    # ... and a symmetric bound is stricter
    with pytest.raises(InfeasiblePlanError):
        make_plan("constant-angles", None, kappa_max=kmax, **PAPER)
    with pytest.raises(ValueError, match="offline"):
        make_plan("variable-scale", None, kappa_max=kmax, **PAPER)


# ---------------------------------------------------------------------- B
def test_variable_scale_between_bounds(paper_plans, ellipse):
    B = paper_plans["variable-scale"]
    st = ellipse.knots_state()
    k, _, _ = B.kappa(ellipse.t)
    kwc = C.kappa_wc(st.v, st.omega, TH0, BETA)
    assert np.all(k <= B.meta["kappa_L"] + 1e-12)
    assert np.all(k >= kwc - 1e-12)
    assert B.meta["area"] > 0.05 * np.sum((B.meta["kappa_L"] - kwc) * np.gradient(ellipse.t))
    assert B.meta["a"] > 0 and B.meta["c"] > 0
    # the FOV check used the plan's own ddot: with ddot = 0 the same d(t) gives other angles
    f = B.formation(ellipse.t)
    b_own = C.case1_projection(st.v, st.omega, f.d, f.ddot, TH0)
    b_static = C.case1_projection(st.v, st.omega, f.d, 0.0 * f.ddot, TH0)
    assert np.max(np.abs(b_own - b_static)) > 1e-3
    # derivatives are consistent (evaluable between samples)
    tt = np.linspace(10, 190, 301)
    h = 1e-4
    fp, fm, f0 = B.formation(tt + h), B.formation(tt - h), B.formation(tt)
    assert np.allclose((fp.d - fm.d) / (2 * h), f0.ddot, atol=1e-6)
    assert np.allclose((fp.ddot - fm.ddot) / (2 * h), f0.dddot, atol=1e-5)


def test_variable_scale_grid_search_does_not_beat_optimiser(paper_plans, ellipse):
    """Brute force over (a, c) of eq. 36, feasibility checked on the plan's own references."""
    B = paper_plans["variable-scale"]
    st = ellipse.knots_state()
    kwc = C.kappa_wc(st.v, st.omega, TH0, BETA)
    cam = camera_angles(TH0)
    best = 0.0
    dtw = np.gradient(ellipse.t)
    spacing = (ellipse.t[-1] - ellipse.t[0]) / 200
    for c in np.geomspace(spacing, 100.0, 9):
        for a_norm in np.linspace(0.05, 1.0, 12):
            a = a_norm * spacing / (c * math.sqrt(2 * math.pi))
            p = variable_scale_plan(ellipse, a=a, c=c, **PAPER)
            k = p.kappa(ellipse.t)[0]
            if np.any(k < kwc - 1e-12):
                continue
            r = p.references(ellipse)
            b = projection_angle(st.x[:, None] - r.x, st.y[:, None] - r.y, r.phi, cam)
            if np.all(np.abs(b) <= BETA + 1e-9):
                best = max(best, float(np.sum((p.meta["kappa_L"] - k) * dtw)))
    assert best > 0
    assert best <= B.meta["area"] * 1.02


# ---------------------------------------------------------------------- D
def test_variable_angles_moves_only_robots_that_need_it(paper_plans, ellipse):
    D = paper_plans["variable-angles"]
    assert D.meta["moved_robots"] == [2, 3, 4]
    f = D.formation(np.linspace(0, 200, 4001))
    for i in (0, 1):
        assert np.all(f.theta[:, i] == TH0[i]) and np.all(f.thetadot[:, i] == 0)
    for i in (2, 3, 4):
        assert np.max(np.abs(f.theta[:, i] - TH0[i])) > math.radians(1)
    assert np.all(f.d == 5.0)
    # the angles stay within the Case 4 bounds (eq. 28) wherever those exist
    st = ellipse.evaluate(np.linspace(0, 200, 4001))
    low, up, ok = C.theta_bounds(5.0 * C.signed_curvature(st.v, st.omega)[:, None], TH0, BETA)
    assert np.all(f.theta[ok] >= low[ok] - math.radians(0.5))
    assert np.all(f.theta[ok] <= up[ok] + math.radians(0.5))
    tt = np.linspace(10, 190, 301)
    h = 1e-4
    fp, fm, f0 = D.formation(tt + h), D.formation(tt - h), D.formation(tt)
    assert np.allclose((fp.theta - fm.theta) / (2 * h), f0.thetadot, atol=1e-7)
    assert np.allclose((fp.thetadot - fm.thetadot) / (2 * h), f0.thetaddot, atol=1e-7)
    # less deformation than strategy C's constant angles (eq. 42 vs eq. 37)
    Cp = paper_plans["constant-angles"]
    dev_C = np.abs(np.asarray(Cp.meta["theta_c"]) - np.angle(np.exp(1j * TH0))) * 200.0
    dev_C[4] = abs(math.radians(167.14) - math.pi) * 200.0
    assert sum(D.meta["deviation_area"]) < dev_C.sum()


# ---------------------------------------------------------------------- combined
def test_combined_alpha_extremes(paper_plans, ellipse):
    B, D = paper_plans["variable-scale"], paper_plans["variable-angles"]
    tt = np.linspace(0, 200, 1001)
    c0 = make_plan("combined", ellipse, alpha=0.0, **PAPER)
    c1 = make_plan("combined", ellipse, alpha=1.0, **PAPER)
    for comb, ref in ((c0, B), (c1, D)):
        fa, fb = comb.formation(tt), ref.formation(tt)
        for x, y in zip(fa, fb):
            assert np.allclose(x, y, atol=1e-9)
    mid = paper_plans["combined"]
    assert 0.0 < mid.meta["lam"] < 1.0
    # in between: less scale kept than D and less angle deviation than D
    assert mid.meta["deviation_total"] < sum(D.meta["deviation_area"])
    f = mid.formation(tt)
    assert np.min(f.d) < 5.0 and np.max(np.abs(f.theta - TH0)) > 0


# ---------------------------------------------------------------------- infeasibility
def test_constant_angles_d0_8_infeasible_names_robots(ellipse):
    with pytest.raises(InfeasiblePlanError) as exc:
        make_plan("constant-angles", ellipse, formation_radii=8.0, formation_angles=TH0, fov_half_angle=BETA)
    assert exc.value.robots == [2, 3, 4]
    assert "robot 3" in str(exc.value) and "robot 1 " not in str(exc.value)
    # the times: where those robots lose the target on their unadapted slots, around the curvature
    # peaks at t = 50 and 150 s (Fig. 3-4)
    t = exc.value.times
    assert t.size > 0 and np.all((np.abs(t - 50) < 25) | (np.abs(t - 150) < 25))
    assert np.any(np.abs(t - 50) < 1) and np.any(np.abs(t - 150) < 1)
    with pytest.raises(InfeasiblePlanError) as exc_d:
        make_plan("variable-angles", ellipse, formation_radii=8.0, formation_angles=TH0, fov_half_angle=BETA)
    assert set(exc_d.value.robots) <= {2, 3, 4} and exc_d.value.robots
    assert exc_d.value.times.size > 0


def test_collision_and_size_options(ellipse):
    # eq. 45: a safety radius larger than d_c allows rules out constant scale
    with pytest.raises(InfeasiblePlanError, match="collision"):
        make_plan("constant-scale", ellipse, robot_safety_radius=2.0, **PAPER)
    ok = make_plan("constant-scale", ellipse, robot_safety_radius=0.5, target_safety_radius=0.5, **PAPER)
    assert ok.meta["d_c"] >= 1.0
    # eq. 46: neighbours too close after changing angles
    with pytest.raises(InfeasiblePlanError, match="2 R_r"):
        make_plan("constant-angles", ellipse, robot_safety_radius=2.0, **PAPER)  # chord 3.82 m < 4 m
    # eq. 44: with a target size the scale shrinks and the usable FOV is beta - beta_R
    for strategy in ("constant-scale", "variable-scale", "constant-angles", "variable-angles"):
        p = make_plan(strategy, ellipse, target_radius=0.4, **PAPER)
        check_references(p, ellipse, target_radius=0.4, window=(40.0, 60.0), substeps=5)
    A_R = make_plan("constant-scale", ellipse, target_radius=0.4, **PAPER)
    assert A_R.meta["d_c"] < 10 / math.pi


def test_fov_margin_and_polar_shape(ellipse):
    m = math.radians(3.0)
    for strategy in ("constant-scale", "variable-scale", "constant-angles"):
        p = make_plan(strategy, ellipse, fov_margin=m, **PAPER)
        assert check_references(p, ellipse, fov_margin=m, window=(40.0, 60.0), substeps=5) >= -1e-9
    radii = np.array([4.0, 5.0, 6.0, 5.0, 4.0])
    shape = dict(formation_radii=radii, formation_angles=TH0, fov_half_angle=BETA)
    for strategy in ("constant-scale", "variable-scale"):
        p = make_plan(strategy, ellipse, **shape)
        f = p.formation(np.linspace(0, 200, 101))
        assert np.allclose(f.d / f.d[:, [2]], radii / 6.0)  # the shape is scaled, not changed
        check_references(p, ellipse, window=(40.0, 60.0), substeps=5)
    D = make_plan("variable-angles", ellipse, formation_radii=np.array([3.0, 3.0, 4.0, 4.0, 3.0]),
                  formation_angles=TH0, fov_half_angle=BETA)
    assert np.allclose(D.formation(np.array([50.0])).d, [3.0, 3.0, 4.0, 4.0, 3.0])
    check_references(D, ellipse, window=(40.0, 60.0), substeps=5)


@settings(max_examples=4, deadline=None, derandomize=True)
@given(seed=hst.integers(0, 2**31 - 1))
def test_random_bounded_curvature_targets(seed):
    rng = np.random.default_rng(seed)
    target = smooth_random(rng, duration=60.0, dt=0.1, kappa_max=math.pi / 14)
    kw = dict(formation_radii=6.0, formation_angles=TH0, fov_half_angle=BETA)
    # Remark 2: the scale strategies always have a solution
    for strategy in ("constant-scale", "variable-scale"):
        check_references(make_plan(strategy, target, **kw), target, substeps=5)
    for strategy in ("constant-angles", "variable-angles"):
        try:
            p = make_plan(strategy, target, **kw)
        except InfeasiblePlanError as exc:
            assert exc.robots  # names who fails
            continue
        check_references(p, target, substeps=5)


def test_random_target_that_needs_angle_changes():
    target = smooth_random(np.random.default_rng(5), duration=60.0, dt=0.1)
    kw = dict(formation_radii=6.0, formation_angles=TH0, fov_half_angle=BETA)
    for strategy in ("constant-angles", "variable-angles", "combined"):
        p = make_plan(strategy, target, **kw)
        if strategy == "combined":  # may trade the angle changes for a scale change
            assert set(p.meta["moved_robots"]) <= {2, 4}
        else:
            assert p.meta["moved_robots"] == [2, 4]
        check_references(p, target, substeps=5)


def test_bad_inputs_and_config(ellipse):
    with pytest.raises(ValueError, match="strategy"):
        make_plan("nope", ellipse, **PAPER)
    with pytest.raises(ValueError, match="fov_half_angle"):
        make_plan("constant-scale", ellipse, formation_radii=5.0, formation_angles=TH0, fov_half_angle=4.0)
    with pytest.raises(ValueError, match="alpha"):
        make_plan("combined", ellipse, alpha=1.5, **PAPER)
    with pytest.raises(ValueError, match="formation_radii"):
        make_plan("constant-scale", ellipse, formation_radii=-1.0, formation_angles=TH0, fov_half_angle=BETA)
    with pytest.raises(ValueError, match="kappa_max"):
        make_plan("constant-scale", None, **PAPER)
    with pytest.raises(ValueError, match="fov_margin"):
        make_plan("constant-scale", ellipse, fov_margin=1.0, **PAPER)
    cfg = EnvConfig()
    p = plan_for_config(cfg, "constant-angles", ellipse)
    assert np.degrees(p.meta["theta_c"]) == pytest.approx([-108.00, -36.00, 57.36, 102.29, 167.14], abs=0.005)


def test_fft_sums_match_plan_gaussians():
    """The optimiser's FFT convolutions (one per width) are the plan's own Gaussian sums."""
    from baselines.strategies import GaussianSum
    from baselines.strategies.common import with_midpoints as _with_midpoints
    from baselines.strategies.gaussian import Basis as _Basis

    t = _with_midpoints(paper_ellipse().t)
    basis = _Basis(t)
    W = np.random.default_rng(0).normal(size=(basis.centers.size, 1))
    for c in (basis.spacing, 10.0, 50.0):
        s = basis.sums(W, c)
        g = GaussianSum(basis.centers, W[:, 0], c)(t)
        # and the plan's derivatives are those of its value (finite differences)
        h = 1e-4
        gp, gm = GaussianSum(basis.centers, W[:, 0], c)(t + h), GaussianSum(basis.centers, W[:, 0], c)(t - h)
        for k in range(3):
            assert np.max(np.abs(s[k][:, 0] - g[k])) <= 1e-11 * np.max(np.abs(g[k]))
        assert np.allclose((gp[0] - gm[0]) / (2 * h), g[1], atol=1e-6 * np.max(np.abs(g[1])))
        assert np.allclose((gp[1] - gm[1]) / (2 * h), g[2], atol=1e-5 * np.max(np.abs(g[2])))


def test_optimiser_fov_checks_match_proposition1():
    """The optimisers' fast FOV tests (tan form, rotated frame) agree with eq. 17 evaluated directly,
    with ddot and thetadot both non-zero (the combined strategy's case)."""
    from baselines.strategies.angle_solver import AngleProblem as _AngleProblem
    from baselines.strategies.gaussian import Basis as _Basis

    T = 400
    t = np.linspace(0.0, 40.0, T)
    v, w = 0.6 + 0.1 * np.sin(0.3 * t), 0.05 * np.sin(0.2 * t)
    d, ddot = 4.0 + 0.5 * np.sin(0.1 * t), 0.05 * np.cos(0.1 * t)
    basis = _Basis(t, 40)
    outcomes = set()
    for th0 in TH0:
        u = np.full(T, BETA)
        prob = _AngleProblem(t, v, w, d, ddot, th0, u, u * 0 - 9, u * 0 + 9, np.zeros(basis.centers.size), basis)
        s0, s1 = 0.2 * np.sin(0.15 * t + th0), 0.03 * np.cos(0.15 * t + th0)
        a = np.linspace(0.0, 3.0, 13)
        ok = prob.fov_ok(a, s0, s1)
        for k, ak in enumerate(a):
            b = C.projection_angles(v, w, d[:, None], ddot[:, None], (th0 + ak * s0)[:, None], (ak * s1)[:, None],
                                    np.array([th0]))[:, 0]
            margin = float(np.min(BETA - np.abs(b)))
            if abs(margin) > 1e-4:  # away from the slack band
                assert ok[k] == (margin > 0), (th0, ak, margin)
                outcomes.add(bool(ok[k]))
    assert outcomes == {True, False}


def test_deterministic(ellipse):
    p1 = make_plan("variable-angles", ellipse, **PAPER)
    p2 = make_plan("variable-angles", ellipse, **PAPER)
    tt = np.linspace(0, 200, 777)
    for x, y in zip(p1.formation(tt), p2.formation(tt)):
        assert np.array_equal(x, y)
    assert isinstance(p1, GaussianFormationPlan)


def test_gaussian_sum_on_its_grid_matches_the_direct_sum():
    """A plan's Gaussian sums on a uniform grid holding its centres (FFT path) equal the sum over
    every centre written out directly, with its derivatives."""
    from baselines.strategies.common import with_midpoints
    from baselines.strategies.gaussian import Basis, GaussianSum

    t = with_midpoints(paper_ellipse().t)
    basis = Basis(t)
    w = np.random.default_rng(1).normal(size=basis.centers.size)
    for c in (basis.spacing, 7.0, 40.0):
        g = GaussianSum(basis.centers, w, c)
        for tt in (t, t[::2], t[100:3001]):
            dt = tt[:, None] - basis.centers[None, :]
            e = np.exp(-0.5 * dt * dt / c**2) * w
            ref = (e.sum(1), (-dt / c**2 * e).sum(1), ((dt * dt / c**4 - 1 / c**2) * e).sum(1))
            got = g(tt)
            for k in range(3):
                assert np.max(np.abs(got[k] - ref[k])) <= 1e-12 * np.max(np.abs(ref[k])) + 1e-300


def test_combined_takes_the_next_mix_when_the_best_one_fails_its_exact_solve(monkeypatch):
    """The interior mixes are scored on a sub-grid; when the best one fails its exact solve, the
    next one by score is solved and taken (not an end member, which scores 0 at alpha = 0.5)."""
    import baselines.strategies.combined as comb
    from baselines.constraints import InfeasiblePlanError
    from enclose_env.target import figure_eight

    target = figure_eight(duration=200.0, dt=0.1)
    kw = dict(formation_radii=5.0, formation_angles=default_formation_angles(5), fov_half_angle=np.radians(30))
    plain = make_plan("combined", target, **kw)
    scores = {float(k): v for k, v in plain.meta["scores"].items()}
    ranked = sorted(scores, key=lambda lam: (-scores[lam], lam))
    assert ranked[0] not in (0.0, 1.0) and plain.meta["lam"] == ranked[0] and plain.meta["lam_unsolved"] == []

    real = comb.solve_angles
    exact_calls = []

    def failing_first_interior(*args, **kwargs):
        estimate = args[17] if len(args) > 17 else kwargs.get("estimate", False)
        if not estimate:
            exact_calls.append(1)
            if len(exact_calls) == 3:  # after the two end members, the first exact interior solve
                raise InfeasiblePlanError("combined", "forced for the test", robots=[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(comb, "solve_angles", failing_first_interior)
    second = make_plan("combined", target, **kw)
    assert second.meta["lam_unsolved"] == [ranked[0]]
    assert second.meta["lam"] == ranked[1] and ranked[1] not in (0.0, 1.0)
    assert np.max(np.abs(second.formation(target.t).d - plain.formation(target.t).d)) > 0
