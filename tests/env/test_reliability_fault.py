"""Fault injection: kill -9 of ``enclose reproduce --quick`` during Fig. 9 and of a short ``enclose
train`` mid-write. Afterwards no visible file is truncated, no process we started survives (the
pool's workers exit with their parent) and a rerun in the same folder completes and removes the
killed run's temporary files. Bounded: each kill happens within ~40 s, every wait has a deadline."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import yaml

from enclose_env.util.atomic import TEMP_MARKER

ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
CLI = [sys.executable, "-c", "from enclose_cli.main import main; main()"]


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            kids += [int(x) for x in task.read_text().split()]
        except OSError:
            pass
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")  # a zombie has exited (it waits only for its reaper)


def _group_alive(pgid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append(int(stat.parent.name))
    return out


def _wait(cond, timeout: float, step: float = 0.1) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return cond()


def _check_visible_files(folder: Path) -> int:
    """Every visible file is complete for its kind; returns how many were checked."""
    import matplotlib.image as mpimg
    from safetensors import safe_open

    n = 0
    for p in folder.rglob("*"):
        if not p.is_file() or p.name.startswith("."):
            continue
        n += 1
        assert p.stat().st_size > 0, f"{p} is empty"
        if p.suffix == ".png":
            assert mpimg.imread(p).size > 0
        elif p.suffix == ".csv":
            rows = list(csv.reader(p.open()))
            assert len({len(r) for r in rows if r}) == 1, f"{p} has ragged (truncated) rows"
        elif p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix in (".yml", ".yaml"):
            yaml.safe_load(p.read_text())
        elif p.suffix == ".zip":
            with zipfile.ZipFile(p) as z:
                assert z.testzip() is None
        elif p.suffix == ".safetensors":
            with safe_open(str(p), framework="pt") as f:
                assert list(f.keys())
    return n


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


@pytest.mark.slow
def test_kill_reproduce_during_fig9_leaves_no_orphans_and_a_rerun_cleans(tmp_path: Path):
    out = tmp_path / "figs"
    proc = subprocess.Popen([*CLI, "reproduce", str(out), "--quick", "--workers", "2"], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        # the process pool starts with Fig. 9, after the planner figures
        assert _wait(lambda: len(_children(proc.pid)) >= 1 or proc.poll() is not None, 50), "no workers started"
        assert proc.poll() is None, "reproduce ended before its workers could be seen"
        time.sleep(0.5)
        workers = _children(proc.pid)
        assert workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert _wait(lambda: not any(_alive(w) for w in workers), 10), (
            f"workers {[w for w in workers if _alive(w)]} outlived their parent"
        )
        assert not _group_alive(proc.pid)
    finally:
        _kill_group(proc)
    _check_visible_files(out)
    # a temporary file of a dead writer (the killed process), older than the next run
    stale = out / f".fig9_noise.png{TEMP_MARKER}{proc.pid}.abc123.png"
    stale.write_bytes(b"")
    os.utime(stale, (time.time() - 60, time.time() - 60))
    rerun = subprocess.run([*CLI, "robustness", "noise", "--out", str(out), "--reps", "1", "--sigma-max", "1",
                            "--margin-grid", "none", "--strategy", "constant-scale", "--workers", "1"],
                           env=ENV, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert not stale.exists(), "the stale temporary file was not removed"
    assert not [p for p in out.iterdir() if TEMP_MARKER in p.name]
    assert _check_visible_files(out) >= 3


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_kill_train_mid_write_leaves_complete_files_and_resume_completes(tmp_path: Path):
    cfg = {
        "algo": "ppo", "env": {"target": "random", "horizon": 50}, "n_envs": 2,
        "policy_kwargs": {"net_arch": [16, 16]}, "algo_kwargs": {"n_steps": 10, "batch_size": 50, "n_epochs": 1},
        "checkpoint_freq": 100,
    }
    conf = tmp_path / "c.yml"
    conf.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    proc = subprocess.Popen([*CLI, "train", "--algo", "ppo", "--config", str(conf), "--timesteps", "100000",
                             "--out", str(run), "--no-progress"], env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        ck = run / "checkpoints"
        assert _wait(lambda: (ck.is_dir() and len(list(ck.iterdir())) >= 3) or proc.poll() is not None, 50)
        assert proc.poll() is None, "train ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)  # checkpoints are written every rollout: likely mid-write
        proc.wait(timeout=10)
        assert _wait(lambda: not _group_alive(proc.pid), 10), "processes of the killed run remain"
    finally:
        _kill_group(proc)
    assert _check_visible_files(run) >= 1
    import re

    done = max((int(m.group(1)) for p in (run / "checkpoints").iterdir()
                if (m := re.match(r"model_(\d+)_steps\.", p.name))), default=0)
    total = str(done + 200)  # --timesteps is the new total; the run reached ``done`` before the kill
    res = subprocess.run([*CLI, "train", "--algo", "ppo", "--timesteps", total, "--resume", str(run), "--no-progress"],
                         env=ENV, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (run / "model.safetensors").is_file()
    _check_visible_files(run)
