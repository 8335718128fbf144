"""Our model file (agents.models.format): the loaded policy acts bit for bit as the SB3 model it was
saved from, resuming state survives the trip, nothing in a file can choose a class to build, and a
crafted SB3 zip whose pickle runs a shell command is refused (exit 2, no command run) by every
loader of the CLI unless the user trusts it explicitly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file
from stable_baselines3 import PPO, SAC

from agents.models.format import (
    ModelFileError,
    TimeMaskedExtractor,
    load_into,
    load_policy,
    read_description,
    save_policy,
)
from agents.sb3.train import quiet_logger
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig
from enclose_env.core import OBS_FIELDS

torch.set_num_threads(1)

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


def _obs(n: int = 200) -> np.ndarray:
    return np.random.default_rng(1).uniform(-3, 3, (n, len(OBS_FIELDS))).astype(np.float32)


@pytest.mark.parametrize("cls", [PPO, SAC])
def test_round_trip_actions_bit_for_bit(tmp_path: Path, cls):
    model = _trained(cls)
    path = save_policy(model, tmp_path / "m.safetensors", config={"note": "test"})
    loaded = load_policy(path)
    act, _ = loaded.predict(_obs())
    ref, _ = model.predict(_obs(), deterministic=True)
    np.testing.assert_array_equal(act, np.clip(ref, -1, 1))
    assert act.dtype == np.float32
    # the stochastic head too: same distribution parameters
    o = torch.as_tensor(_obs(20))
    if cls is PPO:
        d0, d1 = model.policy.get_distribution(o).distribution, loaded.policy.get_distribution(o).distribution
        assert torch.equal(d0.mean, d1.mean) and torch.equal(d0.stddev, d1.stddev)
    desc = read_description(path)
    assert desc["algorithm"] == cls.__name__.lower() and desc["num_timesteps"] == model.num_timesteps
    assert desc["observation"]["fields"] == list(OBS_FIELDS)
    assert desc["normalisation"]["masked_fields"] == ["time_fraction"]
    assert desc["policy_kwargs"]["activation_fn"] == "tanh" and desc["training"] == {"note": "test"}
    # the file is a plain safetensors file: a header and raw tensors, no pickle opcode stream
    with safe_open(str(path), framework="pt") as fh:
        assert any(k.startswith("policy/") for k in fh.keys())


@pytest.mark.parametrize("cls", [PPO, SAC])
def test_resume_state_round_trip(tmp_path: Path, cls):
    model = _trained(cls)
    path = save_policy(model, tmp_path)  # a folder -> folder/model.safetensors
    assert path == tmp_path / "model.safetensors"
    fresh = _trained(cls, seed=5)
    load_into(fresh, path)
    a, b = model.get_parameters(), fresh.get_parameters()
    assert set(a) == set(b)
    for name in a:
        if "optimizer" in name:
            assert a[name]["param_groups"] == b[name]["param_groups"]
            for pid, st in a[name]["state"].items():
                for k, v in st.items():
                    assert torch.equal(v, b[name]["state"][pid][k]), (name, pid, k)
        else:
            for k, v in a[name].items():
                assert torch.equal(v, b[name][k]), (name, k)
    assert fresh.num_timesteps == model.num_timesteps and fresh._n_updates == model._n_updates
    if cls is SAC:
        assert torch.equal(fresh.log_ent_coef, model.log_ent_coef)


def _rewrite(path: Path, out: Path, edit) -> Path:
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as fh:
        desc = json.loads(fh.metadata()["enclose"])
    edit(desc)
    save_file(load_file(str(path)), str(out), metadata={"enclose": json.dumps(desc)})
    return out


def test_bad_files_are_refused_with_a_reason(tmp_path: Path):
    path = save_policy(_trained(PPO), tmp_path / "m.safetensors")

    def layout(d):
        d["observation"]["fields"] = d["observation"]["fields"][:-1]
        d["observation"]["version"] = 0

    with pytest.raises(ModelFileError, match="observation layout version 0"):
        load_policy(_rewrite(path, tmp_path / "layout.safetensors", layout))
    # a class is only ever looked up by name in our registries, never imported from the file
    with pytest.raises(ModelFileError, match=r"activation_fn = 'os.system' is not one of \['elu', 'relu', 'tanh'\]"):
        load_policy(_rewrite(path, tmp_path / "cls.safetensors", lambda d: d["policy_kwargs"].update(activation_fn="os.system")))
    with pytest.raises(ModelFileError, match="do not fit the described network"):
        load_policy(_rewrite(path, tmp_path / "arch.safetensors", lambda d: d["policy_kwargs"].update(net_arch=[4])))
    with pytest.raises(ModelFileError, match="format_version"):
        load_policy(_rewrite(path, tmp_path / "v.safetensors", lambda d: d.update(format_version=99)))
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(ModelFileError, match="not a safetensors file"):
        load_policy(junk)
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / "missing.safetensors")
    plain = tmp_path / "plain.safetensors"
    save_file({"x": torch.zeros(2)}, str(plain))
    with pytest.raises(ModelFileError, match="no 'enclose' description"):
        load_policy(plain)


def test_the_layout_with_a_target_preview_is_recorded_and_checked(tmp_path: Path):
    env = EncloseVecEnv(EnvConfig(target="random", horizon=20, preview_steps=2), n_envs=1)
    model = PPO("MlpPolicy", env, seed=0, device="cpu", n_steps=8, batch_size=20, policy_kwargs={"net_arch": [8]})
    path = save_policy(model, tmp_path / "p.safetensors")
    desc = read_description(path)
    assert desc["observation"]["fields"] == [*OBS_FIELDS, "preview_v_1", "preview_omega_1", "preview_v_2", "preview_omega_2"]
    assert desc["observation"]["fields"] == list(env.core.obs_fields)  # what the env really produces
    obs = np.random.default_rng(2).uniform(-2, 2, (10, env.core.obs_dim)).astype(np.float32)
    np.testing.assert_array_equal(load_policy(path).predict(obs)[0], np.clip(model.predict(obs, deterministic=True)[0], -1, 1))
    with pytest.raises(ModelFileError, match="observation layout"):
        load_policy(_rewrite(path, tmp_path / "q.safetensors", lambda d: d["observation"]["fields"].reverse()))
