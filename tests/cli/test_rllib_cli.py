"""Rllib: the tests that also use `enclose_cli` (the others: tests/agents/test_rllib.py)."""

from __future__ import annotations
import importlib.util
import json
from pathlib import Path
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from agents.rllib.train import load_settings
from enclose_cli.main import main


HAS_RAY = importlib.util.find_spec("ray") is not None


TINY = {
    "env": {"target": "random", "horizon": 20, "init_position_noise": 0.3},
    "n_envs": 2,
    "num_env_runners": 0,
    "model": {"hidden": [16], "vf_hidden": [16]},
    "training": {"train_batch_size": 400, "minibatch_size": 100, "num_epochs": 1},
}


def _settings(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "rllib.yml"
    path.write_text(yaml.safe_dump({**TINY, **changes}))
    return path


def test_cli_refuses_mismatched_algo_and_sb3_only_options(tmp_path):
    res = CliRunner().invoke(main, ["train", "--engine", "rllib", "--algo", "sac", "--timesteps", "10", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "mappo" in res.output
    res = CliRunner().invoke(main, ["train", "--engine", "rllib", "--algo", "ppo", "--timesteps", "10", "--dagger", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "--engine sb3 only" in res.output
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(HAS_RAY, reason="the message is for installs without the ray extra")
def test_without_the_extra_the_cli_names_it(tmp_path):
    res = CliRunner().invoke(main, ["train", "--engine", "rllib", "--algo", "ppo", "--timesteps", "10", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "enclose-env[ray]" in res.output


@pytest.fixture(scope="module")
def ray_local():
    pytest.importorskip("ray.rllib")
    import torch

    from agents.rllib.train import ray_session

    torch.set_num_threads(1)
    with ray_session(num_cpus=2) as tmp:
        yield tmp
    assert tmp is None or not Path(tmp).exists()  # the private Ray's folder is gone


def _runner(tmp_path, algo, seed=3):
    pytest.importorskip("ray.rllib")
    from agents.rllib.runner import BatchedEnvRunner
    from agents.rllib.train import algo_config

    return BatchedEnvRunner(config=algo_config(load_settings(_settings(tmp_path)), algo, seed=seed))


@pytest.mark.ray
@pytest.mark.parametrize("algo", ["ppo", "mappo"])
def test_train_export_matches_rllib_and_evaluates(ray_local, tmp_path, algo):

    from agents.models.format import load_policy
    from agents.rllib.train import module_spec, train_rllib

    run = tmp_path / algo
    path = train_rllib(None, 800, run, seed=1, algo=algo, settings=_settings(tmp_path), progress=False)
    assert path == run / "model.safetensors"
    for name in ("config.yml", "command.json", "progress.csv", "timing.json"):
        assert (run / name).is_file(), name
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    rows = (run / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 2  # two batches of 400
    timing = json.loads((run / "timing.json").read_text())
    assert timing["timesteps_this_run"] == 800 and 0 < timing["sample_s"] < timing["learn_wall_s"]
    assert timing["other_s"] == pytest.approx(timing["learn_wall_s"] - timing["sample_s"], abs=0.5)
    # the exported actor against the trained RLlib module (its full state is kept beside it)
    from safetensors.torch import load_file

    module = module_spec(load_settings(_settings(tmp_path)), algo).build()
    module.load_state_dict(load_file(str(run / "rllib_module.safetensors")))
    module.eval()
    obs = np.concatenate([e.get_observations() for e in _runner(tmp_path, algo, seed=11).sample(num_timesteps=200)])
    ours, _ = load_policy(path).predict(obs[:, : module.obs_dim])
    theirs = module.deterministic_actions(obs)
    np.testing.assert_allclose(ours, theirs, atol=1e-6, rtol=0)
    assert np.abs(ours).max() <= 1.0 and np.std(ours) > 0
    assert (np.abs(ours) < 1.0 - 1e-3).mean() > 0.5  # compared mostly off tanh's saturation
    rep = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--policy", f"rllib={run}", "--policy", "rigid", "--n-random", "1",
                                    "--horizon", "30", "--out", str(rep)])
    assert res.exit_code == 0, res.output
    assert "rllib" in (rep / "report.md").read_text()
    assert len((rep / "episodes.csv").read_text().splitlines()) == 1 + 2 * 2


@pytest.mark.ray
def test_cli_train_mappo(ray_local, tmp_path):
    run = tmp_path / "cli"
    res = CliRunner().invoke(main, ["train", "--engine", "rllib", "--algo", "mappo", "--timesteps", "400",
                                    "--config", str(_settings(tmp_path)), "--out", str(run), "--no-progress"])
    assert res.exit_code == 0, res.output
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["engine"] == "rllib" and cfg["algo"] == "mappo"
    assert json.loads((run / "command.json").read_text())[0]["argv"][0] == "enclose"
