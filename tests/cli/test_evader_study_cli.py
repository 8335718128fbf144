"""Evader study: the tests that also use `enclose_cli` (the others: tests/agents/test_evader_study.py)."""

import json
import numpy as np
import pytest
from click.testing import CliRunner
from agents.models.format import ModelFileError, load_policy, read_description
from enclose_cli.main import main as cli
from enclose_env.config import EnvConfig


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
        from enclose_env.io.episode import load_episode

        assert load_episode(ep).meta["target_policy"] == (str(pol) if extra else None)  # the file says which ran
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
