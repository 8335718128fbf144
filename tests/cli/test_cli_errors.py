"""The CLI's one error boundary (enclose_cli.errors): every expected failure is one line
``error: <what> (<where>): <why>; <what to do>`` with exit status 2 (infeasible plans 3), never a
traceback; ``--debug`` and ENCLOSE_DEBUG=1 show it. Plus the CLI's smaller promises: help summaries,
output paths checked before the work, JSON without float noise, the bench extra named."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from enclose_cli.main import SUBCOMMANDS, main
from enclose_cli.output import json_line, round_floats

ROOT = Path(__file__).resolve().parents[2]


def invoke(*args, env=None):
    return CliRunner(env=env).invoke(main, list(args))


def assert_one_line(res, code=2, start="error: "):
    assert res.exit_code == code, (res.exit_code, res.output, res.exception)
    lines = res.stderr.strip().splitlines()
    # the failure is one line, the last (a command may have said what it started before it failed)
    assert lines and lines[-1].startswith(start), res.stderr
    assert sum(ln.startswith(("error:", "infeasible:")) for ln in lines) == 1, res.stderr
    assert "Traceback" not in res.output
    lines = lines[-1:]
    if start == "error: ":  # error: <what> (<where>): <why>; <what to do>
        head, _, rest = lines[0][len("error: "):].partition(": ")
        assert head.endswith(")") and " (" in head and rest and "; " in rest, lines[0]
    return lines[0]


@pytest.fixture()
def readonly_dir(tmp_path, monkeypatch):
    """A folder nobody may write to. As root permissions do not bind, so the refusal the kernel would
    give an ordinary user (EACCES) is injected where files are created."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.access(ro, os.W_OK):  # root
        real = tempfile.mkstemp

        def mkstemp(*a, dir=None, **k):
            if dir is not None and Path(dir).resolve().is_relative_to(ro.resolve()):
                raise PermissionError(errno.EACCES, "Permission denied", str(dir))
            return real(*a, dir=dir, **k)

        monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    yield ro
    ro.chmod(0o755)


def test_read_only_folder_is_refused_before_the_work(readonly_dir):
    for args in (["plan", "--out", str(readonly_dir / "plan.npz")],
                 ["simulate", "--horizon", "5", "--save", str(readonly_dir / "ep.npz")],
                 ["robustness", "delay", "--out", str(readonly_dir / "r")],
                 ["figures", str(readonly_dir / "figs")]):
        line = assert_one_line(invoke(*args))
        assert "cannot write" in line and "permission denied" in line and "choose another" in line
    assert list(readonly_dir.iterdir()) == []


def test_full_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    monkeypatch.setattr(np, "savez_compressed", full)
    line = assert_one_line(invoke("plan", "--out", str(tmp_path / "plan.npz")))
    assert "no space left" in line and "free some space" in line
    line = assert_one_line(invoke("simulate", "--horizon", "5", "--save", str(tmp_path / "ep.npz")))
    assert "no space left" in line
    assert list(tmp_path.iterdir()) == []  # the atomic writer removed its temporary files


def test_bad_yaml_names_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text("algo: ppo\nenv: [1, 2\n")
    line = assert_one_line(invoke("train", "--algo", "ppo", "--config", str(bad), "--timesteps", "10",
                                  "--out", str(tmp_path / "run")))
    assert "not valid YAML" in line and "bad.yml line 3" in line


@pytest.mark.parametrize("name, content, trust", [
    ("model.safetensors", b"not a model at all", False),
    ("model.safetensors", b"\x10\x00\x00\x00\x00\x00\x00\x00{}              ", False),
    ("model.zip", b"not a zip at all", True),
    ("model.zip", None, True),  # a zip, but not a model
])
def test_bad_model_file(tmp_path, name, content, trust):
    import zipfile

    model = tmp_path / name
    if content is None:
        with zipfile.ZipFile(model, "w") as z:
            z.writestr("readme.txt", "hello")
    else:
        model.write_bytes(content)
    args = ["simulate", "--horizon", "5", "--policy", str(model)] + (["--trust-pickle"] if trust else [])
    line = assert_one_line(invoke(*args))
    assert "model file is damaged or not a model" in line and str(model) in line and "enclose train" in line


def test_a_pickle_model_needs_trust(tmp_path):
    model = tmp_path / "model.zip"
    model.write_bytes(b"PK")
    line = assert_one_line(invoke("simulate", "--horizon", "5", "--policy", str(model)))
    assert "--trust-pickle" in line


def test_huge_csv_field(tmp_path):
    big = tmp_path / "big.csv"
    big.write_text("t,v,omega\n0," + "1" * 200_000 + ",0\n1,1,0\n")
    line = assert_one_line(invoke("plan", "--target-csv", str(big)))
    assert "field larger than field limit" in line


def test_memory_error_is_one_line(monkeypatch):
    import enclose_cli.simulate as sim

    def oom(*a, **k):
        raise MemoryError()

    monkeypatch.setattr(sim, "run_episode", oom)
    line = assert_one_line(invoke("simulate", "--horizon", "5"))
    assert "out of memory" in line and "fewer robots" in line


def test_infeasible_keeps_exit_3(tmp_path):
    line = assert_one_line(invoke("plan", "--strategy", "constant-angles", "--d0", "8"), code=3, start="infeasible: ")
    assert "robot 3" in line


@pytest.mark.parametrize("cmd", ["simulate", "plan"])
def test_d0_1e300_names_the_range(cmd):
    line = assert_one_line(invoke(cmd, "--d0", "1e300"))
    assert "--d0" in line and "1e+300 is not in the range 0<x<=1000000" in line and "NaN" not in line


def test_d0_too_large_in_the_library_names_the_range():
    from enclose_env.config import EnvConfig

    with pytest.raises(ValueError, match=r"formation_radius = 1e\+300 is outside the allowed range \(0.0, 1000000.0\]"):
        EnvConfig(formation_radius=1e300)


@pytest.mark.parametrize("how", ["flag", "env"])
def test_debug_shows_the_exception(tmp_path, monkeypatch, how):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    args = ["plan", "--out", str(tmp_path / "p.npz")]
    res = invoke("--debug", *args) if how == "flag" else invoke(*args, env={"ENCLOSE_DEBUG": "1"})
    assert isinstance(res.exception, OSError) and res.exception.errno == errno.ENOSPC


def test_a_real_process_prints_one_line_and_no_traceback(tmp_path):
    big = tmp_path / "big.csv"
    big.write_text("t,v,omega\n0," + "1" * 200_000 + ",0\n1,1,0\n")
    cmd = [sys.executable, "-m", "enclose_cli.main", "plan", "--target-csv", str(big)]
    env = {k: v for k, v in os.environ.items() if k != "ENCLOSE_DEBUG"}
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    p = subprocess.run([*cmd, "--json"], capture_output=True, text=True, cwd=tmp_path,
                       env={**env, "ENCLOSE_DEBUG": "1"}, timeout=120)
    assert p.returncode == 1 and "Traceback" in p.stderr and "csv.Error" in p.stderr


def test_usage_errors_are_one_line_too():
    line = assert_one_line(invoke("simulate", "--fov-deg", "200"))
    assert "--fov-deg" in line and "200" in line and "(0, 180)" in line and "enclose simulate --help" in line
    assert_one_line(invoke("no-such-command"))


# ---------------------------------------------------------------------- the smaller promises
def test_help_summaries_are_whole_sentences():
    res = invoke("--help")
    assert res.exit_code == 0
    listed = [ln.split(None, 1) for ln in res.output.split("Commands:")[1].strip().splitlines()]
    assert sorted(n for n, _ in listed) == sorted(SUBCOMMANDS)
    for name, text in listed:
        assert not text.endswith(("Fig.", "...")) and text.endswith("."), (name, text)
    sub = invoke("robustness", "--help")
    for ln in sub.output.split("Commands:")[1].strip().splitlines():
        assert not ln.rstrip().endswith(("Fig.", "...")), ln


def test_bench_without_the_extra_names_it(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n in ("mpe2", "vmas") else real(n, *a))
    line = assert_one_line(invoke("bench", "core"))
    assert 'pip install "enclose-env[bench]"' in line and "mpe2" in line


def test_render_extra_lists_only_what_the_code_imports():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for pkg in extras["render"]:
        name = pkg.split(">")[0].split("=")[0].strip().replace("-", "_")
        used = any(f"import {name}" in p.read_text() for d in ("enclose_env", "baselines", "agents", "enclose_cli")
                   for p in (ROOT / d).rglob("*.py"))
        assert used, f"{pkg} is in the render extra but nothing imports {name}"
    assert not any("pygame" in p for p in extras["render"])


def test_json_has_no_float_noise():
    assert round_floats(-35.99999999999999) == -36.0 and round_floats(np.float64(0.1 + 0.2)) == 0.3
    assert round_floats({"a": [np.int64(3), float("nan"), np.array([1 / 3])]}) == {"a": [3, None, [0.3333333333]]}
    assert json.loads(json_line({"x": float("inf")})) == {"x": None}
    res = invoke("plan", "--json")
    assert res.exit_code == 0
    assert "99999" not in res.stdout and "00000000" not in res.stdout
    assert json.loads(res.stdout)["theta_c_deg"] == [-108.0, -36.0, 36.0, 108.0, 180.0]
    sim = invoke("simulate", "--horizon", "30", "--json")
    rec = json.loads(sim.stdout)
    assert rec["config"]["fov_half_angle"] == np.pi / 6  # the config keeps every digit: it rebuilds the run


def test_every_command_carries_the_boundary_itself():
    """Invoked on its own (as a library user or a test may), a command still fails in one line."""
    from enclose_cli.errors import GuardedCommand, GuardedGroup
    from enclose_cli.simulate import simulate

    for name in SUBCOMMANDS:
        cmd = main.get_command(None, name)
        assert isinstance(cmd, (GuardedCommand, GuardedGroup)), name
        for sub in getattr(cmd, "commands", {}).values():
            assert isinstance(sub, GuardedCommand), (name, sub.name)
    res = CliRunner().invoke(simulate, ["--policy", "nope"])
    line = assert_one_line(res)
    assert line.startswith("error: invalid input (enclose simulate): policy = 'nope'")
