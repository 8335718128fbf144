"""BenchMARL MAPPO / IPPO on the env (extra ``marl``): a tiny training run each, exported to our
format, loaded back with torch alone and evaluated. Skipped where the extra is not installed."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agents.benchmarl.task import load_task_config, require_marl

TINY = {"horizon": 50}


def test_task_config_is_validated():
    assert load_task_config()["n_robots"] == 5
    with pytest.raises(ValueError, match="n_robots"):
        load_task_config(n_robots=0)


def test_missing_extra_is_said_with_the_install_command(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "benchmarl" else real(name, *a))
    with pytest.raises(ImportError, match=r"enclose-env\[marl\]"):
        require_marl()


def test_default_n_envs_divides_the_batch():
    from agents.benchmarl.task import MAX_AUTO_ENVS, default_n_envs

    for fpb in (1, 97, 100, 6000, 6400, 12345):
        n = default_n_envs(fpb)
        assert fpb % n == 0 and 1 <= n <= MAX_AUTO_ENVS
        assert not any(fpb % m == 0 for m in range(n + 1, MAX_AUTO_ENVS + 1))
    assert default_n_envs(97) == 1


@pytest.fixture(scope="module")
def marl():
    pytest.importorskip("benchmarl")
    pytest.importorskip("torchrl")
    import torch

    torch.set_num_threads(1)
    from agents.benchmarl import task as benchmarl_task

    return benchmarl_task


def _train(marl, algo, tmp_path):
    exp = marl.make_experiment(
        algo, TINY, frames=200, frames_per_batch=100, minibatch_size=50, minibatch_iters=2,
        out_dir=tmp_path / algo, hidden=(32, 32), seed=3,
    )
    before = [w.copy() for w, _ in marl.actor_layers(exp)]
    exp.run()
    return exp, before


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_train_export_load_evaluate(marl, algo, tmp_path):
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    exp, before = _train(marl, algo, tmp_path)
    assert exp.total_frames == 200
    after = marl.actor_layers(exp)
    assert any(not np.array_equal(b, a) for b, (a, _) in zip(before, after)), "training left the actor unchanged"
    # the task's spec: one group of 5 robots with our observation, and the env's state(); the env is
    # batched: num_envs envs in one TorchRL env
    env = exp.task.get_env_fun(1, True, 0, "cpu")()
    assert tuple(env.batch_size) == (1,)
    assert exp.task.group_map(env) == {"robots": [f"robot_{i}" for i in range(5)]}
    td = env.reset()
    obs = td["robots", "observation"]
    assert tuple(obs.shape) == (1, 5, 26)
    np.testing.assert_array_equal(td["state"].numpy(), obs.numpy().reshape(1, -1))
    critic_keys = {k for m in exp.losses["robots"].critic_network.modules() for k in getattr(m, "in_keys", [])}
    assert ("state" in critic_keys) == (algo == "mappo")

    path = marl.export_policy(exp, tmp_path / f"{algo}.safetensors", training={"algo": algo})
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        ref = exp.policy(td.clone())["robots", "action"].numpy()

    # a fresh interpreter: load through our loader and evaluate, with no BenchMARL/TorchRL imported
    script = textwrap.dedent(f"""
        import json, sys
        import numpy as np
        from agents.evaluation.evaluate import EvalBank, evaluate_policies, load_model_policy
        pol = load_model_policy({str(path)!r})
        act, _ = pol.predict(np.load({str(tmp_path / "obs.npy")!r}))
        res = evaluate_policies({{"{algo}": pol}}, EvalBank(n_random=2, horizon=30))
        assert not any(m in sys.modules for m in ("benchmarl", "torchrl", "tensordict"))
        print(json.dumps({{"act": act.tolist(), "algo": pol.algorithm, "n": len(res.episodes)}}))
    """)
    np.save(tmp_path / "obs.npy", obs.numpy().reshape(5, 26))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=Path(__file__).parents[2])
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["algo"] == "mlp" and got["n"] == 3  # the paper scenario + 2 random targets
    np.testing.assert_allclose(np.asarray(got["act"]), ref.reshape(5, 2), atol=1e-6)


def test_batched_task_matches_the_pettingzoo_task(marl, tmp_path):
    """The batched task's env has batch [num_envs], the earlier (PettingZoo) task's none; BenchMARL sees
    the same observation, state and action specs from both, and env b of the batch seeded s starts
    where the PettingZoo env seeded s + b does. The experiment collects from one batched env."""
    import torch

    batched, serial = marl.make_task(TINY), marl.make_task(TINY, env="pettingzoo")
    b_env = batched.get_env_fun(3, True, 5, "cpu")()
    assert tuple(b_env.batch_size) == (3,)
    for k in range(3):
        p_env = serial.get_env_fun(1, True, 5 + k, "cpu")()
        assert tuple(p_env.batch_size) == ()
        for spec in ("observation_spec", "state_spec", "action_spec"):
            assert getattr(batched, spec)(b_env) == getattr(serial, spec)(p_env), spec
        assert torch.equal(b_env.reset()["robots", "observation"][k], p_env.reset()["robots", "observation"])
    exp = marl.make_experiment("mappo", TINY, frames=100, frames_per_batch=100, minibatch_size=50, minibatch_iters=1,
                               out_dir=tmp_path / "b", hidden=(8,), seed=0)
    env = exp.env_func()
    assert tuple(env.batch_size) == (marl.default_n_envs(100),) and "SerialEnv" not in repr(env)
    with pytest.raises(ValueError, match="env"):
        marl.make_task(TINY, env="gym")


def test_mlp_architecture_against_numpy(tmp_path):
    """The model format's mlp entry (no BenchMARL needed): the loaded actor's action is tanh of the
    first two outputs of the layers, computed here in numpy; a foreign activation is refused."""
    from agents.evaluation.evaluate import load_model_policy
    from agents.models.mlp import save_mlp_policy
    from agents.models.format import ModelFileError, load_policy
    from enclose_env.envs.parallel_env import EncloseParallelEnv

    env = EncloseParallelEnv()
    width = env.observation_space("robot_0").shape[0]
    rng = np.random.default_rng(0)
    sizes = [width, 16, 8, 4]
    layers = [(rng.normal(size=(b, a)).astype(np.float32) * 0.5, rng.normal(size=b).astype(np.float32))
              for a, b in zip(sizes[:-1], sizes[1:])]
    path = save_mlp_policy(layers, "tanh", env.observation_space("robot_0"), env.action_space("robot_0"),
                           tmp_path / "m.safetensors", num_timesteps=10)
    obs, _ = env.reset(seed=1)
    x = np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)
    h = x
    for i, (w, b) in enumerate(layers):
        h = h @ w.T.astype(np.float64) + b
        if i < len(layers) - 1:
            h = np.tanh(h)
    ref = np.tanh(h[:, :2])
    act, _ = load_model_policy(path).predict(x.astype(np.float32))
    np.testing.assert_allclose(act, ref, atol=1e-5)

    bad = save_mlp_policy(layers, "tanh", env.observation_space("robot_0"), env.action_space("robot_0"),
                          tmp_path / "bad.safetensors", num_timesteps=10)
    from safetensors.torch import load_file, save_file
    from safetensors import safe_open

    with safe_open(str(bad), framework="pt") as fh:
        desc = json.loads(fh.metadata()["enclose"])
    desc["network"]["activation"] = "os.system"
    save_file(load_file(str(bad)), str(bad), metadata={"enclose": json.dumps(desc)})
    with pytest.raises(ModelFileError, match="activation"):
        load_policy(bad)




