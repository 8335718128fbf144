"""Model headers and run files read by the agents layer: types checked, the described network's size
checked against the file's tensors and the budget before anything is built, SB3 zip members and run
JSON bounded (docs/reliability.md)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from stable_baselines3 import PPO, SAC

from agents.models import format as fmt
from agents.models.run_files import command_history, resume_source, zip_steps
from enclose_env.config import EnvConfig
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.util.budget import MemoryBudgetError
from enclose_env.util.safe_load import UnsafeDocumentError

torch.set_num_threads(1)


@pytest.fixture(scope="module", params=["ppo", "sac"])
def saved(request, tmp_path_factory) -> Path:
    env = EncloseVecEnv(EnvConfig(horizon=20), n_envs=1)
    cls = PPO if request.param == "ppo" else SAC
    kw = dict(n_steps=8, batch_size=8) if cls is PPO else dict(buffer_size=100, learning_starts=1000)
    arch = {"pi": [16], "vf": [12]} if cls is PPO else {"pi": [16], "qf": [12]}
    model = cls("MlpPolicy", env, device="cpu", seed=0, policy_kwargs={"net_arch": arch}, **kw)
    return fmt.save_policy(model, tmp_path_factory.mktemp("m") / f"{request.param}.safetensors")


def _craft(src: Path, out: Path, edit) -> Path:
    with safe_open(str(src), framework="pt") as fh:
        desc = json.loads(fh.metadata()["enclose"])
    edit(desc)
    save_file(load_file(str(src)), str(out), metadata={"enclose": json.dumps(desc)})
    return out


def test_the_lower_bound_never_exceeds_a_real_files_tensors(saved):
    desc = fmt.read_description(saved)
    fmt.check_tensors(desc, saved)  # passes for what save_policy wrote
    held = sum(t.numel() for k, t in load_file(str(saved)).items() if k.startswith("policy/"))
    assert 0 < fmt.described_parameters(desc) <= held
    assert fmt.load_policy(saved).predict(torch.zeros(1, 26).numpy())[0].shape == (1, 2)


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["policy_kwargs"].update(net_arch={"pi": [20000, 20000]}), "builds a network of at least"),
    (lambda d: d["policy_kwargs"].update(n_critics=16, net_arch=[4096, 4096]), "builds a network of at least"),
    (lambda d: d.update(policy_kwargs=[1]), "policy_kwargs = [1] must be a mapping"),
    (lambda d: d["policy_kwargs"].update(net_arch=[10**9]), "layer widths, each an integer in [1, 65536]"),
    (lambda d: d["policy_kwargs"].update(net_arch={"pi": [8], "xx": [1]}), "unknown key(s) ['xx']"),
    (lambda d: d["policy_kwargs"].update(share_features_extractor="yes"), "must be true or false"),
    (lambda d: d["policy_kwargs"].update(evil=1), "policy_kwargs.evil is not a policy keyword"),
    (lambda d: d["policy_kwargs"].update(n_critics=10**6), "n_critics = 1000000 must be an integer in [1, 16]"),
    (lambda d: d.update(observation_space=[1]), "observation_space = [1] must be a Box"),
    (lambda d: d["action_space"].update(shape=[10**9]), "at most 65536 entries"),
    (lambda d: d["action_space"].update(low="x"), "action_space.low must be a list of 2 finite numbers"),
    (lambda d: d.update(observation="x"), "observation = 'x' must be a mapping"),
    (lambda d: d.update(num_timesteps=-1), "num_timesteps = -1 must be an integer"),
    (lambda d: d.update(optimizers=[1]), "optimizers must be a mapping"),
])
def test_bad_headers_are_one_line_model_file_errors(saved, tmp_path, edit, needle):
    path = _craft(saved, tmp_path / "bad.safetensors", edit)
    with pytest.raises(fmt.ModelFileError) as err:
        fmt.load_policy(path)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_building_beyond_the_memory_budget_is_refused_first(saved, monkeypatch):
    monkeypatch.setenv("ENCLOSE_MAX_MEMORY", "1K")
    with pytest.raises(MemoryBudgetError, match="parameters"):
        fmt.load_policy(saved)


def test_header_json_nested_200000_deep_or_with_infinity_is_refused(saved, tmp_path):
    for meta, needle in (("[" * 200_000 + "]" * 200_000, "nests deeper than 100 levels"),
                         ('{"format": Infinity}', "non-finite number Infinity")):
        path = tmp_path / "deep.safetensors"
        save_file(load_file(str(saved)), str(path), metadata={"enclose": meta})
        with pytest.raises(fmt.ModelFileError, match=needle):
            fmt.read_description(path)


def _bomb_zip(path: Path, size: int) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("data", "w") as fh:
            fh.write(b'{"num_timesteps": 8, "pad": "' + b" " * size + b'"}')
    return path


def test_sb3_zip_members_are_bounded_before_inflating(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    bomb = _bomb_zip(run / "model.zip", 20 << 20)  # 20 MiB of data: more than a run file may be
    with pytest.raises(UnsafeDocumentError, match=r"member 'data' inflates to \d+ bytes, more than the allowed 8388608"):
        zip_steps(bomb)
    with pytest.raises(UnsafeDocumentError, match="member 'data' inflates"):
        resume_source(run, trust_pickle=True)
    ok = _bomb_zip(tmp_path / "ok.zip", 10)
    assert zip_steps(ok) == 8
    with pytest.raises(UnsafeDocumentError, match="inflates to"):
        fmt.check_zip(bomb, "SB3 zip", 1 << 20)


def test_command_history_refuses_deep_json_and_tolerates_a_damaged_file(tmp_path):
    p = tmp_path / "command.json"
    p.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(UnsafeDocumentError, match="nests deeper than 100 levels"):
        command_history(p)
    p.write_text("{not json")
    assert command_history(p) == []
    p.write_text('[{"argv": ["enclose"]}]')
    assert command_history(p) == [{"argv": ["enclose"]}]
