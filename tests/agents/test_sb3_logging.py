"""Training leaves nothing in the temp dir: SB3's default logger (a model with no ``tensorboard_log``
and no ``set_logger``) creates an empty ``$TMPDIR/SB3-<date>`` folder on every ``learn()``; our
trainers log to the run folder or through ``agents.sb3.train.quiet_logger``."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import torch
import yaml
from stable_baselines3 import PPO

from agents.study import runner as st
from agents.sb3.train import quiet_logger, train
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env import EnvConfig

torch.set_num_threads(1)

CFG = EnvConfig(target="random", horizon=20)


@pytest.fixture
def tmpdir_watch(tmp_path: Path, monkeypatch) -> Path:
    """Point tempfile's temp dir (what SB3's default logger uses) at an empty folder."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _sb3_folders(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("SB3-"))


def _tiny_ppo() -> PPO:
    env = EncloseVecEnv(CFG, n_envs=1)
    return PPO("MlpPolicy", env, seed=0, n_steps=8, batch_size=40, n_epochs=1, device="cpu",
               policy_kwargs={"net_arch": [8]})


def test_the_watch_sees_sb3s_default_logger(tmpdir_watch: Path):
    _tiny_ppo().learn(40)  # the control: SB3's default, what the trainers must avoid
    assert len(_sb3_folders(tmpdir_watch)) == 1


def test_quiet_logger_writes_nothing(tmpdir_watch: Path):
    model = _tiny_ppo()
    model.set_logger(quiet_logger())
    model.learn(80)
    assert model.num_timesteps == 80
    assert list(tmpdir_watch.iterdir()) == []


def test_train_and_the_recurrent_learner_leave_no_sb3_folder(tmp_path: Path, tmpdir_watch: Path):
    smoke = {
        "algo": "ppo", "env": {"target": "random", "horizon": 50}, "n_envs": 2,
        "policy_kwargs": {"net_arch": [16]}, "algo_kwargs": {"n_steps": 10, "batch_size": 50, "n_epochs": 1},
        "checkpoint_freq": 100,
    }
    p = tmp_path / "smoke.yml"
    p.write_text(yaml.safe_dump(smoke))
    train("ppo", p, 100, tmp_path / "run", seed=0, progress=False)
    assert (tmp_path / "run" / "tb").is_dir()  # the run's own TensorBoard log
    cfg = st.StudyConfig.quick().replace(n_envs=1, n_steps=8, batch_size=40, n_epochs=1, train_horizon=20)
    spec = next(u for u in st.study_units(cfg) if u["policy"] == "recurrent-ppo")
    spec = {**spec, "timesteps": 40}
    st._train_recurrent(spec, tmp_path / "rec")
    assert (tmp_path / "rec" / "policy.safetensors").is_file()
    assert _sb3_folders(tmpdir_watch) == []
