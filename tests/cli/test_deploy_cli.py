"""enclose export, onnx-check and zoo at the command line: the export and the replay of a simulated
episode agree (exit 0), another policy's file is a mismatch (exit 1), bad input is one line naming
the parameter and exit 2 without a traceback, a missing onnx names the extra, and zoo:NAME works as
a policy wherever one is named."""

from __future__ import annotations

import json
import sys

import pytest
from click.testing import CliRunner

pytest.importorskip("onnxruntime", reason="the export tests need the export extra: pip install 'enclose-env[export]'")
pytest.importorskip("onnx", reason="the export tests need the export extra: pip install 'enclose-env[export]'")

from onnx_models import make_model  # noqa: E402

from agents.zoo.registry import entries  # noqa: E402
from enclose_cli.main import main  # noqa: E402
from enclose_cli.policies import make_policy  # noqa: E402


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _one_error_line(res, *needles):
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    assert "Traceback" not in res.output
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli-export")
    model, other = make_model("sac", tmp, 0), make_model("sac", tmp, 1)
    episode = tmp / "ep.npz"
    res = _run("simulate", "--policy", model, "--horizon", 120, "--target", "random", "--seed", 2, "--save", episode)
    assert res.exit_code == 0, res.output
    return {"tmp": tmp, "model": model, "other": other, "episode": episode}


def test_export_then_onnx_check_matches(made):
    out = made["tmp"] / "p.onnx"
    res = _run("export", made["model"], "-o", out, "--json")
    assert res.exit_code == 0, res.output
    rec = json.loads(res.output)
    assert rec["algorithm"] == "sac" and rec["observation_width"] == 26 and out.stat().st_size == rec["bytes"]
    res = _run("onnx-check", out, made["episode"], "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.output)
    assert rep["ok"] and rep["mismatched"] == 0 and rep["n_actions"] == 120 * 5 and rep["max_action_diff"] <= 1e-5


def test_onnx_check_of_another_policy_exits_1(made):
    out = made["tmp"] / "other.onnx"
    assert _run("export", made["other"], "-o", out).exit_code == 0
    res = _run("onnx-check", out, made["episode"])
    assert res.exit_code == 1 and res.output.startswith("MISMATCH:"), res.output


@pytest.mark.parametrize("args, needles", [
    (["-o", "{tmp}/x.txt"], ["-o/--out", "x.txt", ".onnx"]),
    (["-o", "{tmp}/x.onnx", "--opset", "40"], ["--opset", "40"]),
])
def test_export_bad_options_are_one_line(made, args, needles):
    res = _run("export", made["model"], *[a.format(tmp=made["tmp"]) for a in args])
    _one_error_line(res, *needles)


def test_export_bad_models_are_one_line(made, tmp_path):
    _one_error_line(_run("export", "rigid", "-o", tmp_path / "r.onnx"), "MODEL", "'rigid'", "analytic")
    _one_error_line(_run("export", tmp_path / "none.safetensors", "-o", tmp_path / "n.onnx"), "none.safetensors")
    _one_error_line(_run("export", "zoo:nope", "-o", tmp_path / "z.onnx"), "zoo:nope", "known")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    _one_error_line(_run("export", junk, "-o", tmp_path / "j.onnx"), "junk.safetensors")
    assert not list(tmp_path.glob("*.onnx"))


def test_onnx_check_bad_inputs_are_one_line(made, tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"nonsense")
    _one_error_line(_run("onnx-check", bad, made["episode"]), "bad.onnx", "not a readable ONNX model")
    _one_error_line(_run("onnx-check", made["model"], made["episode"]), "POLICY", ".onnx")
    out = made["tmp"] / "p2.onnx"
    assert _run("export", made["model"], "-o", out).exit_code == 0
    _one_error_line(_run("onnx-check", out, made["episode"], "--atol", "2"), "--atol")


def test_missing_onnx_names_the_extra(made, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)
    res = _run("export", made["model"], "-o", tmp_path / "m.onnx")
    _one_error_line(res, "enclose-env[export]")
    assert not (tmp_path / "m.onnx").exists()


def test_missing_onnxruntime_names_the_extra_at_onnx_check(made, monkeypatch):
    out = made["tmp"] / "p3.onnx"
    assert _run("export", made["model"], "-o", out).exit_code == 0
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    _one_error_line(_run("onnx-check", out, made["episode"]), "onnxruntime", "enclose-env[export]")


@pytest.mark.skipif(not entries(), reason="the zoo has no entry")
def test_zoo_lists_every_entry_with_its_figures_and_works_as_a_policy(tmp_path):
    res = _run("zoo")
    assert res.exit_code == 0, res.output
    for name in entries():
        assert f"zoo:{name}" in res.output and "paper scenario" in res.output
        card = json.loads(_run("zoo", name).output)
        assert card["name"] == name and len(card["weights_sha256"]) == 64
        from agents.zoo.registry import load_zoo_policy

        assert callable(make_policy(f"zoo:{name}").predict)
        assert load_zoo_policy(name).algorithm in ("ppo", "sac", "mlp")
    from agents.zoo.registry import read_card

    def residual(n):
        return bool((read_card(n).get("config") or {}).get("residual"))

    for name in sorted(entries()):  # a plain network exports; a residual on a planner is refused in one line
        res = _run("export", f"zoo:{name}", "-o", tmp_path / f"{name}.onnx")
        if residual(name):
            _one_error_line(res, "is a residual on the expert")
        else:
            assert res.exit_code == 0 and (tmp_path / f"{name}.onnx").is_file(), res.output


def test_zoo_unknown_name_is_one_line():
    _one_error_line(_run("zoo", "nope"), "no zoo entry 'nope'")
    _one_error_line(_run("simulate", "--policy", "zoo:nope", "--horizon", 5), "zoo:nope", "known")
