"""The one Ray starter (agents.ray_local): nothing survives the driver, even under SIGKILL; a dead
driver's leftovers are torn down by the next session; the cluster token is private."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from agents import ray_local

HAS_RAY = importlib.util.find_spec("ray") is not None


def _holder(folder: Path) -> subprocess.Popen:
    """A process with a file open in ``folder`` (what a Ray agent left behind looks like)."""
    code = f"import time; f = open({str(folder / 'log')!r}, 'w'); print('ready', flush=True); time.sleep(120)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_a_dead_drivers_session_is_torn_down_by_the_next_one(tmp_path):
    folder = Path(tempfile.mkdtemp(prefix="enclose-ray-test-"))
    holder = _holder(folder)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ray_local.RECORD).write_text(json.dumps({"driver_pid": dead.pid, "temp_dir": str(folder)}))
    try:
        ray_local._teardown_recorded(tmp_path)
        assert holder.wait(timeout=10) is not None  # ended
        assert not folder.exists() and not (tmp_path / ray_local.RECORD).exists()
    finally:
        if holder.poll() is None:
            holder.kill()


def test_a_live_drivers_session_is_left_alone(tmp_path):
    folder = Path(tempfile.mkdtemp(prefix="enclose-ray-test-"))
    holder = _holder(folder)
    (tmp_path / ray_local.RECORD).write_text(json.dumps({"driver_pid": os.getpid(), "temp_dir": str(folder)}))
    try:
        ray_local._teardown_recorded(tmp_path)
        assert holder.poll() is None and folder.exists()
    finally:
        holder.kill()
        holder.wait()
        ray_local.teardown(str(folder))
    assert not folder.exists()


@pytest.mark.ray
@pytest.mark.skipif(not HAS_RAY, reason="needs the ray extra")
@pytest.mark.parametrize("short", [True, False], ids=["in-the-output-folder", "in-tmp"])
def test_kill_9_of_the_driver_leaves_no_ray_process_and_no_folder(tmp_path, short):
    """Ray's files go into the output folder when its path is short enough for Ray's sockets, else
    into /tmp; either way a SIGKILL of the driver leaves no process and no folder."""
    out = Path(tempfile.mkdtemp(prefix="o", dir="/tmp")) if short else tmp_path / ("x" * 60)
    code = textwrap.dedent(f"""
        import time
        from agents.ray_local import ray_session
        with ray_session(None, 1, prefix="enclose-ray-k9-", record_dir={str(out)!r}) as tmp:
            print(tmp, flush=True)
            time.sleep(300)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        folder = proc.stdout.readline().strip()
        assert folder and Path(folder).is_dir()
        assert (Path(folder).parent == out.resolve()) == short, folder
        assert json.loads((out / ray_local.RECORD).read_text())["temp_dir"] == folder
        time.sleep(3)  # Ray's agents are up
        assert ray_local._pids_using(folder), "no Ray process found in the session's folder"
        token = Path.home() / ".ray" / "auth_token"
        if token.exists():
            assert token.stat().st_mode & 0o077 == 0, oct(token.stat().st_mode)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (Path(folder).exists() or ray_local._pids_using(folder)):
            time.sleep(0.5)
        assert not ray_local._pids_using(folder), "Ray processes outlived the driver"
        assert not Path(folder).exists()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        if short:
            import shutil

            shutil.rmtree(out, ignore_errors=True)
