"""``enclose plan`` / ``enclose figures``: exit codes, the NPZ contract, atomic writes, Fig. 4 data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from baselines.figures.planner import draw_planner_figures, fov_time_fraction
from enclose_env.io.plan_file import NPZ_KEYS
from enclose_cli.main import main
from enclose_env.geometry import camera_angles, default_formation_angles
from enclose_env.references import projection_angle
from enclose_env.target import paper_ellipse


@pytest.fixture()
def runner():
    return CliRunner()


def test_plan_json_paper_numbers(runner):
    res = runner.invoke(main, ["plan", "--strategy", "constant-angles", "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output.strip().splitlines()[-1])
    assert info["strategy"] == "constant-angles" and info["feasible"] and info["online"]
    assert info["kappa_L"] == pytest.approx(math.pi / 10)
    assert info["d_c"] == pytest.approx(10 / math.pi)
    assert info["theta_c_deg"] == pytest.approx([-108.00, -36.00, 57.36, 102.29, 167.14], abs=0.005)
    assert info["min_fov_margin_deg"] >= 0
    assert info["solve_time_s"] > 0
    assert set(info) >= {"strategy", "feasible", "kappa_L", "d_c", "theta_c_deg", "min_fov_margin_deg",
                         "solve_time_s"}


def test_plan_npz_contract(runner, tmp_path):
    out = tmp_path / "sub" / "plan.npz"
    res = runner.invoke(main, ["plan", "--strategy", "variable-angles", "--out", str(out), "--plot", str(tmp_path / "png")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "png" / "plan_variable-angles.png").stat().st_size > 10_000
    assert [p.name for p in out.parent.iterdir()] == ["plan.npz"]  # no temporary left behind
    with np.load(out) as z:
        assert sorted(z.files) == sorted(NPZ_KEYS)
        T, N = 2001, 5
        shapes = {"t": (T,), "target": (T, 3), "target_vel": (T, 2), "ref_pose": (T, N, 3), "ref_vel": (T, N, 2),
                  "d": (T, N), "theta": (T, N), "bearing": (T, N)}
        for k, s in shapes.items():
            assert z[k].shape == s, k
            assert np.all(np.isfinite(z[k])), k
        meta = json.loads(str(z["meta"]))
        for key in ("strategy", "fov_half_angle", "d0", "n_robots", "theta0", "camera_angle", "d_c", "theta_c", "feasible"):
            assert key in meta, key
        assert meta["fov_half_angle"] == pytest.approx(math.radians(30))
        assert meta["d0"] == 5.0 and meta["n_robots"] == 5
        # beta is the target's projection in each reference camera, recomputed from the arrays
        tgt, pose = z["target"], z["ref_pose"]
        b = projection_angle(tgt[:, None, 0] - pose[..., 0], tgt[:, None, 1] - pose[..., 1], pose[..., 2],
                             camera_angles(np.asarray(meta["theta0"])))
        assert np.allclose(np.angle(np.exp(1j * (b - z["bearing"]))), 0, atol=1e-12)
        assert np.max(np.abs(z["bearing"])) <= math.radians(30) + 1e-9
        assert np.all(np.abs(z["theta"]) <= math.pi)
        # positions on eq. 9 geometry from the stored d, theta
        xr = tgt[:, None, 0] + z["d"] * np.cos(tgt[:, None, 2] + z["theta"])
        assert np.allclose(xr, pose[..., 0], atol=1e-9)


def test_infeasible_exit_3_no_file(runner, tmp_path):
    out = tmp_path / "plan.npz"
    res = runner.invoke(main, ["plan", "--strategy", "constant-angles", "--d0", "8", "--out", str(out)])
    assert res.exit_code == 3
    assert "robot 3" in res.output and "remedies" in res.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [
    ["--fov-deg", "0"], ["--fov-deg", "190"], ["--d0", "-1"], ["--alpha", "2"], ["--n-robots", "0"],
    ["--strategy", "bogus"], ["--target-radius", "-0.1"], ["--target", "circle", "--target-csv", "x.csv"], ["--scenario", "nowhere"],
    ["--target-csv", "/nonexistent/file.csv"], ["--target-radius", "6"],
])
def test_bad_arguments_exit_2(runner, args):
    res = runner.invoke(main, ["plan", *args])
    assert res.exit_code == 2, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and res.stderr.startswith("error: ")
    assert "Traceback" not in res.output


def test_plan_from_csv(runner, tmp_path):
    tm = paper_ellipse(dt=0.5)
    csv = tmp_path / "target.csv"
    csv.write_text("t,v,omega\n" + "\n".join(f"{a},{b},{c}" for a, b, c in zip(tm.t, tm.v, tm.omega)))
    res = runner.invoke(main, ["plan", "--target-csv", str(csv), "--strategy", "constant-scale", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["d_c"] == pytest.approx(10 / math.pi, rel=1e-6)


@pytest.mark.parametrize("strategy", ["constant-scale", "constant-angles", "variable-angles", "combined"])
def test_plan_straight_line(runner, strategy):
    res = runner.invoke(main, ["plan", "--target", "line", "--strategy", strategy])
    assert res.exit_code == 0, res.output
    assert "-108.00 -36.00 36.00 108.00 180.00" in res.output  # nothing needs to change


def test_help_says_online_offline(runner):
    res = runner.invoke(main, ["plan", "--help"])
    assert res.exit_code == 0
    assert "constant-scale (online)" in res.output and "variable-angles (offline)" in res.output


def test_fig4_rigid_formation_matches_paper_text():
    """Fig. 4's text: the robot at -108 deg always keeps the target (100 %); the one at 36 deg is
    the first to reach 0 % as d_0 grows; small d_0 keeps every robot at 100 %."""
    tm = paper_ellipse()
    th0 = default_formation_angles(5)
    d0s = np.linspace(0.5, 80.0, 60)
    frac = fov_time_fraction(tm, d0s, th0, math.radians(30))
    assert np.all(frac[:, 0] == 100.0)
    assert np.all(frac[0] == 100.0)
    first_zero = [d0s[np.argmax(frac[:, i] == 0)] if np.any(frac[:, i] == 0) else np.inf for i in range(5)]
    assert int(np.argmin(first_zero)) == 2
    # monotone trend: larger formations keep the target less (up to sampling noise)
    assert np.all(frac[-1] <= frac[0])


def test_figures_command(runner, tmp_path):
    res = runner.invoke(main, ["figures", str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["fig4_fov_time_vs_d0.png", "fig5_kappa.png", "fig6_theta_bounds.png",
                     "fig7_scale_strategies.png", "fig8_angle_strategies.png"]
    for p in tmp_path.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert callable(draw_planner_figures)


@pytest.mark.parametrize("strategy", ["constant-angles", "variable-angles", "reachable-angles", "constant-scale"])
def test_reported_margin_is_against_the_usable_fov_by_plain_geometry(runner, tmp_path, strategy):
    """`enclose plan`'s min FOV margin, recomputed from the NPZ's poses with nothing but plane
    geometry: the line of sight from each reference pose to the target against the camera axis
    (heading + theta_0i + pi), and the usable half-angle beta - asin(R / distance) (the target's
    angular size, Section IV-F), not beta - the planning margin; the planning margin is part of it."""
    out = tmp_path / "plan.npz"
    res = runner.invoke(main, ["plan", "--strategy", strategy, "--json", "--out", str(out), "--fov-margin", "0.4",
                               "--target-radius", "0.3", "--fov-deg", "30"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output.strip().splitlines()[-1])
    with np.load(out) as z:
        tx, ty = z["target"][:, 0:1], z["target"][:, 1:2]
        rx, ry, rphi = (z["ref_pose"][..., j] for j in range(3))
    th0 = default_formation_angles(5)
    sight = np.arctan2(ty - ry, tx - rx)
    axis = rphi + th0 + math.pi
    off = np.abs(np.angle(np.exp(1j * (sight - axis))))
    dist = np.hypot(tx - rx, ty - ry)
    margin = np.degrees(np.min(math.radians(30) - np.arcsin(0.3 / dist) - off))
    assert info["min_fov_margin_deg"] == pytest.approx(margin, abs=1e-6)
    assert info["fov_margin_deg"] == pytest.approx(0.4)
    assert margin >= 0.4 - 1e-6  # feasible: never a negative margin, the planning margin kept
    if strategy == "constant-angles":  # C sits on the planning edge by design
        assert margin == pytest.approx(0.4, abs=1e-3)


def test_plan_and_simulate_print_the_formation_angles_alike():
    """Both commands print theta_0i in (-180, 180], robot N at +180 as eq. 6 numbers it."""
    from enclose_cli.plan import plan as plan_cmd
    from enclose_cli.simulate import simulate as simulate_cmd

    planned = json.loads(CliRunner().invoke(plan_cmd, ["--json"]).output)["theta_c_deg"]
    simulated = json.loads(CliRunner().invoke(simulate_cmd, ["--json", "--horizon", "5"]).output)["metrics"]["theta0_deg"]
    assert planned == pytest.approx(simulated) and planned[-1] == pytest.approx(180.0)


def test_a_csv_means_the_csv_target_in_plan_and_simulate(tmp_path):
    from enclose_cli.plan import plan as plan_cmd
    from enclose_cli.simulate import simulate as simulate_cmd

    csv = tmp_path / "slow.csv"
    csv.write_text("t,v,omega\n0,0.4,0\n10,0.4,0.02\n20,0.4,0\n")
    for cmd in (plan_cmd, simulate_cmd):
        ok = CliRunner().invoke(cmd, ["--target-csv", str(csv)])
        assert ok.exit_code == 0, ok.output
        assert "slow" in ok.output or "csv" in ok.output
        bad = CliRunner().invoke(cmd, ["--target", "circle", "--target-csv", str(csv)])
        assert bad.exit_code == 2 and "contradicts --target-csv" in bad.output
    res = CliRunner().invoke(simulate_cmd, ["--target-csv", str(csv), "--json"])
    assert json.loads(res.output)["metrics"]["n_steps"] == 200  # the CSV's 20 s, not the ellipse's 200 s


def test_plan_takes_per_robot_cameras_and_limits_as_simulate_does():
    from baselines.strategies import make_plan
    from enclose_cli.plan import plan as plan_cmd

    res = CliRunner().invoke(plan_cmd, ["--strategy", "constant-angles", "--fov-deg", "20,30,45,30,30", "--json"])
    assert res.exit_code == 0, res.output
    direct = make_plan("constant-angles", paper_ellipse(), formation_radii=5.0, formation_angles=default_formation_angles(5),
                       fov_half_angle=np.radians([20, 30, 45, 30, 30]))
    got = json.loads(res.output)["theta_c_deg"]
    assert got == pytest.approx([-math.degrees(x) for x in
                                 np.angle(np.exp(-1j * np.asarray(direct.meta["theta_c"])))], abs=1e-6)
    bad = CliRunner().invoke(plan_cmd, ["--fov-deg", "20,30"])
    assert bad.exit_code == 2 and "has 2 values" in bad.output
    slow = CliRunner().invoke(plan_cmd, ["--strategy", "reachable-angles", "--max-speed", "1.0,1.2,1.5,1.5,1.5", "--json"])
    assert slow.exit_code == 0, slow.output
