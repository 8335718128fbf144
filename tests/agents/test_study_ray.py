"""``enclose study --engine ray``: the study's units as Ray Tune trials on a private local Ray give
the same results as the local engine for the same seeds; the CLI names the extra without Ray."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from agents.study import runner as st

HAS_RAY = importlib.util.find_spec("ray") is not None

SCRIPT = """
import json, sys
from agents.study import runner as st
cfg = st.StudyConfig.from_dict(json.loads(sys.argv[1]))
run = st.run_study(cfg, sys.argv[2], progress=False, engine="ray", workers=2)
print(json.dumps(run.ran))
"""


def _tiny() -> st.StudyConfig:
    return st.StudyConfig.quick().replace(
        seeds=1, n_random=2, horizon=40, timesteps=640, scratch_timesteps=640, n_envs=2, n_steps=32, batch_size=64,
        n_epochs=1,
        train_horizon=40, stress=False, learners=("ppo-scratch",), experts=("online:constant-scale",),
        conditions=("nominal", "noise"))






def _ray_study_dirs() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).glob("ray-study-*")}


@pytest.mark.ray
@pytest.mark.skipif(not HAS_RAY, reason="needs the ray extra")
def test_ray_engine_gives_the_local_results(tmp_path):
    cfg = _tiny()
    local = tmp_path / "local"
    st.run_study(cfg, local, progress=False)
    before = _ray_study_dirs()
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(tmp_path / "numba"))}
    cmd = [sys.executable, "-c", SCRIPT, json.dumps(cfg.to_dict()), str(tmp_path / "ray")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:  # bounded: stop everything the run started (its own session)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    ran = json.loads(out.strip().splitlines()[-1])
    assert sorted(ran) == sorted(u["id"] for u in st.study_units(cfg))
    for uid in ran:
        a = json.loads((local / "units" / uid / "result.json").read_text())
        b = json.loads((tmp_path / "ray" / "units" / uid / "result.json").read_text())
        assert a["spec"] == b["spec"]
        assert a["episodes"] == b["episodes"] and a["paths"] == b["paths"]  # bit for bit, every metric
    sa = json.loads((local / "summary.json").read_text())
    sb = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert sa["policies"] == sb["policies"]
    assert list((tmp_path / "ray" / "tune").iterdir())  # Tune's own records of the trials
    # the private Ray is gone: its temporary folder removed, none of its processes left
    def left() -> tuple[set[str], list[str]]:
        ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout.splitlines()
        mine = _ray_study_dirs() - before
        return mine, [p for p in ps if any(d in p for d in mine | {"ray-study-"}) and "ps -eo" not in p]

    deadline = time.monotonic() + 60
    while any(left()) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert left() == (set(), [])
