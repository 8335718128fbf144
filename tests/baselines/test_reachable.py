"""reachable-angles: exact existence of formation-angle paths, checked independently.

The FOV of every plan is evaluated by enclose_env.references (eq. 9-15) from the returned theta(t),
never by the propagation code; the bounds by finite differences; existence against an exhaustive
search over a coarse grid of paths and against strategies C and D on seeded random targets.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from baselines import constraints as C
from baselines import reachability as RA
from baselines.constraints import InfeasiblePlanError
from baselines.target_bank import bank_target
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import TargetMotion, paper_ellipse, smooth_random

BETA = math.radians(30)


def _plan(target, radii, angles, beta=BETA, **kw):
    return RA.plan_reachable(target, target.t, np.asarray(radii, float), np.asarray(angles, float), beta, **kw)


def _bearing(target, plan, t):
    return compute_references(target.evaluate(t), plan.formation(t), plan.formation_angles).bearing


def test_fov_rows_match_the_references():
    """Every (theta, thetadot) is inside the row interval iff eq. 15 (references) puts it in view."""
    rng = np.random.default_rng(0)
    t = np.linspace(0, 10, 11)
    v = rng.uniform(0.0, 1.0, t.size)
    v[3] = 0.0  # a target at rest
    w = rng.uniform(-0.2, 0.2, t.size)
    u = math.radians(25)
    for th0 in default_formation_angles(7):
        thd = np.linspace(-0.2, 0.2, 9)
        lo, hi = RA.fov_rows(v, w, 5.0, th0, u, thd, thd)
        x = rng.uniform(-0.5 * math.pi, 0.5 * math.pi, (t.size, thd.size, 40))
        inside = (x >= lo[..., None]) & (x <= hi[..., None])
        tgt = TargetMotion.from_velocity_profile(t, v, w).evaluate(t)
        st = type(tgt)(*(np.repeat(np.asarray(a)[:, None], thd.size * 40, axis=1).ravel() for a in tgt))
        th = (th0 + x).reshape(-1, 1)
        thd_b = np.broadcast_to(thd[None, :, None], x.shape).reshape(-1, 1)
        f = FormationState(np.full_like(th, 5.0), 0 * th, 0 * th, th, thd_b, 0 * th)
        b = compute_references(st, f, [th0]).bearing.reshape(x.shape)
        seen = np.abs(b) <= u
        # points within 1e-9 rad of an interval end may fall either way
        edge = (np.abs(x - lo[..., None]) < 1e-9) | (np.abs(x - hi[..., None]) < 1e-9)
        assert np.array_equal(inside[~edge], seen[~edge])
        # with the speed limit: in view and the reference's speed (eq. 12, from the references)
        # within it; the inner rows keep one connected piece of that set, the outer ones its hull
        speed = compute_references(st, f, [th0]).v.reshape(x.shape)
        vmax = 0.9
        ok = seen & (speed <= vmax)
        for hull in (False, True):
            lo, hi = RA.fov_rows(v, w, 5.0, th0, u, thd, thd, max_speed=vmax, hull=hull)
            inside = (x >= lo[..., None]) & (x <= hi[..., None])
            edge = (np.abs(x - lo[..., None]) < 1e-9) | (np.abs(x - hi[..., None]) < 1e-9)
            if hull:
                assert np.all(inside[ok & ~edge])  # nothing feasible is left out
            else:
                assert not np.any(inside[~ok & ~edge])  # nothing infeasible is kept
            assert np.mean(ok) < np.mean(seen) and np.mean(inside[ok]) > 0.9  # the limit bites, little is lost


def test_paper_scenario_plan_checked_independently():
    target = paper_ellipse()
    angles = default_formation_angles(5)
    plan, info = _plan(target, [5.0] * 5, angles)
    assert info["moved_robots"] == [2, 3, 4]  # the paper: robots 1 and 2 keep theta_0
    t4 = RA.fine_grid(target.t)
    b = _bearing(target, plan, t4)
    usable = C.effective_fov(BETA, 0.0, 5.0)
    assert np.max(np.abs(b)) <= usable
    f = plan.formation(t4)
    assert np.all(f.theta[:, :2] == angles[:2])
    # bounds, by finite differences of theta alone
    h = np.diff(t4)
    thd_fd = np.diff(f.theta, axis=0) / h[:, None]
    thdd_fd = np.diff(thd_fd, axis=0) / h[1:, None]
    for i in info["moved_robots"]:
        assert np.max(np.abs(thd_fd[:, i])) <= info["thetadot_max"][i] * (1 + 1e-6)
        assert np.max(np.abs(thdd_fd[:, i])) <= info["thetaddot_max"][i] * (1 + 1e-3) + 1e-9
        # C1: thetadot continuous (a jump would show as a finite-difference outlier)
        assert np.max(np.abs(np.diff(thd_fd[:, i]))) <= info["thetaddot_max"][i] * h.max() * 1.01
    # closer to theta_0 than the paper's constant angles (57.36, 102.29, 167.14 deg)
    theta_c = np.radians([57.36, 102.29, 167.14])
    for k, i in enumerate([2, 3, 4]):
        assert np.max(np.abs(f.theta[:, i] - angles[i])) < abs(theta_c[k] - angles[i])


def _circle(kappa: float, v: float = 0.5, duration: float = 2.0, h: float = 0.5) -> TargetMotion:
    t = np.arange(0.0, duration + 1e-9, h)
    return TargetMotion.from_velocity_profile(t, np.full(t.size, v), np.full(t.size, kappa * v))


def _brute_force_exists(target: TargetMotion, d: float, th0: float, u: float, W: float, A: float) -> bool:
    """Every C1 path with thetadot at the knots on the grid A h Z (|.| <= W), steps of at most one
    grid cell (|thetaddot| <= A), the start on a 0.5 deg grid: is one in view at every knot?"""
    t = target.t
    h = float(t[1] - t[0])
    rows = A * h * np.arange(-int(W / (A * h)), int(W / (A * h)) + 1)
    seqs = []
    for start in range(rows.size):
        for steps in itertools.product((-1, 0, 1), repeat=t.size - 1):
            j = start + np.concatenate([[0], np.cumsum(steps)])
            if j.min() >= 0 and j.max() < rows.size:
                seqs.append(rows[j])
    thd = np.array(seqs).T  # (T, S)
    drift = np.concatenate([np.zeros((1, thd.shape[1])), np.cumsum(0.5 * h * (thd[1:] + thd[:-1]), axis=0)])
    x0 = np.radians(np.arange(-30.0, 30.0 + 1e-9, 0.5))
    th = th0 + x0[None, None, :] + drift[:, :, None]  # (T, S, X)
    shape = th.shape
    th = th.reshape(t.size, -1)
    thd_b = np.broadcast_to(thd[:, :, None], shape).reshape(t.size, -1)
    f = FormationState(np.full_like(th, d), 0 * th, 0 * th, th, thd_b, 0 * th)
    b = compute_references(target.evaluate(t), f, np.full(th.shape[1], th0)).bearing
    return bool(np.any(np.all(np.abs(b) <= u, axis=0)))


def test_brute_force_agrees_on_existence():
    d, th0, u = 5.0, default_formation_angles(5)[3], math.radians(12)
    W, A = 0.08, 0.04
    brute, ours, proven = [], [], []
    for kappa in np.linspace(0.05, 0.5, 10):
        target = _circle(kappa)
        brute.append(_brute_force_exists(target, d, th0, u, W, A))
        try:
            plan, _ = RA.plan_reachable(target, target.t, np.array([d]), np.array([th0]), u,
                                        thetadot_max=W, thetaddot_max=A)
            assert np.max(np.abs(_bearing(target, plan, RA.fine_grid(target.t)))) <= u
            ours.append(True)
            proven.append(False)
        except InfeasiblePlanError as e:
            ours.append(False)
            proven.append("not proven" not in str(e))
    brute, ours, proven = map(np.array, (brute, ours, proven))
    assert brute.any() and not brute.all()  # the sweep crosses the threshold
    assert not np.any(brute & proven)  # a proof of infeasibility is never contradicted
    assert np.all(ours >= brute)  # every case the coarse search solves, the propagation solves
    assert np.all(ours | proven)  # and every case is decided
    assert np.array_equal(ours, brute)  # here the two agree on every case


def test_infeasible_names_the_robot_and_the_time():
    target = _circle(0.3, duration=20.0, h=0.1)
    angles = default_formation_angles(5)
    with pytest.raises(InfeasiblePlanError) as e:
        _plan(target, [5.0] * 5, angles, beta=math.radians(15))
    msg = str(e.value)
    assert "empties" in msg and "not proven" not in msg
    assert e.value.robots and e.value.times.size
    r = e.value.robots[0]
    assert f"robot {r + 1}" in msg and f"t = {e.value.times[0]:.2f} s" in msg


def _constant_angles_ok(target, th0, d):
    st = target.evaluate(target.t)
    k = C.signed_curvature(st.v, st.omega)
    _, ok = C.exact_constant_angles([k.min() * d], [k.max() * d], [th0], C.effective_fov(BETA, 0.0, d))
    return bool(ok[0])


def _unicycle_ok(target, plan, max_speed=1.5, max_turn_rate=1.0) -> bool:
    """v_ri and |omega_ri| of the plan's references (eq. 12-13, enclose_env.references) within the
    limits on the grid 4x finer, wherever the same angles held still keep them."""
    tf = RA.fine_grid(target.t)
    st, f = target.evaluate(tf), plan.formation(tf)
    r = compute_references(st, f, plan.formation_angles)
    f.thetadot[:], f.thetaddot[:] = 0.0, 0.0
    held = compute_references(st, f, plan.formation_angles)
    return bool(np.all(r.v <= np.maximum(max_speed, held.v) * (1 + 1e-9))
                and np.all(np.abs(r.omega) <= np.maximum(max_turn_rate, np.abs(held.omega)) * (1 + 1e-9)))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(k=hst.integers(0, 10**6), d0=hst.sampled_from([4.0, 6.0, 8.0]))
def test_never_fails_where_constant_or_variable_angles_succeed(k, d0):
    """The bank's seeded targets (two-sided, left-only and right-only curvature, kappa_max up to
    pi/10 = 0.31 1/m): wherever C (checked exactly per robot) or D (planned per robot, its
    references within the unicycle limits) keeps a robot in view, reachable-angles does too; every
    reachable-angles plan is in view on the grid 4x finer and within the limits."""
    from baselines.strategies import make_plan

    target = bank_target(k, duration=40.0)
    angles = default_formation_angles(5)
    try:
        plan, _ = _plan(target, [d0] * 5, angles)
    except InfeasiblePlanError as e:
        failed = set(e.robots)
    else:
        failed = set()
        b = _bearing(target, plan, RA.fine_grid(target.t))
        assert np.max(np.abs(b)) <= C.effective_fov(BETA, 0.0, d0)
        assert _unicycle_ok(target, plan)
    for i in failed:
        assert not _constant_angles_ok(target, angles[i], d0), (k, d0, i)
        try:
            dplan = make_plan("variable-angles", target, formation_radii=d0, formation_angles=[angles[i]],
                              fov_half_angle=BETA)
        except InfeasiblePlanError:
            continue
        assert not _unicycle_ok(target, dplan), (k, d0, i)  # D's plan exists only beyond the limits


def test_seed_112_robot_5_of_the_harder_bank():
    """A robot that the triangle-inequality bound on thetadot (v_ri <= v_t + d |omega_t + thetadot|)
    declared infeasible, while D has a plan within the limits: the exact speed limit finds it."""
    target = smooth_random(np.random.default_rng(112), duration=60.0, kappa_max=0.3)
    th0 = default_formation_angles(5)[4]
    assert not _constant_angles_ok(target, th0, 5.0)
    plan, info = _plan(target, [5.0], [th0])
    assert info["moved_robots"] == [0]
    assert np.max(np.abs(_bearing(target, plan, RA.fine_grid(target.t)))) <= BETA
    assert _unicycle_ok(target, plan)


def test_registered_plan_is_c2_and_writes_the_npz_format():
    """Through make_plan: thetaddot continuous (finite differences of thetadot on the 4x grid have
    no jumps), the plan's own derivatives match finite differences of theta, and plan_arrays gives
    the NPZ content of every strategy."""
    from baselines.plan_io import plan_arrays
    from baselines.strategies import ONLINE, STRATEGIES, make_plan

    assert "reachable-angles" in STRATEGIES and not ONLINE["reachable-angles"]
    target = paper_ellipse(duration=100.0)
    angles = default_formation_angles(5)
    plan = make_plan("reachable-angles", target, formation_radii=5.0, formation_angles=angles, fov_half_angle=BETA)
    assert plan.meta["min_fov_margin"] >= 0 and plan.meta["strategy"] == "reachable-angles"
    t4 = RA.fine_grid(target.t)
    f = plan.formation(t4)
    dt = float(t4[1] - t4[0])
    for i in plan.meta["moved_robots"]:
        A = plan.meta["thetaddot_max"][i]
        assert plan.meta["smoothing_s"][i] > 0
        thd_c = (f.theta[2:, i] - f.theta[:-2, i]) / (2 * dt)
        assert np.max(np.abs(thd_c - f.thetadot[1:-1, i])) <= A * dt
        thdd_c = (f.thetadot[2:, i] - f.thetadot[:-2, i]) / (2 * dt)
        assert np.max(np.abs(thdd_c - f.thetaddot[1:-1, i])) <= 2 * A * dt / plan.meta["smoothing_s"][i] + 1e-9
        # continuous thetaddot: steps between fine samples bounded by the slope 2 A / s
        assert np.max(np.abs(np.diff(f.thetaddot[:, i]))) <= 2 * A * dt / plan.meta["smoothing_s"][i] * (1 + 1e-6)
    arrays = plan_arrays(plan, target)
    assert set(arrays) >= {"t", "target", "ref_pose", "ref_vel", "d", "theta", "bearing", "meta"}
    assert np.all(np.isfinite(arrays["ref_vel"])) and np.all(np.abs(arrays["bearing"]) <= BETA)
