"""Training smoke runs in a subprocess (model, checkpoint, logs, config and command written; --resume
continues the step count and keeps the command history), save/load giving identical deterministic
actions, and run-folder hygiene (a failed run leaves no folder; too few time steps are refused)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import PPO

from agents.evaluation.evaluate import load_model_policy
from agents.models.format import read_description
from enclose_env.core import OBS_DIM
from agents.sb3.train import atomic_save_model, latest_checkpoint, load_config, train

torch.set_num_threads(1)

SMOKE = {
    "algo": "ppo",
    "env": {"target": "random", "horizon": 50},
    "n_envs": 2,
    "policy_kwargs": {"net_arch": [16, 16]},
    "algo_kwargs": {"n_steps": 10, "batch_size": 50, "n_epochs": 1},
    "checkpoint_freq": 100,
    "validation": {"n_envs": 2, "freq": 150},
    "bc": {"n_envs": 2, "steps": 20, "heldout_steps": 10, "epochs": 2, "batch_size": 64, "log_std": -2.0},
    "dagger": {"iterations": 1, "steps": 10},
    "finetune": {"learning_rate": 1.0e-4, "critic_warmup_rollouts": 1, "bc_steps": 2, "bc_batch_size": 32},
}


def _enclose(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-c", "from enclose_cli.main import main; main()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=False)


@pytest.fixture
def smoke_config(tmp_path: Path) -> Path:
    p = tmp_path / "smoke.yml"
    p.write_text(yaml.safe_dump(SMOKE))
    return p


@pytest.mark.slow
def test_train_smoke_subprocess_and_resume(tmp_path: Path, smoke_config: Path):
    run = tmp_path / "run"
    res = _enclose(
        "train",
        "--algo",
        "ppo",
        "--config",
        str(smoke_config),
        "--timesteps",
        "300",
        "--out",
        str(run),
        "--seed",
        "3",
        "--warm-start",
        "expert:rigid",
        "--dagger",
    )
    assert res.returncode == 0, res.stderr
    for name in (
        "model.zip",
        "model.safetensors",
        "best_model.zip",
        "best_model.safetensors",
        "validation.json",
        "config.yml",
        "command.json",
        "timing.json",
        "warm_start.json",
    ):
        assert (run / name).is_file(), name
    (cmd,) = json.loads((run / "command.json").read_text())
    assert cmd["seed"] == 3 and cmd["argv"][:2] == ["enclose", "train"] and cmd["warm_start"] == "expert:rigid"
    assert yaml.safe_load((run / "config.yml").read_text())["env"]["horizon"] == 50
    events = list((run / "tb").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    ck = latest_checkpoint(run)
    assert ck is not None and ck.name == "model_300_steps.safetensors"  # 3 rollouts of 10 steps x 10 slots
    assert ck.with_suffix(".zip").is_file() and len(list((run / "checkpoints").iterdir())) == 6  # 100, 200, 300
    timing = json.loads((run / "timing.json").read_text())
    assert timing["total_timesteps"] == 300 and 0 < timing["env_fraction"] < 1
    warm = json.loads((run / "warm_start.json").read_text())
    assert warm["heldout_error_after_bc"] < warm["heldout_error_before"]
    assert not list(run.glob(".*tmp*"))  # atomic writes leave no temporary files

    # no --config: a resumed run reads its own config.yml
    res = _enclose(
        "train",
        "--algo",
        "ppo",
        "--timesteps",
        "600",
        "--resume",
        str(run),
        "--seed",
        "3",
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert read_description(run / "model.safetensors")["num_timesteps"] == 600
    assert read_description(run / "model.safetensors")["training"]["warm_start"] == "expert:rigid"
    assert latest_checkpoint(run).name == "model_600_steps.safetensors"
    timing = json.loads((run / "timing.json").read_text())
    assert timing["timesteps_this_run"] == 300 and timing["total_timesteps"] == 600
    first, cmd = json.loads((run / "command.json").read_text())  # the history keeps the original argv
    assert first["argv"][first["argv"].index("--timesteps") + 1] == "300" and first["resume"] is None
    assert cmd["resumed_from_steps"] == 300 and cmd["config"] == str(run / "config.yml")
    assert cmd["resumed_from"] == str(run / "model.safetensors")  # as new as the last checkpoint: the final model


def test_train_sac_smoke(tmp_path: Path):
    cfg = dict(
        SMOKE,
        algo="sac",
        algo_kwargs={"buffer_size": 2000, "learning_starts": 50, "batch_size": 32},
        policy_kwargs={"net_arch": [16]},
    )
    p = tmp_path / "sac.yml"
    p.write_text(yaml.safe_dump(cfg))
    path = train("sac", p, 200, tmp_path / "sac", seed=0, progress=False)
    assert path.is_file() and load_model_policy(path).num_timesteps >= 200


def test_save_load_identical_deterministic_actions(tmp_path: Path, smoke_config: Path):
    cfg = load_config(smoke_config)
    path = train("ppo", smoke_config, 100, tmp_path / "r", seed=1, progress=False)
    assert path == tmp_path / "r" / "model.safetensors"
    a = load_model_policy(path)  # ours, no pickle
    model = PPO.load(path.with_suffix(".zip"), device="cpu")  # SB3's, beside it
    obs = np.random.default_rng(0).uniform(-1, 1, (40, OBS_DIM)).astype(np.float32)
    atomic_save_model(model, tmp_path / "again.zip")
    with pytest.warns(UserWarning, match="pickle"):
        b = load_model_policy(tmp_path / "again.zip", algo="ppo", trust_pickle=True)
    c = load_model_policy(tmp_path / "r")  # a run directory means its model.safetensors
    act_a, _ = a.predict(obs)
    np.testing.assert_array_equal(act_a, b.predict(obs)[0])
    np.testing.assert_array_equal(act_a, c.predict(obs)[0])
    np.testing.assert_array_equal(act_a, np.clip(model.predict(obs, deterministic=True)[0], -1, 1))
    assert cfg["n_envs"] == 2


def test_resume_from_the_final_model_without_checkpoints(tmp_path: Path, smoke_config: Path):
    run = tmp_path / "r"
    train("ppo", smoke_config, 200, run, seed=1, progress=False)
    shutil.rmtree(run / "checkpoints")
    path = train("ppo", smoke_config, 400, run, seed=1, progress=False, resume=run)
    assert read_description(path)["num_timesteps"] == 400
    hist = json.loads((run / "command.json").read_text())
    assert [h["resumed_from_steps"] for h in hist] == [0, 200] and hist[1]["resumed_from"] == str(run / "model.safetensors")
    with pytest.raises(ValueError, match="not above the 400 steps"):
        train("ppo", smoke_config, 400, run, progress=False, resume=run)
    with pytest.raises(ValueError, match="already holds a run"):
        train("ppo", smoke_config, 400, run, progress=False)
    # a run of SB3 zips alone resumes only when trusted
    for p in [*run.rglob("*.safetensors")]:
        p.unlink()
    with pytest.raises(ValueError, match="--trust-pickle"):
        train("ppo", smoke_config, 600, run, progress=False, resume=run)
    with pytest.warns(UserWarning, match="pickle"):
        path = train("ppo", smoke_config, 600, run, progress=False, resume=run, trust_pickle=True)
    assert read_description(path)["num_timesteps"] == 600


def test_timesteps_below_one_rollout_are_refused_and_rounded_up_to_whole_rollouts(tmp_path: Path, smoke_config: Path):
    # the default config: a PPO rollout is n_steps 128 x 16 envs x 5 robots = 10240 time steps
    res = _enclose("train", "--algo", "ppo", "--timesteps", "2560", "--out", str(tmp_path / "d"))
    assert res.returncode == 2 and not (tmp_path / "d").exists()
    text = " ".join(res.stderr.split())
    assert "n_steps 128 x n_envs 16 x 5 robots) = 10240" in text and "--timesteps >= 10240" in text, text
    assert "Traceback" not in text
    # smoke config: rollouts of 10 x 2 x 5 = 100; 250 trains 300, one checkpoint per 100
    path = train("ppo", smoke_config, 250, tmp_path / "s", progress=False)
    assert read_description(path)["num_timesteps"] == 300
    assert sorted(p.name for p in (tmp_path / "s" / "checkpoints").glob("*.safetensors")) == [
        f"model_{n}_steps.safetensors" for n in (100, 200, 300)
    ]


def test_a_failed_run_leaves_no_folder(tmp_path: Path, smoke_config: Path, monkeypatch):
    out = tmp_path / "a" / "b"
    with pytest.raises(ValueError, match="strategy"):
        train("ppo", smoke_config, 100, out, warm_start_expert="expert:nonsense", progress=False)
    assert not (tmp_path / "a").exists()

    import agents.sb3.train as mod

    def boom(self):
        raise RuntimeError("injected failure inside learn()")

    monkeypatch.setattr(mod.TqdmCallback, "_on_step", boom)
    with pytest.raises(RuntimeError, match="injected"):
        train("ppo", smoke_config, 100, out, progress=False)
    assert not (tmp_path / "a").exists()


def test_bad_training_arguments(tmp_path: Path, smoke_config: Path):
    with pytest.raises(ValueError, match="algo"):
        train("a2c", smoke_config, 10, tmp_path / "x")
    with pytest.raises(ValueError, match="timesteps"):
        train("ppo", smoke_config, 0, tmp_path / "x")
    with pytest.raises(ValueError, match="seed"):
        train("ppo", smoke_config, 10, tmp_path / "x", seed=10**7)
    bad = tmp_path / "bad.yml"
    bad.write_text(yaml.safe_dump({"env": {"no_such_field": 1}}))
    with pytest.raises(ValueError, match="unknown config key"):
        load_config(bad)
    bad.write_text(yaml.safe_dump({"algo_kwarg": {}}))
    with pytest.raises(ValueError, match="known keys"):
        load_config(bad)
    with pytest.raises(ValueError, match="resume"):
        train("ppo", smoke_config, 10, tmp_path / "y", resume=tmp_path)
    res = _enclose("train", "--algo", "ppo", "--config", str(smoke_config), "--timesteps", "10")
    assert res.returncode == 2 and "--out" in res.stderr


def test_reward_scale_multiplies_every_reward_and_nothing_else():
    from agents.sb3.train import make_vec_env, training_env_config

    base = {"env": {"target": "random", "horizon": 30, "robot_safety_radius": 3.0}, "n_envs": 2}
    scaled = {**base, "reward_scale": 0.05}
    w0, w1 = training_env_config(base).reward, training_env_config(scaled).reward
    for f in ("fov", "fov_excess", "formation", "control", "collision"):
        assert getattr(w1, f) == pytest.approx(0.05 * getattr(w0, f))
    envs = [make_vec_env(c) for c in (base, scaled)]
    rng = np.random.default_rng(3)
    for e in envs:
        e.seed(7)
    o0, o1 = envs[0].reset(), envs[1].reset()
    total = 0.0
    for _ in range(25):
        a = rng.uniform(-1, 1, (envs[0].num_envs, 2)).astype(np.float32)
        o0, r0, d0, _ = envs[0].step(a)
        o1, r1, d1, _ = envs[1].step(a)
        np.testing.assert_array_equal(o0, o1)  # the same worlds: only the reward differs
        np.testing.assert_allclose(r1, 0.05 * r0, rtol=1e-5, atol=1e-7)  # float32 rewards
        total += float(np.abs(r0).sum())
    assert total > 0.0  # out of view / formation / collision terms were actually exercised
    for bad in (0.0, -1.0, True, "1", 1e9):
        with pytest.raises(ValueError, match="reward_scale"):
            training_env_config({**base, "reward_scale": bad})


def test_one_writer_per_run_folder(tmp_path: Path, smoke_config: Path):
    """A second run into a folder that a run is writing is refused in one line and touches nothing;
    the lock dies with its holder, and a folder with an empty checkpoints/ (a run stopped before its
    first checkpoint) takes a new run."""
    from agents.models.run_files import LOCK_NAME, RunFolderBusy, RunLock

    run = tmp_path / "run"
    run.mkdir()
    (run / "keep.txt").write_text("the other run's file")
    with RunLock(run):
        with pytest.raises(RunFolderBusy, match=f"pid {os.getpid()}") as exc:
            train("ppo", smoke_config, 100, run, seed=1, progress=False)
        assert "\n" not in str(exc.value)
        assert sorted(p.name for p in run.iterdir()) == sorted([LOCK_NAME, "keep.txt"])
    (run / "checkpoints").mkdir()  # what a run stopped before its first checkpoint leaves
    path = train("ppo", smoke_config, 100, run, seed=1, progress=False)
    assert path.is_file() and (run / "keep.txt").is_file()
    # another process may hold it now that this run has finished
    with RunLock(run):
        pass


@pytest.mark.slow
def test_sigterm_before_the_first_checkpoint_leaves_no_folder(tmp_path: Path):
    import signal
    import time

    run = tmp_path / "run"
    cfg = tmp_path / "no_checkpoint.yml"  # the first checkpoint far beyond the signal
    cfg.write_text(yaml.safe_dump({**SMOKE, "checkpoint_freq": 10**8, "validation": {"n_envs": 2, "freq": 10**8}}))
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-c", "from enclose_cli.main import main; main()", "train", "--algo", "ppo",
           "--config", str(cfg), "--timesteps", "2000000", "--out", str(run), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 240
        while not (run / "command.json").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert (run / "command.json").exists(), proc.stderr.read().decode() if proc.poll() is not None else "no run"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert not run.exists()  # nothing to resume, nothing left behind
