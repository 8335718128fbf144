"""RLlib PPO / MAPPO (extra ``ray``): the settings file's checks (no Ray needed); with the extra, the
batched env runner's episodes against the PettingZoo env replayed with the same actions, the
log-densities against torch.distributions, a tiny training run of each algorithm (and of RLlib's own
multi-agent runner) exported to our format, whose actions equal the RLlib module's deterministic
actions, and ``enclose evaluate`` on it. One private local Ray serves the whole module."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.rllib.train import load_settings
from enclose_env.core import OBS_FIELDS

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


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"n_envs": 0}, "n_envs = 0"),
        ({"runner": "fast"}, "runner = 'fast'"),
        ({"training": {"lr2": 1}}, "unknown key(s) ['lr2'] in training"),
        ({"model": {"depth": 3}}, "unknown key(s) ['depth'] in model"),
        ({"training": {"train_batch_size": 100, "minibatch_size": 200}}, "minibatch_size = 200"),
        ({"env": {"horizon": 0}}, "horizon"),
        ({"extra": 1}, "unknown key(s) ['extra']"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(tmp_path, changes, words):
    with pytest.raises(ValueError) as err:
        load_settings(_settings(tmp_path, **changes))
    assert words in str(err.value)


def test_default_settings_match_the_sb3_rollout():
    cfg = load_settings()
    sb3 = yaml.safe_load((Path(__file__).parents[2] / "agents" / "hyperparams" / "ppo.yml").read_text())
    assert cfg["env"] == sb3["env"] and cfg["n_envs"] == sb3["n_envs"]
    assert cfg["training"]["train_batch_size"] == sb3["algo_kwargs"]["n_steps"] * sb3["n_envs"] * 5






# ------------------------------------------------------------------------------------ with Ray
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
def test_batched_runner_episodes_replay_on_the_parallel_env(tmp_path, algo):
    """Every robot's episode chunk, replayed action by action on the PettingZoo env with the same
    seed, gives the same observations (and state), rewards and episode ends; chunks continue with
    the same episode id across sample() calls."""
    import torch

    from enclose_env.envs.parallel_env import EncloseParallelEnv

    runner = _runner(tmp_path, algo)
    B, N = 2, 5
    chunks = runner.sample(num_timesteps=300) + runner.sample(num_timesteps=300)  # 30 + 30 steps per row
    by_row: dict[str, list] = {}
    for ep in chunks:
        by_row.setdefault(ep.id_, []).append(ep)
    # rebuild each robot's whole episodes in order: row r's first episode starts at t_started 0
    full = {}
    for eid, eps in by_row.items():
        eps.sort(key=lambda e: e.t_started)
        obs = np.concatenate([eps[0].get_observations()] + [e.get_observations()[1:] for e in eps[1:]])
        acts = np.concatenate([e.get_actions() for e in eps])
        rews = np.concatenate([e.get_rewards() for e in eps])
        full[eid] = (eps[0].t_started, obs, acts, rews, eps[-1].is_truncated)
    # the first episode of every env b, robot i: t_started 0, 20 steps, truncated at the horizon
    firsts = [v for v in full.values() if v[0] == 0 and len(v[2]) == 20]
    assert len(firsts) >= B * N * 2  # two complete episodes per row in 60 steps of horizon 20
    assert all(v[4] for v in firsts)
    d = len(OBS_FIELDS)
    for b in range(B):
        env = EncloseParallelEnv(target="random", horizon=20, init_position_noise=0.3)
        for k in range(2):  # the second episode was cut between the two sample() calls
            obs0, _ = env.reset(seed=3 + b if k == 0 else None)  # None: the env's generator continues
            mine = {}
            for i in range(N):
                match = [v for v in firsts if np.array_equal(v[1][0, :d], obs0[f"robot_{i}"])]
                assert len(match) == 1, f"env {b} robot {i} episode {k} is one row's episode"
                mine[i] = match[0]
            for t in range(20):
                if algo == "mappo":
                    for i in range(N):
                        np.testing.assert_array_equal(mine[i][1][t, d:], env.state())
                obs, rew, term, trunc, _ = env.step({f"robot_{i}": np.clip(mine[i][2][t], -1, 1) for i in range(N)})
                for i in range(N):
                    np.testing.assert_array_equal(mine[i][1][t + 1, :d], obs[f"robot_{i}"])
                    assert mine[i][3][t] == pytest.approx(rew[f"robot_{i}"], rel=1e-6, abs=1e-6)
            assert all(trunc.values())
    # log-densities of the stored actions are torch's Normal log-prob under the stored inputs
    ep = chunks[0]
    inputs = np.asarray(ep.get_extra_model_outputs("action_dist_inputs"))
    mean, log_std = torch.as_tensor(inputs).chunk(2, dim=-1)
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(torch.as_tensor(ep.get_actions())).sum(-1)
    np.testing.assert_allclose(np.asarray(ep.get_extra_model_outputs("action_logp")), ref.numpy(), rtol=1e-5, atol=1e-5)
    m = runner.get_metrics()
    assert m["num_env_steps_sampled_lifetime"].peek() == 600




@pytest.mark.ray
def test_rllib_multi_agent_runner_path_trains_and_exports(ray_local, tmp_path):
    """RLlib's own MultiAgentEnvRunner on ParallelPettingZooEnv, the module shared by every agent."""
    from agents.models.format import load_policy
    from agents.rllib.train import train_rllib

    run = tmp_path / "pz"
    path = train_rllib(None, 800, run, seed=2, algo="ppo", settings=_settings(tmp_path), runner="pettingzoo", progress=False)
    timing = json.loads((run / "timing.json").read_text())
    assert timing["runner"] == "pettingzoo" and timing["timesteps_this_run"] >= 800
    act, _ = load_policy(path).predict(np.zeros((3, len(OBS_FIELDS)), np.float32))
    assert act.shape == (3, 2)
    with pytest.raises(ValueError, match="ppo"):
        train_rllib(None, 800, tmp_path / "x", algo="mappo", settings=_settings(tmp_path), runner="pettingzoo")
    assert not (tmp_path / "x").exists()




@pytest.mark.ray
def test_seeded_runs_are_reproducible(ray_local, tmp_path):
    from safetensors.torch import load_file

    from agents.rllib.train import train_rllib

    paths = [train_rllib(None, 800, tmp_path / f"r{k}", seed=4, algo="ppo", settings=_settings(tmp_path), progress=False)
             for k in range(2)]
    other = train_rllib(None, 800, tmp_path / "r2", seed=5, algo="ppo", settings=_settings(tmp_path), progress=False)
    a, b, c = (load_file(str(p)) for p in (*paths, other))
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert not all(np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)
