"""The torch-free deployment runtime (agents.deploy): OnnxPolicy acts as the torch policy for one
robot and a batch, refuses a file of another layout and bad observations in one line, imports
neither torch nor SB3 (checked in a fresh interpreter), and the replay of a saved episode of the
torch policy finds every recorded action (and a different policy's mismatches)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime", reason="the deployment tests need the export extra: pip install 'enclose-env[export]'")
pytest.importorskip("onnx", reason="the deployment tests need the export extra: pip install 'enclose-env[export]'")

from onnx_models import loaded, make_model, rollout_observations  # noqa: E402

from agents.deploy.onnx_policy import OnnxPolicy  # noqa: E402
from agents.deploy.replay import replay_check  # noqa: E402
from agents.models.onnx_export import export_onnx, torch_actions  # noqa: E402
from enclose_env.config import EnvConfig  # noqa: E402
from enclose_env.core import OBS_FIELDS  # noqa: E402
from enclose_env.io.episode import save_episode  # noqa: E402
from enclose_env.rollout import run_episode  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EPISODE_CFG = EnvConfig(target="random", horizon=150, init_position_noise=0.5, bearing_noise_std=0.01)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("deploy")
    model = make_model("ppo", tmp, seed=0)
    other = make_model("ppo", tmp, seed=1)
    pol = loaded(model)
    _, res = run_episode(EPISODE_CFG, pol, seed=4, progress=False)
    episode = save_episode(tmp / "episode.npz", res, policy=str(model), seed=4)
    return {"model": model, "policy": pol, "onnx": export_onnx(model, tmp / "p.onnx"),
            "other": export_onnx(other, tmp / "other.onnx"), "episode": episode}


def test_one_robot_and_a_batch_act_as_the_torch_policy(files):
    p = OnnxPolicy(files["onnx"], expected_fields=OBS_FIELDS)
    assert p.fields == OBS_FIELDS and p.width == len(OBS_FIELDS) and p.algorithm == "ppo"
    obs = rollout_observations(files["policy"], n=500)
    want = torch_actions(files["policy"], obs)
    np.testing.assert_allclose(p.act(obs), want, rtol=0, atol=1e-5)
    one = p.act(obs[3])
    assert one.shape == (2,)
    np.testing.assert_allclose(one, want[3], rtol=0, atol=1e-5)
    v, omega = p.command(one, max_speed=1.5, max_turn_rate=1.0)
    assert (v, omega) == pytest.approx((1.5 * float(one[0]), float(one[1])))


def test_bad_observations_and_layouts_are_refused_in_one_line(files):
    p = OnnxPolicy(files["onnx"])
    for bad, pattern in [(np.zeros(25), r"observation has shape \(25,\)"), (np.full(26, np.nan), "NaN or inf")]:
        with pytest.raises(ValueError, match=pattern) as err:
            p.act(bad)
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="observation fields do not match") as err:
        p.check_fields((*OBS_FIELDS, "preview_v_1", "preview_omega_1"))
    assert "first difference at entry 26" in str(err.value)
    with pytest.raises(ValueError, match="threads = 0 is outside"):
        OnnxPolicy(files["onnx"], threads=0)


def test_a_file_that_is_not_an_exported_policy_is_refused(tmp_path, files):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model at all")
    with pytest.raises(ValueError, match="is not a readable ONNX model"):
        OnnxPolicy(junk)
    import onnx

    proto = onnx.load(str(files["onnx"]))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save_model(proto, str(bare))
    with pytest.raises(ValueError, match="is not an enclose-onnx-policy file"):
        OnnxPolicy(bare)


def test_replay_finds_every_recorded_action(files):
    report = replay_check(files["onnx"], files["episode"])
    assert report.ok and report.replay_faithful, report
    assert report.n_steps == 150 and report.n_actions == 150 * 5
    assert report.mismatched == 0 and report.max_action_diff <= 1e-5
    assert report.max_pose_diff == 0.0  # the reconstruction retraces the recorded poses exactly


def test_replay_of_another_policy_reports_the_mismatch(files):
    report = replay_check(files["other"], files["episode"])
    assert report.replay_faithful and not report.ok
    assert report.mismatched > 0 and report.first_mismatch_step == 0 and report.max_action_diff > 1e-3


def test_replay_refuses_a_bad_tolerance(files):
    with pytest.raises(ValueError, match=r"atol = -1 is outside the allowed range \[0, 1\)"):
        replay_check(files["onnx"], files["episode"], atol=-1)


def _fresh(code: str) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


HEAVY = ("torch", "stable_baselines3", "sb3_contrib")


def test_the_runtime_imports_numpy_and_onnxruntime_only(files):
    code = f"""
import json, sys
from agents.deploy.onnx_policy import OnnxPolicy
import numpy as np
p = OnnxPolicy({str(files['onnx'])!r})
a = p.act(np.zeros(p.width, dtype=np.float32))
print(json.dumps({{"action": a.tolist(), "mods": sorted({{m.split('.')[0] for m in sys.modules}})}}))
"""
    got = _fresh(code)
    assert len(got["action"]) == 2
    mods = set(got["mods"])
    assert "onnxruntime" in mods and "numpy" in mods
    assert not mods & {*HEAVY, "enclose_env", "baselines", "enclose_cli", "gymnasium", "numba"}, mods


def test_the_replay_check_runs_without_torch_or_sb3(files):
    code = f"""
import json, sys
from agents.deploy.replay import replay_check
r = replay_check({str(files['onnx'])!r}, {str(files['episode'])!r})
print(json.dumps({{"ok": r.ok, "mods": sorted({{m.split('.')[0] for m in sys.modules}})}}))
"""
    got = _fresh(code)
    assert got["ok"] is True
    assert not set(got["mods"]) & set(HEAVY), got["mods"]


def test_replay_rebuilds_an_episode_that_started_on_a_plan(files, tmp_path):
    """An expert's episode starts on its plan (not the reset's poses): the replay places the robots on
    the file's first poses and then retraces every recorded pose; the ONNX policy is not the expert,
    so its actions differ, and that is reported, not hidden."""
    from baselines.expert import make_expert, start_on_plan
    from enclose_env.rollout import reset_perturbation

    cfg = EnvConfig(horizon=100, init_position_noise=0.2)
    _, res = run_episode(cfg, make_expert("constant-scale"), seed=1, progress=False,
                         start=lambda core, pol: start_on_plan(core, pol, reset_perturbation(core)))
    episode = save_episode(tmp_path / "expert.npz", res, policy="expert:constant-scale", seed=1)
    report = replay_check(files["onnx"], episode)
    assert report.replay_faithful and report.max_pose_diff == 0.0
    assert not report.ok and report.mismatched > 0
