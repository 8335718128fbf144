"""Fuzz every kind of file the CLI reads (target CSV, model header JSON, training YAML, episode NPZ, plan
NPZ): a valid file of each kind is mutated by hypothesis and given to the command that reads it, in
this process (click's CliRunner) under an address-space limit. The only outcomes allowed: exit 0 or 2,
at most one line on stderr, no traceback (no exception but SystemExit), and no non-finite number in
anything printed or written (docs/reliability.md)."""

from __future__ import annotations

import io
import itertools
import json
import re
import resource
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enclose_cli.main import main

FUZZ = settings(max_examples=30, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])
NON_FINITE = re.compile(r"(?<![A-Za-z_])(nan|-?inf(inity)?)(?![A-Za-z_])", re.I)
_counter = itertools.count()


@contextmanager
def memory_cap(extra: int = 3 << 30):
    """RLIMIT_AS of this process at its current size + ``extra`` while the block runs."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/status") as fh:
        vm = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmSize:"))
    cap = vm + extra if hard == resource.RLIM_INFINITY else min(hard, vm + extra)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _no_constant(name):
    raise AssertionError(f"non-finite number {name} in an output")


def run_cli(*args: str, outputs: tuple[Path, ...] = ()):
    with memory_cap():
        res = CliRunner().invoke(main, list(args))
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code in (0, 2), (res.exit_code, res.stderr[-500:])
    err = res.stderr.strip().splitlines()
    assert len(err) <= 1, res.stderr[-2000:]
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        assert err and err[0].startswith("error: "), res.stderr
    else:
        for line in res.stdout.splitlines():
            if line.startswith("{"):
                json.loads(line, parse_constant=_no_constant)
        assert not NON_FINITE.search(res.stdout), res.stdout[-1000:]
        for path in outputs:
            if path.suffix == ".html" and path.exists():
                text = path.read_text()
                payload = text.split('id="enclose-data">', 1)[1].split("</script>", 1)[0]
                data = json.loads(payload, parse_constant=_no_constant)
                assert not NON_FINITE.search(json.dumps(data["header"])), data["header"]
    return res


# ---------------------------------------------------------------------------------------- target CSV
_cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**30, 10**30).map(str),
                  st.text(alphabet=' ,"\n\r\t\x00ab.e-+', max_size=8), st.just(""))


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 25), st.integers(0, 3), _cell), max_size=4),
       header=st.sampled_from(["t,v,omega", "omega,t,v", "t,v", "\ufefft,v,omega", "t;v;omega"]))
def test_fuzz_target_csv(tmp_path_factory, edits, header):
    rows = [[f"{0.1 * k:.1f}", "0.5", "0.05"] for k in range(25)]
    for r, c, val in edits:
        if r < len(rows):
            if c < 3:
                rows[r][c] = val
            else:
                rows[r].append(val)
    path = tmp_path_factory.mktemp("csv") / "target.csv"
    path.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")
    run_cli("simulate", "--target-csv", str(path), "--horizon", "5", "--json")


# ---------------------------------------------------------------------------------------- JSON values
_json = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(-1e9, 1e9),
                               st.text(max_size=6)),
                     lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=4), inner,
                                                                                          max_size=3)),
                     max_leaves=8)


@pytest.fixture(scope="module")
def good_model(tmp_path_factory) -> Path:
    import torch
    from stable_baselines3 import PPO

    from agents.models.format import save_policy
    from enclose_env.config import EnvConfig
    from enclose_env.envs.vec_env import EncloseVecEnv

    torch.set_num_threads(1)
    env = EncloseVecEnv(EnvConfig(horizon=20), n_envs=1)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu", seed=0,
                policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}})
    return save_policy(model, tmp_path_factory.mktemp("model") / "good.safetensors", include_optimizer=False)


@FUZZ
@given(where=st.sampled_from(["algorithm", "policy_kwargs", "observation_space", "action_space", "observation",
                              "num_timesteps", "agent", "format_version", "policy_kwargs.net_arch",
                              "policy_kwargs.activation_fn", "policy_kwargs.log_std_init", "observation_space.shape",
                              "action_space.low", "network", "policy_kwargs.ortho_init"]),
       value=_json, delete=st.booleans())
def test_fuzz_model_header_json(good_model, tmp_path_factory, where, value, delete):
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    with safe_open(str(good_model), framework="pt") as fh:
        desc = json.loads(fh.metadata()["enclose"])
    *parents, key = where.split(".")
    node = desc
    for p in parents:
        node = node[p]
    if delete:
        node.pop(key, None)
    else:
        node[key] = value
    path = tmp_path_factory.mktemp("hdr") / "m.safetensors"
    save_file(load_file(str(good_model)), str(path), metadata={"enclose": json.dumps(desc)})
    run_cli("simulate", "--policy", str(path), "--horizon", "5", "--json")


# ---------------------------------------------------------------------------------------- training YAML
SMOKE = {"algo": "ppo", "env": {"target": "random", "horizon": 20, "n_robots": 2}, "n_envs": 1,
         "policy_kwargs": {"net_arch": [8]}, "algo_kwargs": {"n_steps": 8, "batch_size": 8, "n_epochs": 1},
         "checkpoint_freq": 1000, "validation": {"n_envs": 1, "freq": 1000}}
_yaml_text = st.sampled_from(["&a [1, 2]", "*a", "[" * 200 + "]" * 200, "{a: {b: {c: [1, .inf]}}}", ".nan",
                              "!!python/object:os.system ls", "2001-12-14", "0x1F", "~", "'x'", "[1, 2"])


@FUZZ
@given(where=st.sampled_from(["n_envs", "env", "env.horizon", "env.dt", "env.max_speed", "policy_kwargs",
                              "policy_kwargs.net_arch", "algo_kwargs.n_steps", "algo_kwargs.learning_rate",
                              "validation", "checkpoint_freq", "env.init_position_noise", "bogus"]),
       value=st.one_of(_json, st.floats(allow_nan=True, allow_infinity=True)), raw=st.one_of(st.none(), _yaml_text))
def test_fuzz_training_yaml(tmp_path_factory, where, value, raw):
    cfg = json.loads(json.dumps(SMOKE))
    *parents, key = where.split(".")
    node = cfg
    for p in parents:
        node = node[p]
    node[key] = value
    text = yaml.safe_dump(cfg, sort_keys=False)
    if raw is not None:  # YAML no dump writes: aliases, tags, deep nesting, broken syntax
        text = text.replace("n_envs: 1", f"n_envs: {raw}", 1)
    d = tmp_path_factory.mktemp("yml")
    (d / "c.yml").write_text(text)
    run_cli("train", "--algo", "ppo", "--config", str(d / "c.yml"), "--timesteps", "16", "--no-progress",
            "--out", str(d / f"run{next(_counter)}"))


# ---------------------------------------------------------------------------------------- episode and plan NPZ
@pytest.fixture(scope="module")
def npz_files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("npz")
    assert CliRunner().invoke(main, ["simulate", "--horizon", "10", "--save", str(d / "ep.npz")]).exit_code == 0
    assert CliRunner().invoke(main, ["plan", "--out", str(d / "plan.npz")]).exit_code == 0
    return {"ep": d / "ep.npz", "plan": d / "plan.npz"}


_array = st.one_of(
    st.sampled_from(["nan", "inf", "shape", "dtype", "scalar", "delete", "empty", "huge-header"]),
    st.tuples(st.sampled_from(["f8", "i1", "b1", "U3", "f4", "c16"]), st.lists(st.integers(0, 4), max_size=3)),
)


def _mutate_npz(src: Path, dst: Path, key: str, how, meta_key: str | None, meta_value) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if key in arrays:
        a = arrays[key]
        if how == "delete":
            del arrays[key]
        elif how in ("nan", "inf") and a.dtype.kind == "f" and a.size:
            a = a.copy()
            a.flat[a.size // 2] = np.nan if how == "nan" else -np.inf
            arrays[key] = a
        elif how == "shape":
            arrays[key] = a.reshape(-1)[: max(0, a.size - 1)]
        elif how == "dtype":
            arrays[key] = a.astype(np.int16) if a.dtype.kind == "f" else np.zeros(a.shape, dtype=float)
        elif how == "scalar":
            arrays[key] = np.array(1.0)
        elif how == "empty":
            arrays[key] = np.zeros((0,) * max(1, a.ndim))
        elif isinstance(how, tuple):
            arrays[key] = np.zeros(tuple(how[1]), dtype=how[0])
    if meta_key is not None and "meta" in arrays and arrays["meta"].dtype.kind == "U":
        meta = json.loads(str(arrays["meta"]))
        if isinstance(meta, dict):
            meta[meta_key] = meta_value
            arrays["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    if how == "huge-header":  # a header that declares far more than the member holds
        with zipfile.ZipFile(buf) as zi, zipfile.ZipFile(dst, "w") as zo:
            for info in zi.infolist():
                data = zi.read(info.filename)
                if info.filename == f"{key}.npy":
                    data = data.replace(b"'shape': (", b"'shape': (999999999, ", 1)
                zo.writestr(info.filename, data)
        return dst
    dst.write_bytes(buf.getvalue())
    return dst


_meta_key = st.one_of(st.none(), st.sampled_from(["n_robots", "n_steps", "dt", "fov_half_angle", "format", "version",
                                                  "policy", "formation_radii", "camera_angle", "config", "strategy"]))


@FUZZ
@given(key=st.sampled_from(["t", "robot_pose", "target_pose", "action", "bearing", "in_fov", "fov_margin", "d",
                            "theta", "collision", "valid", "meta", "unseen_reason"]),
       how=_array, meta_key=_meta_key, meta_value=_json)
def test_fuzz_episode_npz(npz_files, tmp_path_factory, key, how, meta_key, meta_value):
    d = tmp_path_factory.mktemp("ep")
    path = _mutate_npz(npz_files["ep"], d / "ep.npz", key, how, meta_key, meta_value)
    out = d / "ep.html"
    run_cli("view", str(path), "--out", str(out), outputs=(out,))


@FUZZ
@given(key=st.sampled_from(["t", "ref_pose", "d", "theta", "bearing", "meta", "target"]),
       how=_array, meta_key=_meta_key, meta_value=_json)
def test_fuzz_plan_npz(npz_files, tmp_path_factory, key, how, meta_key, meta_value):
    d = tmp_path_factory.mktemp("plan")
    path = _mutate_npz(npz_files["plan"], d / "plan.npz", key, how, meta_key, meta_value)
    out = d / "p.html"
    run_cli("view", str(npz_files["ep"]), str(path), "--out", str(out), outputs=(out,))
