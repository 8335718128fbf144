"""``enclose simulate`` through click's CliRunner: the paper's Fig. 3-4 behaviour, the table, --json,
--video, and bad arguments exiting with status 2."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from enclose_cli.main import main
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import paper_ellipse


def run(*args):
    res = CliRunner().invoke(main, ["simulate", *args])
    return res


@pytest.fixture(scope="module")
def paper_run():
    res = run("--json")
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_paper_fig3_rigid_formation_behaviour(paper_run):
    m = paper_run["metrics"]
    assert m["n_steps"] == 2000 and m["theta0_deg"][0] == pytest.approx(-108.0)
    # Fig. 3-4: the robot at theta = -108 deg keeps the target in view all the time ...
    assert m["time_in_fov"][0] == 100.0 and m["fov_violation_intervals"][0] == []
    # ... while others lose it around t = 50 s and t = 150 s, where the ellipse's curvature peaks
    violators = [i for i in range(5) if m["time_in_fov"][i] < 100.0]
    assert len(violators) >= 2
    for i in violators:
        ivs = m["fov_violation_intervals"][i]
        assert any(a < 50.0 < b for a, b in ivs) and any(a < 150.0 < b for a, b in ivs)
        assert len(ivs) == 2
        assert all(abs(0.5 * (a + b) - c) < 2.0 for (a, b), c in zip(ivs, (50.0, 150.0), strict=True))
    # the rigid formation holds its shape: robots stay on their slots (< 1 cm)
    assert m["scale_error_max_overall"] < 1e-2


def test_time_in_fov_equals_the_analytic_reference_projection(paper_run):
    """Independent check: beta_ri of the robots' reference poses (eq. 15-17, no simulation) gives the
    same percentage per robot, to one sample of 2001."""
    tm = paper_ellipse()
    th = default_formation_angles(5)
    ref = compute_references(tm.evaluate(tm.t), FormationState.constant(np.full(5, 5.0), th, tm.t.size), th)
    expected = 100.0 * np.mean(np.abs(ref.bearing) <= math.radians(30.0), axis=0)
    assert np.allclose(paper_run["metrics"]["time_in_fov"], expected, atol=100.0 / 2001 + 1e-9)


def test_table_output_lists_every_robot_and_the_overall_figures():
    res = run("--horizon", "600", "--n-robots", "4")
    assert res.exit_code == 0, res.output
    out = res.stdout
    rows = [ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert len(rows) == 4
    for key in ("in FOV", "min margin", "FOV violations", "formation error", "peak v", "wall time"):
        assert key in out


def test_json_is_one_line_and_finite():
    res = run("--horizon", "50", "--json", "--init-noise", "0.2", "--seed", "3")
    assert res.exit_code == 0
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1
    rec = json.loads(lines[0], parse_constant=lambda c: pytest.fail(f"non-finite {c} in JSON"))
    assert rec["seed"] == 3 and rec["config"]["init_position_noise"] == 0.2
    assert len(rec["metrics"]["time_in_fov"]) == 5


def test_seeded_runs_are_reproducible():
    a = json.loads(run("--horizon", "80", "--json", "--init-noise", "0.3", "--target", "random").stdout)
    b = json.loads(run("--horizon", "80", "--json", "--init-noise", "0.3", "--target", "random").stdout)
    for k in ("time_in_fov", "min_fov_margin_deg", "scale_error_mean", "peak_v"):
        assert a["metrics"][k] == b["metrics"][k]


def test_video_is_written(tmp_path):
    path = tmp_path / "ep.gif"
    res = run("--horizon", "30", "--video", str(path), "--video-speed", "2", "--video-fps", "10")
    assert res.exit_code == 0, res.output
    assert path.is_file() and path.stat().st_size > 0
    assert "video" in res.stdout and "(16 frames)" in res.stdout  # 1 + 30 steps / 2 steps per frame


def test_csv_target_at_rest(tmp_path):
    csv = tmp_path / "rest.csv"
    csv.write_text("t,v,omega\n0,0,0\n5,0,0\n10,0,0\n")
    res = run("--target", "csv", "--target-csv", str(csv), "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["metrics"]
    assert m["n_steps"] == 100  # the CSV's 10 s at dt = 0.1 s
    assert m["time_in_fov"] == [100.0] * 5  # a target at rest stays in the centre of every image


@pytest.mark.parametrize(
    "args, pattern",
    [
        (["--fov-deg", "200"], "--fov-deg"),
        (["--n-robots", "0"], "--n-robots"),
        (["--d0", "-1"], "--d0"),
        (["--dt", "0"], "--dt"),
        (["--horizon", "0"], "--horizon"),
        (["--policy", "nope"], "policy = 'nope' is not known"),
        (["--target", "spiral"], "--target"),
        (["--target", "csv"], "needs the profile file: add --target-csv FILE"),
        (["--target", "line", "--target-csv", "x.csv"], "--target line contradicts --target-csv x.csv"),
        (["--target", "csv", "--target-csv", "/no/such.csv"], "does not exist"),
        (["--video", "ep.avi"], "must end with .mp4 or .gif"),
        (["--fov-deg", "nan"], "nan is outside the allowed range (0, 180)"),
        (["--fov-deg", "20,30"], "has 2 values; give one value or --n-robots = 5"),
        (["--camera-offset-deg", "0,0,0,40,0", "--policy", "expert:constant-angles"], "camera_offset[3] = 0.698"),
        (["--target-radius", "6"], "target_radius = 6.0 must be smaller"),
    ],
)
def test_bad_arguments_exit_2(args, pattern):
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert pattern in res.output


def _metrics(*args):
    res = run(*args, "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["metrics"]
    m.pop("wall_time_s"), m.pop("steps_per_s")
    return m


def test_start_on_plan_keeps_the_rigid_policy_and_its_seeded_perturbation():
    common = ("--horizon", "60", "--init-noise", "0.3", "--init-heading-noise-deg", "5", "--seed", "4")
    assert _metrics(*common, "--start-on-plan") == _metrics(*common, "--start-on-rigid")


def test_an_expert_started_on_its_plan_sees_the_target_from_t0():
    """The paper's assumption: robots that start on a feasible plan keep the FOV constraint from the
    start; started on the rigid formation instead they must first reach the plan's formation."""
    on_plan = _metrics("--policy", "expert:constant-scale", "--horizon", "50", "--start-on-plan")
    assert on_plan["time_in_fov"] == [100.0] * 5
    off_plan = _metrics("--policy", "expert:constant-scale", "--horizon", "50", "--start-on-rigid")
    assert off_plan["scale_error_max_overall"] != on_plan["scale_error_max_overall"]


def test_infeasible_plan_exits_3(monkeypatch):
    import enclose_cli.policies

    class InfeasiblePlanError(ValueError):
        pass

    class Refuses:
        def reset(self, core, env_mask=None):
            raise InfeasiblePlanError("no scale keeps every robot's FOV (test)")

        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # pragma: no cover
            raise AssertionError("never called")

    monkeypatch.setattr(enclose_cli.policies, "make_policy", lambda spec: Refuses())
    res = run("--horizon", "10")
    assert res.exit_code == 3 and res.stderr == "infeasible: no scale keeps every robot's FOV (test)\n"


# ---------------------------------------------------------------------- --save: the episode file
def _plain_rerun(cfg, policy, seed):
    """The episode again, straight on the core (no rollout helper): poses, target, actions, info."""
    from enclose_env.core import EncloseCore

    core = EncloseCore(cfg, 1)
    obs, info = core.reset(seeds=[seed])
    policy.reset(core)
    poses, tgt, acts, bearing, in_fov = [core.robots[0].copy()], [core.target_state()[0].copy()], [], [info["bearing"][0]], [info["in_fov"][0]]
    for _ in range(cfg.horizon):
        a, _ = policy.predict(obs.reshape(core.N, -1), deterministic=True)
        a = np.asarray(a, dtype=float).reshape(1, core.N, 2)
        obs, _, _, _, info = core.step(a)
        poses.append(core.robots[0].copy()), tgt.append(core.target_state()[0].copy()), acts.append(a[0])
        bearing.append(info["bearing"][0]), in_fov.append(info["in_fov"][0])
    return {"robot_pose": np.stack(poses), "target": np.stack(tgt), "action": np.stack(acts),
            "bearing": np.stack(bearing), "in_fov": np.stack(in_fov)}


@pytest.mark.parametrize("policy", ["rigid", "expert:variable-scale"])
def test_save_writes_a_complete_episode_equal_to_a_rerun(tmp_path, policy):
    from enclose_cli.policies import make_policy
    from enclose_env.config import EnvConfig
    from enclose_env.io.episode import ARRAYS, load_episode
    from enclose_env.geometry import camera_angles
    from enclose_env.references import projection_angle

    path = tmp_path / "runs" / "episode.npz"
    res = run("--policy", policy, "--horizon", "60", "--init-noise", "0.3", "--seed", "5", "--target", "random",
              "--start-on-rigid", "--save", str(path))
    assert res.exit_code == 0, res.output
    assert f"episode file {path}" in res.stdout
    assert [p.name for p in path.parent.iterdir()] == ["episode.npz"]  # no temporary left
    with np.load(path, allow_pickle=False) as z:  # plain arrays only
        assert sorted(z.files) == sorted([*ARRAYS, "meta"])
    ep = load_episode(path)
    T, N = 60, 5
    shapes = {"t": (T + 1,), "robot_pose": (T + 1, N, 3), "target_pose": (T + 1, 3), "target_velocity": (T + 1, 2),
              "action": (T, N, 2), "command": (T, N, 2), "bearing": (T + 1, N), "in_fov": (T + 1, N),
              "fov_margin": (T + 1, N), "d": (T + 1, N), "theta": (T + 1, N), "reward": (T, N),
              "collision": (T + 1, N), "valid": (T + 1,)}
    for key, shape in shapes.items():
        assert ep[key].shape == shape, key
    assert ep["in_fov"].dtype == bool and ep["valid"].all()
    m = ep.meta
    assert m["format"] == "enclose-episode" and m["version"] == 1 and m["policy"] == policy and m["seed"] == 5
    assert m["n_robots"] == N and m["n_steps"] == T and m["dt"] == 0.1 and m["target_radius"] == 0.0
    assert m["fov_half_angle"] == pytest.approx(math.radians(30.0))
    assert set(m["versions"]) >= {"numpy", "enclose-env", "python"} and m["versions"]["numpy"] == np.__version__
    th0 = default_formation_angles(N)
    np.testing.assert_allclose(m["formation_angles"], th0)
    np.testing.assert_allclose(m["formation_radii"], [5.0] * N)
    np.testing.assert_allclose(m["camera_angle"], camera_angles(th0))
    np.testing.assert_allclose(ep["t"], 0.1 * np.arange(T + 1))
    np.testing.assert_allclose(ep["command"], ep["action"] * [m["max_speed"], m["max_turn_rate"]])
    # the same seed, straight on the core, gives the very same episode
    cfg = EnvConfig.from_dict(m["config"])
    again = _plain_rerun(cfg, make_policy(policy), 5)
    np.testing.assert_array_equal(ep["robot_pose"], again["robot_pose"])
    np.testing.assert_array_equal(ep["target_pose"], again["target"][:, :3])
    np.testing.assert_array_equal(ep["target_velocity"], again["target"][:, 3:5])
    np.testing.assert_array_equal(ep["action"], again["action"])
    np.testing.assert_array_equal(ep["bearing"], again["bearing"])
    np.testing.assert_array_equal(ep["in_fov"], again["in_fov"])
    # the bearings follow from the stored poses and camera angles (eq. 15-17), no noise here
    pose, tgt = ep["robot_pose"], ep["target_pose"]
    b = projection_angle(tgt[:, None, 0] - pose[..., 0], tgt[:, None, 1] - pose[..., 1], pose[..., 2],
                         np.asarray(m["camera_angle"]))
    np.testing.assert_allclose(np.angle(np.exp(1j * (b - ep["bearing"]))), 0.0, atol=1e-9)
    np.testing.assert_array_equal(ep["in_fov"], np.abs(ep["bearing"]) <= m["fov_half_angle"])


def test_load_episode_refuses_other_files(tmp_path):
    from enclose_env.io.episode import load_episode

    other = tmp_path / "plan.npz"
    np.savez(other, t=np.zeros(3))
    with pytest.raises(ValueError, match="lacks the key"):
        load_episode(other)
    obj = tmp_path / "obj.npz"
    ep = tmp_path / "ep.npz"
    assert run("--horizon", "5", "--save", str(ep)).exit_code == 0
    with np.load(ep) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["t"] = np.array([object()] * 6, dtype=object)
    np.savez(obj, **arrays)
    with pytest.raises(ValueError, match="pickled objects"):
        load_episode(obj)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not an .npz"):
        load_episode(tmp_path / "junk.npz")


def test_save_and_video_paths_are_checked_before_the_episode(tmp_path, monkeypatch):
    import enclose_cli.simulate as sim

    ran = []
    monkeypatch.setattr(sim, "run_episode", lambda *a, **k: ran.append(1))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for opt, name in (("--save", "ep.npz"), ("--video", "ep.gif")):
        res = run("--horizon", "5", opt, str(blocker / name))
        assert res.exit_code == 2 and res.stderr.startswith("error: cannot write") and opt in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
    res = run("--horizon", "5", "--save", str(tmp_path / "ep.txt"))
    assert res.exit_code == 2 and "must end with .npz" in res.stderr
    assert ran == []


def test_robots_are_numbered_from_1_in_the_table():
    res = run("--horizon", "20", "--n-robots", "3")
    rows = [ln.split() for ln in res.stdout.splitlines() if ln.strip()[:1].isdigit()]
    assert [r[0] for r in rows] == ["1", "2", "3"]
    assert float(rows[0][1]) == pytest.approx(-60.0)  # robot 1 at theta_01 = pi (2/3 - 1)


def test_mp4_without_ffmpeg_becomes_a_gif_said_in_one_line(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    res = run("--horizon", "10", "--video", str(tmp_path / "ep.mp4"))
    assert res.exit_code == 0, res.output
    notes = [ln for ln in res.stderr.splitlines() if "imageio-ffmpeg" in ln]
    assert len(notes) == 1 and str(tmp_path / "ep.gif") in notes[0] and "enclose-env[render]" in notes[0]
    assert (tmp_path / "ep.gif").stat().st_size > 0 and not (tmp_path / "ep.mp4").exists()
