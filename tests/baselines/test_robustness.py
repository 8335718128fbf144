"""Robustness study (Fig. 9-10): determinism, worker independence, the paper's trends, CLI."""

import csv
import math

import numpy as np
import pytest

from baselines import robustness as R

SCALE2 = ("constant-scale", "variable-scale")


@pytest.fixture(scope="module")
def sweep():
    return R.noise_sweep(("constant-scale", "variable-scale", "constant-angles"), sigmas=(0, 4, 8), reps=4, seed=3, workers=1)


def test_noise_sweep_deterministic_and_worker_independent(sweep):
    again = R.noise_sweep(("constant-scale", "variable-scale", "constant-angles"), sigmas=(0, 4, 8), reps=4, seed=3, workers=2)
    assert again == sweep
    other = R.noise_sweep(("constant-scale",), sigmas=(4,), reps=4, seed=4, workers=1)
    mine = [r for r in sweep if r["strategy"] == "constant-scale" and r["sigma"] == 4]
    assert [r["min_margin_deg"] for r in other] != [r["min_margin_deg"] for r in mine]  # the seed matters


def test_noise_trends_match_the_paper(sweep):
    summ = R.summarize_noise(sweep)
    for s in ("constant-scale", "variable-scale", "constant-angles"):
        ideal = [summ[(s, "ideal-plan", sig)] for sig in (0, 4, 8)]
        # sigma = 0: on or inside the edge; ideal-data plans violate the FOV under noise, more with more noise
        assert ideal[0]["worst_margin_deg"] > -1e-6
        assert ideal[1]["in_view"] == 0.0 and ideal[2]["in_view"] == 0.0
        assert ideal[0]["median_margin_deg"] > ideal[1]["median_margin_deg"] > ideal[2]["median_margin_deg"]
        noisy = [summ[(s, "noisy-plan", sig)] for sig in (0, 4, 8)]
        # planning with the noisy data is more conservative: the parameter moves more with more noise
        assert noisy[0]["median_change"] == 0.0
        assert 0 < noisy[1]["median_change"] < noisy[2]["median_change"]
    # Fig. 9(a): the constant scale shrinks with noise (d_c(0) - d_c(sigma) > 0), so its margin grows
    a = [summ[("constant-scale", "noisy-plan", sig)] for sig in (0, 4, 8)]
    assert a[0]["median_margin_deg"] < a[1]["median_margin_deg"] < a[2]["median_margin_deg"]


def test_noisy_data_change_is_checked_by_hand():
    # independent check of one repetition: a robot at angle theta on a rigid formation of scale d around
    # a target of curvature kappa heads along (1 - rho sin theta, rho cos theta), rho = d kappa, so the
    # worst |beta| over theta is arcsin(rho): d_c = sin(beta) / kappa_t_max (eq. 22; 10/pi on the ellipse)
    rows = R.noise_sweep(("constant-scale",), sigmas=(0, 10), reps=1, seed=0, workers=1)
    cfg = R.paper_config()
    tm0 = R.paper_ellipse()
    rng = np.random.default_rng(np.random.SeedSequence([0, 1, 0]))
    noisy = tm0.with_noise(rng, 10 / 1e3, 10 / 1e4)
    # the plan covers the noisy profile's curvature between its knots too (its C1 interpolation):
    # brute force on a grid 50 times finer than the knots
    fine = np.linspace(noisy.t[0], noisy.t[-1], 50 * (noisy.t.size - 1) + 1)
    def d_c(motion):
        v, w = motion.velocities(fine)
        return math.sin(cfg.fov_half_angle) / float(np.max(np.abs(w / v)))

    d0, dn = d_c(tm0), d_c(noisy)
    assert math.isclose(d0, 10 / math.pi, rel_tol=1e-6)
    row = next(r for r in rows if r["sigma"] == 10 and r["row"] == "noisy-plan")
    assert math.isclose(row["change"], d0 - dn, rel_tol=1e-4)  # 20 um: the grid misses a hair of the peak


def test_fov_margin_shifts_the_margins():
    base = R.noise_sweep(("constant-angles",), sigmas=(0,), reps=1, workers=1)
    safe = R.noise_sweep(("constant-angles",), sigmas=(0,), reps=1, workers=1, fov_margin=math.radians(2.0))
    b = next(r["min_margin_deg"] for r in base if r["row"] == "ideal-plan")
    s = next(r["min_margin_deg"] for r in safe if r["row"] == "ideal-plan")
    assert math.isclose(s - b, 2.0, abs_tol=1e-6)
    with pytest.raises(ValueError, match="fov_margin"):
        R.noise_sweep(("constant-angles",), sigmas=(0,), reps=1, fov_margin=-0.1)


def test_margin_search_finds_the_margin_that_keeps_the_target_in_view(sweep):
    search = R.margin_search(("constant-scale",), sigmas=(0, 4), reps=4, seed=3, grid_deg=(0.0, 0.5, 1.0, 2.0, 4.0), workers=1)
    table = R.required_margin_table(search)
    need = {r["sigma"]: r for r in search if r["in_view"] == 1.0}
    first = {sig: min(r["fov_margin_deg"] for r in search if r["sigma"] == sig and r["in_view"] == 1.0) for sig in (0, 4)}
    assert first[0] == 0.0 and first[4] > 0.0 and need
    # confirm through the other code path: the Fig. 9 sweep planned with that margin keeps every repetition in view
    again = R.noise_sweep(("constant-scale",), sigmas=(0, 4), reps=4, seed=3, workers=1, fov_margin=math.radians(first[4]))
    assert R.summarize_noise(again)[("constant-scale", "ideal-plan", 4.0)]["in_view"] == 1.0
    text = R.margin_report(sweep, 0.0, search)
    assert "## ideal-plan" in text and "## noisy-plan" in text and "0% in view" in text
    assert f"| 4 | {first[4]:g} (" in text and table in text


@pytest.mark.slow
def test_delay_trends_and_determinism():
    res = R.delay_sweep(SCALE2, taus=(0.0, 5.0, 10.0), workers=1, modes=("closed-loop",))
    again = R.delay_sweep(SCALE2, taus=(0.0, 5.0, 10.0), workers=2, modes=("closed-loop",))
    for a, b in zip(res, again):
        assert a["max_abs_beta_deg"] == b["max_abs_beta_deg"]
        np.testing.assert_array_equal(a["diffs"][2], b["diffs"][2])
    for r in res:
        assert np.all(r["diffs"][0] == 0.0)  # tau = 0 is the reference
        iqr = [np.subtract(*np.percentile(d, [75, 25])) for d in r["diffs"]]
        assert iqr[0] < iqr[1] < iqr[2]  # beta_ri(tau) drifts further from beta_ri(0) as tau grows
        m = r["max_abs_beta_deg"]
        assert m[0] <= 30.01 and m[0] < m[1] < m[2] and m[2] > 30.0  # and the target leaves the FOV
        assert r["time_in_fov"][2] < r["time_in_fov"][0]


def test_csv_written_atomically(tmp_path, sweep):
    p = R.write_csv(tmp_path / "x.csv", sweep, R.NOISE_FIELDS)
    with open(p) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(sweep) and rows[0].keys() == set(R.NOISE_FIELDS)
    assert not [f for f in tmp_path.iterdir() if f.name.endswith(".tmp")]
    assert all(v not in ("nan", "inf") for r in rows for v in r.values())












def test_fig9_progress_counts_every_task(tmp_path):
    from baselines.figures.robustness import run_noise

    calls = []
    grid = (0.0, 1.0)
    run_noise(tmp_path, reps=2, workers=1, strategies=("constant-scale",), sigmas=(0, 1), progress=calls.append,
              margin_grid_deg=grid)
    assert len(calls) == R.noise_task_count((0, 1), 2, grid, ("constant-scale",))


def test_strategies_batched_in_one_core_run_as_they_would_alone():
    """Fig. 10 and the latency study step every strategy in one batched core: env b must run exactly
    as strategy b's expert alone on its own core (bit for bit)."""
    import math

    from baselines.closed_loop import latency_task

    cfg = R.paper_config().replace(horizon=150)
    pair = ("constant-scale", "variable-angles")
    both = latency_task(pair, 1.0, "on", cfg)
    assert both == [latency_task(s, 1.0, "on", cfg) for s in pair]
    margin = math.radians(0.25)
    for mode in R.DELAY_MODES:
        together = R.delay_task(pair, (0.0, 2.0), margin, cfg, mode)
        for res, s in zip(together, pair, strict=True):
            alone = R.delay_task(s, (0.0, 2.0), margin, cfg, mode)
            assert res["strategy"] == s and res["max_abs_beta_deg"] == alone["max_abs_beta_deg"]
            assert res["time_in_fov"] == alone["time_in_fov"]
            for a, b in zip(res["diffs"], alone["diffs"], strict=True):
                np.testing.assert_array_equal(a, b)


def test_bearings_in_chunks_equal_one_call_on_the_stacked_arrays():
    from enclose_env.references import FormationState, compute_references

    cfg = R.paper_config()
    tm0 = R.paper_ellipse(dt=cfg.dt, duration=cfg.duration)
    motions = R.noisy_motions(tm0, 3, 3.0, 11, 0)
    f = FormationState(*R._ideal_formation("variable-scale", 0.0, cfg)[2])
    K = tm0.t.size
    stacked = compute_references(R._stack_state([m.knots_state() for m in motions]), R._tile_formation(f, 11),
                                 cfg.angles).bearing.reshape(11, K, -1)
    np.testing.assert_array_equal(R._bearings(R._rows_state([m.knots_state() for m in motions]), f, cfg.angles),
                                  stacked)
    fs = FormationState(*(np.stack([x] * 11) for x in f))  # 11 formations against one profile
    one = compute_references(R._stack_state([tm0.knots_state()] * 11), R._tile_formation(f, 11),
                             cfg.angles).bearing.reshape(11, K, -1)
    np.testing.assert_array_equal(R._bearings(tm0.knots_state(), fs, cfg.angles), one)
