"""Model format: the pickle attack (a crafted SB3 zip runs code only when trusted, never by default
through the library or the command line); the others: tests/agents/test_model_format.py."""

from __future__ import annotations
import base64
import json
import os
import pickle
import zipfile
from pathlib import Path
import pytest
import torch
import yaml
from click.testing import CliRunner
from stable_baselines3 import PPO
from agents.evaluation.evaluate import load_model_policy
from agents.models.format import (
    TimeMaskedExtractor,
    UnsafeModelError,
)
from agents.sb3.train import quiet_logger
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_cli.main import main
from enclose_env.config import EnvConfig


CFG = EnvConfig(target="random", horizon=20)


def _trained(cls, seed: int = 0):
    env = EncloseVecEnv(CFG, n_envs=1)
    pk = {
        "net_arch": {"pi": [16, 8], "vf": [12]} if cls is PPO else [16, 8],
        "activation_fn": torch.nn.Tanh,
        "features_extractor_class": TimeMaskedExtractor,
        "share_features_extractor": True,
    }
    kw = dict(n_steps=8, batch_size=20, n_epochs=2) if cls is PPO else dict(learning_starts=5, buffer_size=500, batch_size=16)
    model = cls("MlpPolicy", env, seed=seed, device="cpu", policy_kwargs=pk, **kw)
    model.set_logger(quiet_logger())  # no SB3-* folder in the temp dir
    return model.learn(80)  # a few updates: weights and optimiser state away from their initial values


class _Payload:
    """Unpickling this runs ``touch <marker>`` (what a hostile model file would do)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _crafted_zip(model, path: Path, marker: Path) -> Path:
    """A valid SB3 model zip with one of its cloudpickled ``data`` entries replaced by the payload."""
    model.save(path)
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    data = json.loads(members["data"])
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in members.items():
            zf.writestr(n, b)
    return path


@pytest.fixture
def crafted(tmp_path: Path):
    marker = tmp_path / "pwned"
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    model = _trained(PPO)
    path = _crafted_zip(model, run / "model.zip", marker)
    _crafted_zip(model, run / "checkpoints" / "model_80_steps.zip", marker)
    cfg = {"algo": "ppo", "env": {"target": "random", "horizon": 20}, "n_envs": 1,
           "policy_kwargs": {"net_arch": [16]}, "algo_kwargs": {"n_steps": 8, "batch_size": 20}}
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    return path, marker


def test_the_crafted_zip_runs_nothing_by_default(crafted, tmp_path: Path):
    path, marker = crafted
    with pytest.raises(UnsafeModelError, match="--trust-pickle"):
        load_model_policy(path)
    with pytest.raises(UnsafeModelError, match="--trust-pickle"):
        load_model_policy(path.parent)  # an older run directory that has only SB3's zip
    runner = CliRunner()
    cases = {
        "simulate": ["simulate", "--policy", str(path), "--horizon", "5"],
        "evaluate": ["evaluate", "--policy", str(path), "--out", str(tmp_path / "rep"), "--n-random", "0"],
        "train --resume": ["train", "--algo", "ppo", "--timesteps", "400", "--resume", str(path.parent), "--no-progress"],
    }
    for name, args in cases.items():
        res = runner.invoke(main, args)
        assert res.exit_code == 2, (name, res.output)
        assert not marker.exists(), name
        text = " ".join(res.output.split())
        assert "pickle" in text and "--trust-pickle" in text and "run code" in text, (name, text)
        assert "safetensors" in text and "Traceback" not in text, (name, text)
    assert not (tmp_path / "rep").exists()


def test_the_crafted_zip_is_live_when_trusted(crafted):
    # proves the payload is real: SB3's loader runs it (with our warning) once the user trusts the file
    path, marker = crafted
    with pytest.warns(UserWarning, match="pickle"):
        try:
            load_model_policy(path, algo="ppo", trust_pickle=True)
        except Exception:  # noqa: BLE001 - the payload replaced the policy class; only the side effect matters
            pass
    assert marker.exists()
