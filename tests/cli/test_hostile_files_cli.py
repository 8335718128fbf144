"""Crafted files at the CLI: each is refused with exit 2 and one line on stderr (no traceback), and the
process stays within max(4 x the file's size, 256 MiB) of resident memory above the same command
refusing a tiny bad file of the same kind (its baseline: the same imports). Each command runs in a
fresh wrapper process whose only child is the CLI, so ``ru_maxrss`` of RUSAGE_CHILDREN is that
child's peak; the child also runs under an address-space limit (RLIMIT_AS) so that a regression
fails the test instead of the machine (docs/reliability.md)."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml
from numpy.lib import format as npformat

ROOT = Path(__file__).resolve().parents[2]
AS_LIMIT = 6 << 30  # address space of the child: numba and torch map far more than they touch
FLOOR = 256 << 20
WRAPPER = r"""
import json, resource, subprocess, sys
limit = int(sys.argv[1])
def cap():
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
p = subprocess.run(sys.argv[2:], capture_output=True, text=True, preexec_fn=cap, timeout=280)
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
print(json.dumps({"rc": p.returncode, "stderr": p.stderr, "stdout": p.stdout[-4000:], "rss": rss}))
"""
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def enclose(*args: str, env: dict | None = None) -> dict:
    """Run ``enclose ARGS`` in a fresh wrapper; returns rc, stderr, stdout and the child's peak RSS."""
    cmd = [sys.executable, "-c", WRAPPER, str(AS_LIMIT), sys.executable, "-m", "enclose_cli.main", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, env={**ENV, **(env or {})}, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def assert_refused(res: dict, *needles: str) -> None:
    lines = res["stderr"].strip().splitlines()
    assert res["rc"] == 2, res
    assert len(lines) == 1 and lines[0].startswith("error: "), res["stderr"][-2000:]
    assert "Traceback" not in res["stderr"] + res["stdout"]
    for n in needles:
        assert n in lines[0], (n, lines[0])


def assert_bounded(res: dict, base: dict, path: Path) -> None:
    allowed = max(4 * path.stat().st_size, FLOOR)
    assert res["rss"] - base["rss"] <= allowed, (res["rss"] - base["rss"], allowed)


def inflating_member(src: Path, dst: Path, key: str, nbytes: int) -> Path:
    """A copy of the .npz/zip ``src`` whose member ``key`` is a float64 .npy of ``nbytes`` zeros, deflated
    (about 1000:1: a small file that inflates to ``nbytes``)."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zo:
        for info in zi.infolist():
            if info.filename != key:
                zo.writestr(info.filename, zi.read(info.filename))
        with zo.open(key, "w", force_zip64=True) as fh:
            if key.endswith(".npy"):
                npformat.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (nbytes // 8,)})
            chunk, left = bytes(1 << 22), nbytes
            while left > 0:
                fh.write(chunk[: min(left, len(chunk))])
                left -= len(chunk)
    return dst


# ---------------------------------------------------------------------------------------- target CSV
@pytest.fixture(scope="module")
def csv_base(tmp_path_factory) -> dict:
    bad = tmp_path_factory.mktemp("csv") / "bad.csv"
    bad.write_text("t,v,omega\n0,1,x\n")
    res = enclose("simulate", "--target-csv", str(bad), "--horizon", "5")
    assert_refused(res, "not a number")
    return res


def test_csv_of_one_row_and_twenty_million_commas_is_refused_by_its_line_length(tmp_path, csv_base):
    path = tmp_path / "commas.csv"
    with path.open("wb") as fh:
        fh.write(b"t,v,omega\n0,1,0")
        fh.write(b"," * 20_000_000)
        fh.write(b"\n0.1,1,0\n")
    res = enclose("simulate", "--target-csv", str(path), "--horizon", "5")
    assert_refused(res, "line 2 is longer than the allowed 1048576 bytes")
    assert_bounded(res, csv_base, path)


@pytest.mark.parametrize("kind", ["sparse", "field", "header"])
def test_csv_huge_lines_are_refused_while_streaming(tmp_path, csv_base, kind):
    path = tmp_path / f"{kind}.csv"
    with path.open("wb") as fh:
        if kind == "sparse":  # a 2 GB file of one hole (no newline): nothing of it is held
            fh.write(b"t,v,omega\n0,1,0\n")
            fh.truncate(2 * 10**9)
        elif kind == "field":
            fh.write(b"t,v,omega\n0,1," + b"1" * 50_000_000 + b"\n")
        else:
            fh.write(b"t,v,omega," + b"x" * 50_000_000 + b"\n0,1,0\n")
    res = enclose("simulate", "--target-csv", str(path), "--horizon", "5")
    assert_refused(res, f"line {3 if kind == 'sparse' else 2 if kind == 'field' else 1} is longer than the allowed")
    assert res["rss"] - csv_base["rss"] <= FLOOR  # whatever the file's size: one chunk at a time


# ---------------------------------------------------------------------------------------- episode and plan NPZ
@pytest.fixture(scope="module")
def npz_files(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("npz")
    ep, plan = d / "ep.npz", d / "plan.npz"
    for args in (["simulate", "--horizon", "20", "--save", str(ep)], ["plan", "--out", str(plan)]):
        res = enclose(*args)
        assert res["rc"] == 0, res
    bad = d / "bad.npz"
    with zipfile.ZipFile(ep) as zi, zipfile.ZipFile(bad, "w") as zo:
        for info in zi.infolist():
            if info.filename != "d.npy":
                zo.writestr(info.filename, zi.read(info.filename))
    base = enclose("view", str(bad), "--out", str(d / "bad.html"))
    assert_refused(base, "lacks the key(s) ['d']")
    return {"ep": ep, "plan": plan, "base": base, "dir": d}


def test_episode_npz_that_inflates_to_600_mb_is_refused_by_its_declared_size(npz_files, tmp_path):
    bomb = inflating_member(npz_files["ep"], tmp_path / "bomb.npz", "d.npy", 600 << 20)
    assert bomb.stat().st_size < 8 << 20
    res = enclose("view", str(bomb), "--out", str(tmp_path / "bomb.html"))
    assert_refused(res, "member 'd.npy' inflates to", "more than the allowed 268435456")
    assert_bounded(res, npz_files["base"], bomb)
    assert not (tmp_path / "bomb.html").exists()


def test_plan_npz_that_inflates_is_refused_and_a_shape_lie_is_caught_from_the_header(npz_files, tmp_path):
    bomb = inflating_member(npz_files["plan"], tmp_path / "plan_bomb.npz", "ref_pose.npy", 600 << 20)
    res = enclose("view", str(npz_files["ep"]), str(bomb), "--out", str(tmp_path / "p.html"))
    assert_refused(res, "plan file", "member 'ref_pose.npy' inflates to")
    assert_bounded(res, npz_files["base"], bomb)
    # a header that claims a huge shape over a tiny member: refused before reading
    liar = tmp_path / "liar.npz"
    with zipfile.ZipFile(npz_files["plan"]) as zi, zipfile.ZipFile(liar, "w") as zo:
        for info in zi.infolist():
            data = zi.read(info.filename)
            if info.filename == "d.npy":
                fh = io.BytesIO()
                npformat.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)})
                data = fh.getvalue() + data[-64:]
            zo.writestr(info.filename, data)
    res = enclose("view", str(npz_files["ep"]), str(liar), "--out", str(tmp_path / "l.html"))
    assert_refused(res, "'d' declares shape (1000000, 1000000)")


# ---------------------------------------------------------------------------------------- model files
@pytest.fixture(scope="module")
def model_files(tmp_path_factory) -> dict:
    import torch
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file
    from stable_baselines3 import PPO

    from agents.models.format import TimeMaskedExtractor, save_policy
    from enclose_env.config import EnvConfig
    from enclose_env.envs.vec_env import EncloseVecEnv

    d = tmp_path_factory.mktemp("models")
    env = EncloseVecEnv(EnvConfig(horizon=20), n_envs=1)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, n_epochs=1, device="cpu", seed=0,
                policy_kwargs={"net_arch": {"pi": [16], "vf": [16]}, "activation_fn": torch.nn.Tanh,
                               "features_extractor_class": TimeMaskedExtractor, "share_features_extractor": True})
    good = save_policy(model, d / "good.safetensors", include_optimizer=False)
    with safe_open(str(good), framework="pt") as fh:
        desc = json.loads(fh.metadata()["enclose"])
    tensors = load_file(str(good))

    def craft(name: str, edit=None, meta: str | None = None) -> Path:
        doc = json.loads(json.dumps(desc))
        if edit is not None:
            edit(doc)
        path = d / f"{name}.safetensors"
        save_file(tensors, str(path), metadata={"enclose": meta if meta is not None else json.dumps(doc)})
        return path

    files = {
        "good": good,
        "wide": craft("wide", lambda doc: doc["policy_kwargs"].update(net_arch={"pi": [20000, 20000]})),
        "pk_list": craft("pk_list", lambda doc: doc.update(policy_kwargs=[1])),
        "space_list": craft("space_list", lambda doc: doc.update(observation_space=[1])),
        "bad_algo": craft("bad_algo", lambda doc: doc.update(algorithm="mlp", network={"sizes": "x", "activation": "tanh"})),
        "deep": craft("deep", meta="[" * 200_000 + "]" * 200_000),
    }
    files["base"] = enclose("simulate", "--policy", str(files["bad_algo"]), "--horizon", "5")
    assert_refused(files["base"], "network.sizes")
    return files


@pytest.mark.slow
def test_model_header_with_a_huge_net_arch_is_refused_before_building(model_files):
    path = model_files["wide"]
    res = enclose("simulate", "--policy", str(path), "--horizon", "5", env={"ENCLOSE_MAX_MEMORY": "512M"})
    assert_refused(res, "builds a network of at least 400600029 parameters", "holds 995 policy values")
    assert_bounded(res, model_files["base"], path)


@pytest.mark.slow
@pytest.mark.parametrize("name, needle", [("pk_list", "policy_kwargs = [1] must be a mapping"),
                                          ("space_list", "observation_space = [1] must be a Box"),
                                          ("deep", "nests deeper than 100 levels")])
def test_model_header_types_are_checked_in_simulate_and_evaluate(model_files, tmp_path, name, needle):
    path = model_files[name]
    res = enclose("simulate", "--policy", str(path), "--horizon", "5")
    assert_refused(res, needle)
    assert_bounded(res, model_files["base"], path)
    res = enclose("evaluate", "--policy", str(path), "--out", str(tmp_path / "ev"), "--n-random", "0")
    assert_refused(res, needle)


# ---------------------------------------------------------------------------------------- SB3 zip and YAML
@pytest.fixture(scope="module")
def smoke_config(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("yaml") / "smoke.yml"
    p.write_text(yaml.safe_dump({"algo": "ppo", "env": {"target": "random", "horizon": 50}, "n_envs": 1,
                                 "policy_kwargs": {"net_arch": [8]},
                                 "algo_kwargs": {"n_steps": 8, "batch_size": 8, "n_epochs": 1}}))
    return p


@pytest.fixture(scope="module")
def train_base(smoke_config) -> dict:
    bad = smoke_config.parent / "bad.yml"
    bad.write_text("n_envs: 2.5\n")
    res = enclose("train", "--algo", "ppo", "--config", str(bad), "--timesteps", "8", "--no-progress",
                  "--out", str(bad.parent / "never"))
    assert_refused(res, "n_envs")
    return res


@pytest.mark.slow
@pytest.mark.parametrize("trust", [False, True])
def test_sb3_zip_whose_data_inflates_is_refused_by_its_declared_size(tmp_path, smoke_config, train_base, trust):
    run = tmp_path / "run"
    run.mkdir()
    src = tmp_path / "small.zip"
    with zipfile.ZipFile(src, "w") as zf:
        zf.writestr("data", json.dumps({"num_timesteps": 8}))
        zf.writestr("policy.pth", b"")
    bomb = inflating_member(src, run / "model.zip", "data", 600 << 20)
    args = ["train", "--algo", "ppo", "--config", str(smoke_config), "--timesteps", "16", "--no-progress",
            "--resume", str(run), "--out", str(run)] + (["--trust-pickle"] if trust else [])
    res = enclose(*args)
    assert_refused(res, "member 'data' inflates to 629145600 bytes")
    assert_bounded(res, train_base, bomb)


LAUGHS = "validation:\n  a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"  a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]\n" for i in range(1, 9))


@pytest.mark.slow
@pytest.mark.parametrize("text, needle", [
    (LAUGHS, "the alias *a0 is not allowed"),
    ("env: " + "[" * 50_000 + "]" * 50_000 + "\n", "nests deeper than 100 levels"),
    ("".join(" " * i + f"k{i}:\n" for i in range(2000)) + " " * 2000 + "k: 1\n", "nests deeper than 100 levels"),
])
def test_training_yaml_with_aliases_or_deep_nesting_is_one_line(tmp_path, train_base, text, needle):
    path = tmp_path / "hostile.yml"
    path.write_text(text)
    res = enclose("train", "--algo", "ppo", "--config", str(path), "--timesteps", "8", "--no-progress",
                  "--out", str(tmp_path / "o"))
    assert_refused(res, needle)
    assert_bounded(res, train_base, path)


@pytest.mark.parametrize("text, needle", [
    ("algo: ppo\nseeds: " + "[" * 50_000 + "]" * 50_000 + "\n", "nests deeper than 100 levels"),
    ("a: &a [1, 2]\nseeds: *a\n", "the alias *a is not allowed"),
])
def test_sweep_file_with_aliases_or_deep_nesting_is_one_line(tmp_path, text, needle):
    path = tmp_path / "sweep.yml"
    path.write_text(text)
    res = enclose("sweep", str(path), "--out", str(tmp_path / "o"))
    assert_refused(res, needle)
