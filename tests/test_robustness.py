"""Robustness study (Fig. 9-10): determinism, worker independence, the paper's trends, CLI."""

import csv
import math

import numpy as np
import pytest
from click.testing import CliRunner

from baselines import robustness as R
from enclose_cli.robustness import reproduce, robustness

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


def test_cli_noise_delay_and_bad_input(tmp_path):
    run = CliRunner().invoke
    res = run(robustness, ["noise", "--out", str(tmp_path), "--reps", "2", "--sigma-max", "1",
                           "--strategy", "constant-scale", "--workers", "1", "--fov-margin-deg", "0.5"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fig9_noise.png").stat().st_size > 0 and (tmp_path / "fig9_margins.md").exists()
    res = run(robustness, ["delay", "--out", str(tmp_path), "--tau-max", "1", "--strategy", "constant-angles",
                           "--workers", "1", "--mode", "closed-loop"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fig10_delay.csv").exists()
    res = run(robustness, ["noise", "--out", str(tmp_path), "--fov-margin-deg", "-1", "--reps", "1"])
    assert res.exit_code == 2 and "fov_margin" in res.output
    res = run(robustness, ["noise", "--out", str(tmp_path), "--reps", "0"])
    assert res.exit_code == 2


def test_reproduce_quick(tmp_path):
    res = CliRunner().invoke(reproduce, [str(tmp_path), "--quick", "--workers", "1"])
    assert res.exit_code == 0, res.output
    index = (tmp_path / "index.md").read_text()
    for name in ("fig3_rigid.png", "fig9_noise.png", "fig10_delay.png", "latency.png", "scenario_corridor.png"):
        assert (tmp_path / name).stat().st_size > 10_000
        assert name in index


def test_infeasible_margin_is_reported_not_fatal(tmp_path):
    rows = R.noise_sweep(("constant-angles",), sigmas=(0, 2), reps=2, workers=1, fov_margin=math.radians(10.0))
    assert rows and all(r["feasible"] == 0 and r["min_margin_deg"] == "" for r in rows)
    assert "infeasible" in R.margin_report(rows, 10.0)
    res = CliRunner().invoke(robustness, ["noise", "--out", str(tmp_path), "--reps", "1", "--sigma-max", "0",
                                          "--strategy", "constant-scale", "--workers", "1", "--margin-grid", "none"])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "fig9_margin_search.csv").exists()
    res = CliRunner().invoke(robustness, ["noise", "--out", str(tmp_path), "--margin-grid", "a,b"])
    assert res.exit_code == 2 and "margin_grid" in res.output


def test_latency_sweep_compensation_and_cli(tmp_path):
    from baselines.closed_loop import LATENCY_FIELDS, latency_sweep

    rows = latency_sweep(("constant-scale",), latencies=(1.0,), workers=1)
    arm = {r["compensation"]: r for r in rows}
    assert set(arm) == {"off", "on"} and all(r["latency_steps"] == 10 for r in rows)
    assert arm["on"]["time_in_fov"] == 1.0 and arm["on"]["max_abs_bearing_deg"] < 30.0
    assert arm["off"]["time_in_fov"] < 0.7  # unstable without compensation at 10 steps
    res = CliRunner().invoke(robustness, ["latency", "--out", str(tmp_path), "--strategy", "constant-scale",
                                          "--latency", "1", "--workers", "2"])
    assert res.exit_code == 0, res.output
    with open(tmp_path / "latency.csv") as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == list(LATENCY_FIELDS) and len(got) == 2
    # results do not depend on the worker count
    assert [g["time_in_fov"] for g in got] == [f"{r['time_in_fov']:.9g}" for r in rows]
    assert (tmp_path / "latency.png").stat().st_size > 10_000 and "compensation on" in (tmp_path / "latency.md").read_text()
    res = CliRunner().invoke(robustness, ["latency", "--out", str(tmp_path), "--latency", "-1"])
    assert res.exit_code == 2 and "latency" in res.output


def test_fov_margin_auto_in_plan_and_simulate():
    from enclose_cli.plan import plan
    from enclose_cli.simulate import simulate

    run = CliRunner().invoke
    res = run(plan, ["--strategy", "constant-scale", "--fov-margin", "auto", "--bearing-noise-deg", "2"])
    assert res.exit_code == 0, res.output
    assert "margin of 2.2500 deg, auto" in res.output
    res = run(plan, ["--fov-margin", "nope"])
    assert res.exit_code == 2 and "fov_margin" in res.output
    res = run(simulate, ["--policy", "expert:constant-angles", "--bearing-noise-deg", "2", "--fov-margin", "auto",
                         "--horizon", "600", "--json", "--no-progress"])
    assert res.exit_code == 0, res.output
    res = run(simulate, ["--policy", "expert:constant-angles", "--fov-margin", "31", "--no-progress"])
    assert res.exit_code == 2 and "fov_margin" in res.output


def test_fig9_progress_counts_every_task(tmp_path):
    from baselines.figures.robustness import run_noise

    calls = []
    grid = (0.0, 1.0)
    run_noise(tmp_path, reps=2, workers=1, strategies=("constant-scale",), sigmas=(0, 1), progress=calls.append,
              margin_grid_deg=grid)
    assert len(calls) == R.noise_task_count((0, 1), 2, grid, ("constant-scale",))
