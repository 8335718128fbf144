"""Learning an evasive target (agents.evader_train) and the experts-vs-evaders study (enclose evader)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from agents.evader_study import lost_events
from agents.evader_train import TargetVecEnv
from agents.model_format import ModelFileError, load_policy, read_description
from baselines.expert import make_expert
from enclose_cli.main import main as cli
from enclose_env.config import EnvConfig


def test_lost_events_counts_each_loss_once():
    f = np.array([[1, 1], [0, 1], [0, 1], [1, 0], [0, 0], [1, 1]], dtype=bool)[:, None, :]  # (T + 1, 1, 2)
    # robot 1: in, out (1), out, in, out (2), in; robot 2: in, in, in, out (1), out, in
    assert lost_events(f).tolist() == [[2, 1]]


def test_target_vec_env_follows_the_sb3_conventions():
    cfg = EnvConfig(target="evader", horizon=15)
    env = TargetVecEnv(cfg, 3, make_expert("constant-scale"))
    env.seed(7)
    obs = env.reset()
    assert obs.shape == (3, 5 * 5 + 3) and env.observation_space.contains(obs[0])
    first = obs.copy()
    for k in range(15):
        env.step_async(np.tile([1.0, 0.5], (3, 1)))
        obs, rew, done, infos = env.step_wait()
        assert np.all(rew == env.core.evader.reward) or done.all()
        assert rew.dtype == np.float32 and np.all(rew <= 0)
    assert done.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all("terminal_observation" in i for i in infos)
    np.testing.assert_array_equal(obs, first)  # auto-reset: the same seeds' start again (generators continue, nothing random)
    with pytest.raises(ValueError, match="evasive"):
        TargetVecEnv(EnvConfig(horizon=5), 1, make_expert("rigid"))


def test_enclose_evader_writes_the_study_and_a_target_policy(tmp_path):
    out = tmp_path / "study"
    res = CliRunner().invoke(cli, ["evader", str(out), "--timesteps", "1024", "--envs", "2", "--episodes", "1",
                                   "--horizon", "30", "--warm-start-steps", "20", "--no-progress"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["results"]["constant-scale"]) == {"random", "evader", "evader-gap", "learned", "learned, sampled"}
    for per in summary["results"].values():
        for m in per.values():
            assert 0 <= m["time_in_fov_pct"] <= 100 and len(m["per_robot_pct"]) == 5
    for name in ("evader_paths.png", "evader_fov.png", "evader_learning.png", "results.md"):
        assert (out / name).stat().st_size > 0
    from PIL import Image

    assert Image.open(out / "evader_fov.png").info["dpi"][0] >= 199
    pol = out / "learned" / "evader.safetensors"
    desc = read_description(pol, agent="target")
    assert desc["agent"] == "target" and desc["observation"]["fields"][0] == "robot_1_fx"
    with pytest.raises(ModelFileError, match="target"):
        read_description(pol)  # a robots' loader refuses a target policy
    act, _ = load_policy(pol, agent="target").predict(np.zeros((4, 28), np.float32))
    assert act.shape == (4, 2) and np.all(np.abs(act) <= 1)
    # the trained target from the command line; each side's file only where that side is asked for
    paths = {}
    for name, extra in (("scripted", []), ("learned", ["--target-policy", str(pol)])):
        ep = tmp_path / f"{name}.npz"
        run = CliRunner().invoke(cli, ["simulate", "--target", "evader", "--policy", "expert:constant-scale",
                                       "--horizon", "30", "--save", str(ep), *extra])
        assert run.exit_code == 0, run.output
        paths[name] = np.load(ep)["target_pose"]
    # the policy steers: the same episode as the Python rollout with that policy, not the scripted law
    from baselines.expert import make_expert as mk
    from enclose_env.core import EncloseCore
    from enclose_env.rollout import reset_perturbation, rollout
    from baselines.expert import start_on_plan

    core = EncloseCore(EnvConfig(target="evader", horizon=30), 1)
    r = rollout(core, mk("constant-scale"), [0], start=lambda c, p: start_on_plan(c, p, reset_perturbation(c)),
                target_policy=load_policy(pol, agent="target"))
    np.testing.assert_allclose(paths["learned"], r["target"][:, 0, :3], atol=1e-12)
    assert not np.allclose(paths["learned"], paths["scripted"])
    bad = CliRunner().invoke(cli, ["simulate", "--target", "line", "--target-policy", str(pol), "--horizon", "30"])
    assert bad.exit_code == 2 and "evasive" in bad.output
    swapped = CliRunner().invoke(cli, ["simulate", "--target", "evader", "--policy", str(pol), "--horizon", "30"])
    assert swapped.exit_code == 2 and "target" in swapped.output


def test_a_finished_training_is_reused_only_with_the_same_settings(tmp_path):
    from agents.evader_study import StudySettings, _finished_training

    s = StudySettings(timesteps=5000, n_envs=4, warm_start_steps=10)
    rec = {"timesteps": 5120, "n_envs": 4, "seed": 0, "horizon": s.horizon, "warm_start": {"samples": 40}}
    (tmp_path / "evader_training.json").write_text(json.dumps(rec))
    assert _finished_training(tmp_path, s) is None  # no model file
    (tmp_path / "evader.safetensors").write_bytes(b"x")
    assert _finished_training(tmp_path, s) == rec
    for change in ({"timesteps": 9000}, {"n_envs": 8}, {"seed": 1}, {"warm_start_steps": 0}, {"horizon": 50}):
        assert _finished_training(tmp_path, StudySettings(**{**s.__dict__, **change})) is None
