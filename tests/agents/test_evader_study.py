"""Learning an evasive target (agents.evader.train) and the experts-vs-evaders study (enclose evader)."""

import json

import numpy as np
import pytest

from agents.evader.study import lost_events
from agents.evader.train import TargetVecEnv
from baselines.expert import make_expert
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




def test_a_finished_training_is_reused_only_with_the_same_settings(tmp_path):
    from agents.evader.study import StudySettings, _finished_training

    s = StudySettings(timesteps=5000, n_envs=4, warm_start_steps=10)
    rec = {"timesteps": 5120, "n_envs": 4, "seed": 0, "horizon": s.horizon, "warm_start": {"samples": 40}}
    (tmp_path / "evader_training.json").write_text(json.dumps(rec))
    assert _finished_training(tmp_path, s) is None  # no model file
    (tmp_path / "evader.safetensors").write_bytes(b"x")
    assert _finished_training(tmp_path, s) == rec
    for change in ({"timesteps": 9000}, {"n_envs": 8}, {"seed": 1}, {"warm_start_steps": 0}, {"horizon": 50}):
        assert _finished_training(tmp_path, StudySettings(**{**s.__dict__, **change})) is None
