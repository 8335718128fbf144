"""Sweep: the tests that also use `enclose_cli` (the others: tests/agents/test_sweep.py)."""

from __future__ import annotations
import csv
import importlib.util
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
import pytest
import yaml
from click.testing import CliRunner
from enclose_cli.main import main


ROOT = Path(__file__).resolve().parents[2]


TINY = ROOT / "benchmarks" / "ray" / "tiny.yml"


HAS_RAY = importlib.util.find_spec("ray") is not None


class _Touch:
    """A pickle that, when loaded, creates the file ``path`` (what a hostile tuner.pkl could do)."""

    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return (Path.touch, (self.path,))


def _sweep(tmp_path: Path, **spec) -> Path:
    base = {"algo": "ppo", "config": str(TINY), "timesteps": 64, "seeds": [0, 1]}
    path = tmp_path / "sweep.yml"
    path.write_text(yaml.safe_dump({**base, **spec}))
    return path


def test_cli_bad_sweep_file_is_one_line_exit_2(tmp_path):
    res = CliRunner().invoke(main, ["sweep", str(_sweep(tmp_path, seeds=[0, 0])), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "lists a seed twice" in res.output and "Traceback" not in res.output


@pytest.mark.skipif(HAS_RAY, reason="the message is for installs without the ray extra")
def test_cli_without_ray_says_how_to_install(tmp_path):
    res = CliRunner().invoke(main, ["sweep", str(_sweep(tmp_path)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "enclose-env[ray]" in res.output


@pytest.mark.ray
@pytest.mark.skipif(not HAS_RAY, reason="needs the ray extra")
def test_local_sweep_interrupted_and_resumed(tmp_path):
    """Four trials (2 grid gammas x 2 seeds, each with a sampled learning rate) on a local Ray of
    one CPU: interrupt after the first finished trial, resume, and every trial is a complete run
    folder; the finished one was not trained again; the summary is sorted by the best return."""
    sweep = _sweep(
        tmp_path,
        timesteps=320,
        parameters={"algo_kwargs.learning_rate": {"loguniform": [1e-4, 1e-3]}, "algo_kwargs.gamma": [0.9, 0.99]},
        cpus_per_trial=1,
    )
    out = tmp_path / "sweep"
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(tmp_path / "numba"))}
    cmd = [sys.executable, "-m", "enclose_cli.main", "sweep", str(sweep), "--out", str(out), "--num-cpus", "1"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if list(out.glob("runs/*/timing.json")):
                proc.send_signal(signal.SIGINT)  # Tune saves its state and stops
                break
            time.sleep(0.5)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    finished = {p.parent.name for p in out.glob("runs/*/timing.json")}
    assert finished, proc.stderr.read().decode()[-2000:]
    interrupted = len(finished) < 4
    # Tune's own state holds pickles: a hostile one in its place must not run on resume
    marker = tmp_path / "pickle-ran"
    (out / "tune").mkdir(exist_ok=True)
    for name in ("tuner.pkl", "trainable.pkl"):
        (out / "tune" / name).write_bytes(pickle.dumps(_Touch(marker)))
    res = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True, timeout=400)
    assert not marker.exists(), "resume unpickled Tune's state"
    assert res.returncode == 0, res.stderr[-2000:]
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert len(rows) == 4 and all(r["status"] == "done" for r in rows)
    assert sorted({(r["seed"], r["algo_kwargs.gamma"]) for r in rows}) == [
        ("0", "0.9"), ("0", "0.99"), ("1", "0.9"), ("1", "0.99")
    ]
    returns = [float(r["best_return"]) for r in rows]
    assert returns == sorted(returns, reverse=True)
    for r in rows:
        run = Path(r["run"])
        for f in ("model.safetensors", "config.yml", "timing.json", "validation.json", "node.json"):
            assert (run / f).is_file(), f"{run}/{f}"
        assert list((run / "tb").iterdir())
        assert 1e-4 <= float(r["algo_kwargs.learning_rate"]) <= 1e-3
        hist = json.loads((run / "validation.json").read_text())["history"]
        assert float(r["best_return"]) == pytest.approx(max(h["return"] for h in hist))
        cfg = yaml.safe_load((run / "config.yml").read_text())
        assert cfg["algo_kwargs"]["gamma"] == float(r["algo_kwargs.gamma"])
    for name in finished:  # done before the interruption: trained once, not again
        assert len(json.loads((out / "runs" / name / "command.json").read_text())) == 1
    if interrupted:
        assert (out / "tune").is_dir()
    from enclose_cli.policies import make_policy

    pol = make_policy(rows[0]["run"])
    assert hasattr(pol, "predict")
