"""Expert policies closed loop: 100 % time-in-FOV on the paper scenario and on random targets,
recovery from perturbed starts, observation-only inputs, the FOV-edge margin."""

import math

import numpy as np
import pytest

from baselines.constraints import InfeasiblePlanError
from baselines.expert import (
    DEFAULT_FOV_MARGIN,
    ExpertPolicy,
    expert_action,
    make_expert,
    start_on_plan,
)
from baselines.policy_spec import make_analytic_policy as make_policy
from baselines.strategies import STRATEGIES
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_DIM, EncloseCore
from enclose_env.rollout import rollout

SHORT = 1000  # 100 s: the ellipse's first curvature peak (t = 50 s) and the flat part after it


def _available(strategy):
    try:
        core = EncloseCore(EnvConfig(horizon=10), 1)
        core.reset(seeds=0)
        make_expert(strategy).reset(core)
    except NotImplementedError:
        return False
    return True


ALL = ["rigid"] + [s for s in STRATEGIES if _available(s)]
PLANNED = [s for s in ALL if s != "rigid"]


@pytest.mark.parametrize("strategy", PLANNED)
def test_paper_scenario_full_episode_in_fov(strategy):
    core = EncloseCore(EnvConfig(), 1)
    rec = rollout(core, make_expert(strategy), 0, start=start_on_plan)
    assert rec["in_fov"].all(), f"{strategy}: out of view at {np.argwhere(~rec['in_fov'])[:3]}"
    assert rec["fov_margin"].min() >= 0.0
    assert np.abs(rec["actions"]).max() <= 1.0


def test_rigid_expert_reproduces_fig3_fov_loss():
    # the rigid formation (no FOV handling) loses the target around the curvature peaks (Fig. 3)
    core = EncloseCore(EnvConfig(horizon=SHORT), 1)
    rec = rollout(core, make_expert("rigid"), 0)
    frac = rec["in_fov"][:, 0].mean(axis=0)
    assert frac.min() < 0.95 and frac.max() == 1.0
    assert rec["slot_distance"].max() < 1e-2  # it still holds the formation


@pytest.mark.parametrize("strategy", PLANNED)
def test_recovers_from_seeded_start_perturbation(strategy):
    core = EncloseCore(EnvConfig(horizon=SHORT), 1)
    pol = make_expert(strategy)
    core.reset(seeds=5)
    pol.reset(core)
    rng = np.random.default_rng(5)
    pert = np.concatenate([rng.normal(0, 0.3, (1, 5, 2)), rng.normal(0, 0.1, (1, 5, 1))], axis=-1)
    obs, info = start_on_plan(core, pol, pert)
    ref_pose = np.stack([pol.plans[0].references(core.target_motion(0), np.array([k * core.dt])).pose[0] for k in (200, 999)])
    errs = []
    for k in range(SHORT):
        act, _ = pol.predict(obs.reshape(5, -1))
        obs, _, _, _, info = core.step(act.reshape(1, 5, 2))
        if k + 1 in (200, 999):
            errs.append(np.hypot(*(core.robots[0, :, :2] - ref_pose[len(errs), :, :2]).T))
        if k + 1 >= 300:  # stated bound: back in every FOV after 30 s and stays
            assert info["in_fov"].all(), f"{strategy}: out of view at step {k + 1}"
    assert errs[0].max() < 0.05  # below 5 cm from its reference after 20 s
    assert errs[1].max() < 1e-3  # below 1 mm after 100 s


@pytest.mark.parametrize("strategy", PLANNED)
def test_random_bounded_curvature_targets(strategy):
    feasible = 0
    for seed in (11, 12, 13):
        core = EncloseCore(EnvConfig(target="random", horizon=SHORT, random_kappa_max=0.1), 1)
        pol = make_expert(strategy)
        core.reset(seeds=seed)
        try:
            pol.reset(core)
        except InfeasiblePlanError:
            continue
        feasible += 1
        obs, info = start_on_plan(core, pol)
        for _ in range(SHORT):
            act, _ = pol.predict(obs.reshape(5, -1))
            obs, _, _, _, info = core.step(act.reshape(1, 5, 2))
            assert info["in_fov"].all(), f"{strategy}, seed {seed}: target out of view"
    assert feasible >= 1


def test_fov_edge_margin():
    # constant-angles sits on the FOV edge at the curvature peak: planned on the edge (margin 0) the
    # closed loop ends within the stated tolerance of 1e-3 deg of it, on either side (measured -3e-5
    # deg: time-stepping can cross by a hair); the default 0.25 deg margin keeps it well inside.
    core = EncloseCore(EnvConfig(horizon=SHORT), 1)
    edge = rollout(core, make_expert("constant-angles", fov_margin=0.0), 0, start=start_on_plan)
    m0 = math.degrees(edge["fov_margin"].min())
    assert abs(m0) < 1e-3
    safe = rollout(core, make_expert("constant-angles"), 0, start=start_on_plan)
    assert math.degrees(safe["fov_margin"].min()) > 0.2
    assert math.isclose(DEFAULT_FOV_MARGIN, math.radians(0.25))


def test_uses_only_the_observation():
    # moving the true robot state without changing the observation must not change the action
    core = EncloseCore(EnvConfig(horizon=50), 1)
    pol = make_expert("constant-scale")
    obs, _ = core.reset(seeds=1)
    pol.reset(core)
    a1, _ = pol.predict(obs.reshape(5, -1))
    core.robots[:] += 3.0
    a2, _ = pol.predict(obs.reshape(5, -1))
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (5, 2) and a1.dtype == np.float32 and np.abs(a1).max() <= 1


def test_batched_equals_single_and_expert_action():
    cfg = EnvConfig(target="random", horizon=100, init_position_noise=0.2)
    single = []
    for b in range(2):
        c = EncloseCore(cfg, 1)
        single.append(rollout(c, make_expert("constant-scale"), 7 + b)["poses"][:, 0])
    core = EncloseCore(cfg, 2)
    pol = make_policy("expert:constant-scale")
    batched = rollout(core, pol, 7)["poses"]
    np.testing.assert_array_equal(batched[:, 0], single[0])
    np.testing.assert_array_equal(batched[:, 1], single[1])
    obs, _ = core.reset(seeds=7)
    pol.reset(core)
    act = expert_action(core, pol, obs)
    assert act.shape == (2, 5, 2)


def test_closed_loop_with_estimated_velocities():
    # no noise, velocities estimated by each robot's filter: still 100 % in view after the filter settles
    core = EncloseCore(EnvConfig(horizon=SHORT, velocity_source="estimated"), 1)
    rec = rollout(core, make_expert("constant-angles"), 0, start=start_on_plan)
    assert rec["in_fov"][20:].all()


def test_bad_input():
    with pytest.raises(ValueError, match="strategy"):
        make_expert("nonsense")
    with pytest.raises(ValueError, match="fov_margin"):
        ExpertPolicy("rigid", fov_margin=-1.0)
    core = EncloseCore(EnvConfig(horizon=10), 1)
    pol = make_expert("rigid")
    with pytest.raises(RuntimeError, match="reset"):
        pol.predict(np.zeros((5, OBS_DIM)))
    core.reset(seeds=0)
    pol.reset(core)
    with pytest.raises(ValueError, match="observation"):
        pol.predict(np.zeros((4, OBS_DIM)))


def test_open_loop_feed_forward_does_not_drift():
    # without feedback the expert's feed-forward alone (mid-step references from the observed
    # velocities and their derivatives) must hold the rigid formation: < 1 mm after 200 s
    core = EncloseCore(EnvConfig(), 1)
    rec = rollout(core, make_expert("rigid", feedback=False), 0)
    assert rec["slot_distance"].max() < 1e-3


def _partial_reset_matches_fresh_env(cfg, strategy, warm_steps):
    """Run a 2-env batch for ``warm_steps``, reset env 1 alone with seed 7, and return its next 30
    poses next to those of a fresh single env with seed 7 (they must be equal bit for bit)."""
    core = EncloseCore(cfg, 2)
    pol = make_expert(strategy)
    obs, _ = core.reset(seeds=[1, 2])
    pol.reset(core)
    for _ in range(warm_steps):
        act, _ = pol.predict(obs.reshape(10, -1))
        obs, *_ = core.step(act.reshape(2, 5, 2))
    mask = np.array([False, True])
    obs, _ = core.reset(seeds=[None, 7], env_mask=mask)
    pol.reset(core, mask)
    got = []
    for _ in range(30):
        act, _ = pol.predict(obs.reshape(10, -1))
        obs, *_ = core.step(act.reshape(2, 5, 2))
        got.append(core.robots[1].copy())
    ref = rollout(EncloseCore(cfg, 1), make_expert(strategy), 7, steps=30)["poses"][1:, 0]
    return np.array(got), ref


def test_partial_reset_rebuilds_only_that_env():
    got, ref = _partial_reset_matches_fresh_env(
        EnvConfig(target="random", horizon=60, random_kappa_max=0.1), "variable-scale", 30
    )
    np.testing.assert_array_equal(got, ref)


def _slalom_csv(path, sign):
    """A slalom that turns one way only: kappa_t in sign * [0.020, 0.148] 1/m, 200 s."""
    t = np.arange(0.0, 200.0 + 1e-9, 0.1)
    v = 0.5 + 0.1 * np.sin(2 * np.pi * t / 50)
    kappa = sign * (0.084 - 0.064 * np.sin(2 * np.pi * t / 40))
    np.savetxt(path, np.c_[t, v, v * kappa], delimiter=",", header="t,v,omega", comments="", fmt="%.12g")
    return str(path)


@pytest.mark.parametrize("sign", [-1.0, 1.0], ids=["right-turning", "left-turning"])
def test_one_sided_curvature_keeps_its_signed_range(tmp_path, sign):
    # a target that turns one way only: the online strategies plan from [min kappa, max kappa], not
    # from [-max |kappa|, max |kappa|]; the symmetric range has no constant angles at all here
    from baselines.strategies import make_plan
    from enclose_env.target import from_csv

    path = _slalom_csv(tmp_path / "slalom.csv", sign)
    cfg = EnvConfig(target="csv", target_csv=path)
    geo = dict(formation_radii=cfg.radii, formation_angles=cfg.angles, fov_half_angle=cfg.fov_half_angle,
               fov_margin=DEFAULT_FOV_MARGIN)
    with pytest.raises(InfeasiblePlanError):
        make_plan("constant-angles", None, kappa_min=-0.148, kappa_max=0.148, **geo)
    offline = make_plan("constant-angles", from_csv(path), **geo)  # what `enclose plan` finds
    for strategy in ("constant-angles", "constant-scale"):
        core = EncloseCore(cfg, 1)
        pol = make_expert(strategy)
        rec = rollout(core, pol, 0, start=start_on_plan)
        assert rec["in_fov"].all(), f"{strategy}: out of view at {np.argwhere(~rec['in_fov'])[:3]}"
        if strategy == "constant-angles":
            np.testing.assert_allclose(pol.plans[0].meta["theta_c"], offline.meta["theta_c"], atol=1e-12)
            # the turn's own side: the mirrored target gets the mirrored angles (robot i <-> N + 1 - i)
            mirror = make_plan("constant-angles", from_csv(_slalom_csv(tmp_path / "m.csv", -sign)), **geo)
            np.testing.assert_allclose(np.sort(wrap(np.array(mirror.meta["theta_c"]))),
                                       np.sort(wrap(-np.array(offline.meta["theta_c"]))), atol=1e-9)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("strategy", ["constant-angles", "variable-scale"])
def test_delay_compensation_keeps_the_target_in_view_under_latency(strategy):
    # 1.5 s of latency on every measurement (15 steps at dt = 0.1 s): tracked as if current, the
    # loop goes unstable (it does from 7 steps on); compensated, every robot keeps the target in view
    cfg = EnvConfig(latency_steps=15, horizon=SHORT)
    on = rollout(EncloseCore(cfg, 1), make_expert(strategy), 0, start=start_on_plan)
    off = rollout(EncloseCore(cfg, 1), make_expert(strategy, delay_compensation=False), 0, start=start_on_plan)
    assert on["in_fov"].all(), f"{strategy}: out of view at {np.argwhere(~on['in_fov'])[:3]}"
    assert off["in_fov"].mean() < 0.6
    # without latency the switch changes nothing
    cfg0 = EnvConfig(horizon=100)
    a = rollout(EncloseCore(cfg0, 1), make_expert(strategy), 0, start=start_on_plan)["poses"]
    b = rollout(EncloseCore(cfg0, 1), make_expert(strategy, delay_compensation=False), 0, start=start_on_plan)["poses"]
    np.testing.assert_array_equal(a, b)


def test_delay_compensation_history_restarts_with_a_partial_reset():
    # an env reset mid-run must not reuse the commands of its previous episode: it behaves exactly as
    # a fresh single env with the same seed
    got, ref = _partial_reset_matches_fresh_env(
        EnvConfig(target="random", horizon=80, random_kappa_max=0.1, latency_steps=8), "constant-scale", 40
    )
    np.testing.assert_array_equal(got, ref)


def test_auto_fov_margin_rule():
    from baselines.expert import AUTO_MARGIN_K, auto_fov_margin, noise_sigma, resolve_fov_margin

    cfg = EnvConfig()
    assert auto_fov_margin(cfg) == DEFAULT_FOV_MARGIN  # no noise: the default margin
    b2 = cfg.replace(bearing_noise_std=math.radians(2.0))
    assert math.isclose(auto_fov_margin(b2), DEFAULT_FOV_MARGIN + AUTO_MARGIN_K * math.radians(2.0))
    # a range error of 0.1 m seen across the 5 m slot is an angle of 0.02 rad, added in quadrature
    br = b2.replace(range_noise_std=0.1)
    assert math.isclose(noise_sigma(br), math.hypot(math.radians(2.0), 0.1 / 5.0))
    assert auto_fov_margin(br) > auto_fov_margin(b2)
    assert auto_fov_margin(cfg.replace(bearing_noise_std=1.0)) == 0.5 * cfg.fov_half_angle  # capped
    assert resolve_fov_margin("auto", b2) == auto_fov_margin(b2)
    # the strategy that follows the FOV edge for long stretches gets twice the multiple
    assert math.isclose(resolve_fov_margin("auto", b2, "reachable-angles"), DEFAULT_FOV_MARGIN + 2 * math.radians(2.0))
    assert math.isclose(resolve_fov_margin("1.5", cfg), math.radians(1.5))
    for bad in ("x", "-1", "30", "nan"):
        with pytest.raises(ValueError, match="fov_margin"):
            resolve_fov_margin(bad, cfg)


def test_auto_margin_keeps_the_target_in_view_under_bearing_noise():
    # 2 deg of bearing noise (on the bearing and the relative heading): the default 0.25 deg margin
    # loses the target about 0.7 % of the time, the auto margin keeps >= 99.9 %
    from baselines.expert import auto_fov_margin

    cfg = EnvConfig(bearing_noise_std=math.radians(2.0))
    fracs = {}
    for name, margin in (("default", DEFAULT_FOV_MARGIN), ("auto", auto_fov_margin(cfg))):
        rec = rollout(EncloseCore(cfg, 2), make_expert("constant-angles", fov_margin=margin), 0, start=start_on_plan)
        fracs[name] = rec["in_fov"].mean()
    assert fracs["default"] < 0.999 <= fracs["auto"], fracs


def test_smoothing_averages_noisy_measurements_and_changes_nothing_without_noise():
    # with bearing noise the expert's estimate of the target's position in its frame (the measurement
    # corrected against the propagated estimate by the gain) is closer to the truth than the raw
    # measurement; without noise the gain is never used
    cfg = EnvConfig(bearing_noise_std=math.radians(2.0), horizon=300)
    errs = {}
    for gain in (1.0, 0.1):
        core = EncloseCore(cfg, 1)
        pol = make_expert("constant-scale", smoothing=gain)
        inner, seen = pol.estimate.dead_reckon, []

        def spy(obs, k, fx, fy, rel, vt, wt, inner=inner, seen=seen, core=core):
            ex, ey, _ = inner(obs, k, fx, fy, rel, vt, wt)
            r, t = core.robots[0], core.target_state()[0]
            c, s = np.cos(r[:, 2]), np.sin(r[:, 2])
            dx, dy = t[0] - r[:, 0], t[1] - r[:, 1]
            seen.append(np.hypot(ex[0] - (c * dx + s * dy), ey[0] - (-s * dx + c * dy)))
            return ex, ey, _

        pol.estimate.dead_reckon = spy
        rollout(core, pol, 0, start=start_on_plan)
        errs[gain] = float(np.sqrt(np.mean(np.square(seen[50:]))))
    assert errs[0.1] < 0.5 * errs[1.0], errs
    clean = EnvConfig(horizon=100)
    a = rollout(EncloseCore(clean, 1), make_expert("constant-angles"), 0, start=start_on_plan)["poses"]
    b = rollout(EncloseCore(clean, 1), make_expert("constant-angles", smoothing=1.0), 0, start=start_on_plan)["poses"]
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="smoothing"):
        make_expert("rigid", smoothing=0.0)


@pytest.mark.parametrize("latency", [1, 4])
def test_dead_reckoning_under_latency_matches_a_brute_force_replay(latency):
    """Camera sensing, latency L, a target at constant (v_t, omega_t) (its extrapolation is then
    exact): robot 1 is forced to spin away for 15 steps and loses the target. At every step the
    expert's present estimate of the target's pose in its frame (dead reckoning, then the latency
    window replayed) must equal the brute-force replay: every applied command integrated one step at
    a time from the start pose (enclose_env.dynamics), against the target's own motion."""
    import baselines.experts.estimate as E
    from enclose_env.dynamics import unicycle_step

    cfg = EnvConfig(target="circle", latency_steps=latency, horizon=120)
    core = EncloseCore(cfg, 1)
    pol = make_expert("constant-scale")
    core.reset(seeds=0)
    pol.reset(core)
    obs, info = start_on_plan(core, pol)
    motion = core.target_motion(0)
    pose = core.robots[0].copy()  # (N, 3): the brute-force replay starts here
    estimates, inner = [], E.compensate

    def spy(*a, **kw):
        out = inner(*a, **kw)
        estimates.append(np.stack([out[0][0], out[1][0], out[2][0]], axis=-1))  # (N, 3)
        return out

    errs, unseen = [], 0
    try:
        E.compensate = spy
        for k in range(90):
            act = np.array(pol.predict(obs.reshape(-1, obs.shape[-1]))[0], dtype=float).reshape(1, core.N, 2)
            tg = motion.evaluate(np.array([k * core.dt]))
            c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
            dx, dy = tg.x[0] - pose[:, 0], tg.y[0] - pose[:, 1]
            truth = np.stack([c * dx + s * dy, -s * dx + c * dy, tg.phi[0] - pose[:, 2]], axis=-1)
            est = estimates[-1]
            errs.append(max(np.max(np.hypot(*(est[:, :2] - truth[:, :2]).T)),
                            np.max(np.abs(np.angle(np.exp(1j * (est[:, 2] - truth[:, 2])))))))
            if 30 <= k < 45:
                act[0, 0] = [0.2, 1.0]  # spin away from the target
            obs, _, _, _, info = core.step(act)
            unseen += not info["in_fov"][0, 0]
            applied = core.last_action[0] * core.speed_scale  # (N, 2) after clipping, SI units
            pose = np.stack(unicycle_step(pose[:, 0], pose[:, 1], pose[:, 2], applied[:, 0], applied[:, 1], core.dt), -1)
    finally:
        E.compensate = inner
    assert unseen >= 8  # the replay ran through a stretch without measurements
    assert max(errs) < 1e-5, (int(np.argmax(errs)), max(errs))


def test_estimated_velocities_are_held_inside_the_a_priori_ranges():
    """With estimated velocities the filter starts from zero velocities and predicts blind through a
    dropout; its turn rate is held in [kappa_min v_t, kappa_max v_t] of the paper ellipse's signed
    curvature range (widened by 10 %), omegadot_t zeroed where that bites. Closed loop with camera
    sensing, 1 deg bearing and 0.1 m range noise: without the gate robot 3 lost the target at
    t = 0.8 s (the unsettled filter's omega_t = -0.13 rad/s against the true 0.016) and never saw it
    again in the first 30 s; with it every robot keeps it over the first 30 s."""
    cfg = EnvConfig(velocity_source="estimated", bearing_noise_std=math.radians(1.0), range_noise_std=0.1,
                    horizon=300)
    core = EncloseCore(cfg, 1)
    pol = make_expert("constant-angles", fov_margin=math.radians(1.77))
    core.reset(seeds=0)
    pol.reset(core)
    kmin, kmax = pol.estimate.bounds[0, 0], pol.estimate.bounds[0, 1]
    tm = core.target_motion(0)
    kap = tm.omega / tm.v
    assert kmin < kap.min() and kmax > kap.max() and kmax - kmin < 1.5 * (kap.max() - kap.min())
    v = np.full((1, core.N), 0.8)
    vt, wt, vdt, wdt = pol.estimate.gate(v, np.array([[-0.13, 0.03, 0.5, 0.02, 0.1]]), v * 0,
                                         np.full((1, core.N), 0.3))
    assert np.allclose(wt, np.clip([[-0.13, 0.03, 0.5, 0.02, 0.1]], kmin * 0.8, kmax * 0.8))
    assert wdt[0, 0] == 0 and wdt[0, 2] == 0 and wdt[0, 1] == min(0.3, pol.estimate.bounds[0, 4])
    rec = rollout(core, pol, 0, start=start_on_plan)
    assert rec["in_fov"].mean(axis=0).min() == 1.0
