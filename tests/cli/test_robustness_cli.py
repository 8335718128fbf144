"""Robustness: the tests that also use `enclose_cli` (the others: tests/baselines/test_robustness.py)."""

import pytest
import csv
import math
from click.testing import CliRunner
from baselines import robustness as R
from enclose_cli.robustness import reproduce, robustness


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


@pytest.mark.slow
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


@pytest.mark.slow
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
