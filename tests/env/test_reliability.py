"""Reliability: memory refused before allocation, types checked at construction, the CSV loader's
edges, one-line errors for malformed actions, stale temporary files cleaned, pool workers that exit
with their parent. (Property tests: test_reliability_props.py; kill -9: test_reliability_fault.py.)"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from enclose_env.util import budget
from enclose_env import target as tg
from enclose_env import target_csv
from enclose_env.util.atomic import TEMP_MARKER, atomic_path, clean_stale
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.envs.parallel_env import EncloseParallelEnv

CLI = [sys.executable, "-c", "from enclose_cli.main import main; main()"]


def _limited(max_bytes: int):
    def pre():  # the refusal must come before any large allocation: a 3 GB address-space cap proves it
        resource.setrlimit(resource.RLIMIT_AS, (max_bytes, max_bytes))
    return pre


# ---------------------------------------------------------------------------------------- memory
@pytest.mark.parametrize("args, names", [
    (["plan", "--n-robots", "100000"], ["n_robots = 100000"]),
    (["simulate", "--horizon", "100000000"], ["horizon = 100000000"]),
    (["simulate", "--latency-steps", "1000000000"], ["latency_steps = 1000000000"]),
    (["simulate", "--n-robots", "100000"], ["n_robots = 100000"]),
])
def test_cli_refuses_runs_that_do_not_fit_before_allocating(args, names):
    t0 = time.perf_counter()
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120,
                         preexec_fn=_limited(3 << 30))
    assert res.returncode == 2, res.stderr[-1500:]
    assert "Traceback" not in res.stderr and "MemoryError" not in res.stderr
    err = res.stderr.strip().splitlines()[-1]
    assert "would need about" in err and "more than the limit" in err, err
    for n in names:
        assert n in err
    assert time.perf_counter() - t0 < 60  # no allocation, no long run (a loose bound for a loaded machine)


def test_documented_limit_from_the_environment(monkeypatch):
    monkeypatch.setenv(budget.MEMORY_ENV, "1M")
    with pytest.raises(budget.MemoryBudgetError, match=r"n_robots = 50.*ENCLOSE_MAX_MEMORY=1M"):
        EncloseCore(EnvConfig(n_robots=50, horizon=20000))
    monkeypatch.setenv(budget.MEMORY_ENV, "2G")
    EncloseCore(EnvConfig())  # the default fits
    monkeypatch.setenv(budget.MEMORY_ENV, "lots")
    with pytest.raises(ValueError, match="ENCLOSE_MAX_MEMORY = 'lots' is not a size"):
        EncloseCore(EnvConfig())


def test_parse_size():
    assert budget.parse_size("4G") == 4 << 30
    assert budget.parse_size("512 MiB") == 512 << 20
    assert budget.parse_size("1000") == 1000
    for bad in ("-1G", "x", "0", "nanG"):
        with pytest.raises(ValueError):
            budget.parse_size(bad)


@pytest.mark.parametrize("kw, batch", [
    (dict(n_robots=40), 4),
    (dict(n_robots=40, latency_steps=30, velocity_source="estimated", bearing_noise_std=0.01), 3),
    (dict(n_robots=5, horizon=50000), 1),
    (dict(n_robots=5, target="random", horizon=20000), 6),
    (dict(n_robots=100, communication="share", preview_steps=8), 2),
])
def test_core_estimate_bounds_what_the_core_allocates(kw, batch):
    cfg = EnvConfig(**kw)
    EncloseCore(cfg, batch).reset(0)  # compile and import outside the measurement
    tracemalloc.start()
    core = EncloseCore(cfg, batch)
    core.reset(0)
    for _ in range(3):
        core.step(np.zeros((batch, cfg.n_robots, 2)))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    est = budget.estimate_core_bytes(cfg.n_robots, batch, cfg.horizon, cfg.latency_steps, core.obs_dim,
                                     per_env_target=cfg.target == "random")
    assert peak <= est <= 20 * peak + (1 << 20), (peak, est)




# ---------------------------------------------------------------------------------------- types
@pytest.mark.parametrize("kw, pattern", [
    ({"fov_half_angle": "0.5"}, r"fov_half_angle must be a finite real number or a list of finite real numbers, got '0.5' \(str\)"),
    ({"dt": "0.1"}, r"dt must be a finite real number, got '0.1'"),
    ({"formation_radius": "5"}, r"formation_radius must be a finite real number, got '5'"),
    ({"terminate_on_collision": "no"}, r"terminate_on_collision must be true or false \(a bool\), got 'no'"),
    ({"terminate_on_collision": 1}, r"terminate_on_collision must be true or false"),
    ({"target_csv": 123}, r"target_csv must be a string or a path or None, got 123 \(int\)"),
    ({"n_robots": True}, r"n_robots must be an integer, got True \(bool\)"),
    ({"dt": True}, r"dt must be a finite real number, got True"),
    ({"dt": 1j}, r"dt must be a finite real number, got 1j"),
    ({"horizon": 100.0}, r"horizon must be an integer, got 100.0"),
    ({"random_speed_range": (0.3,)}, r"random_speed_range must be a list of 2 finite real numbers"),
    ({"velocity_noise_std": [0.1, "a"]}, r"velocity_noise_std must be a list of 2"),
    ({"formation_radii": "55555"}, r"formation_radii must be a list of finite real numbers or None"),
    ({"camera_range": float("inf")}, r"camera_range must be finite, got inf"),
    ({"camera_range": "far"}, r"camera_range must be a finite real number or None"),
    ({"reward": {"fov": 1.0}}, r"reward must be a RewardWeights"),
    ({"sensing": 3}, r"sensing must be a string, got 3"),
    ({"formation_radius": 1e300}, r"formation_radius = 1e\+300 is outside the allowed range \(0.0, 1000000.0\]"),
])
def test_every_field_is_type_checked_with_name_value_and_type(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        EnvConfig(**kw)


def test_type_checks_follow_the_annotations_of_new_fields():
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Extended(EnvConfig):
        new_gain: float = 1.0
        new_flag: bool = False

    Extended()
    with pytest.raises(ValueError, match="new_gain must be a finite real number, got 'x'"):
        Extended(new_gain="x")
    with pytest.raises(ValueError, match="new_flag must be true or false"):
        Extended(new_flag="yes")


def test_paths_and_lists_are_normalised():
    cfg = EnvConfig(target="line", target_csv=Path("/tmp/x.csv"), formation_radii=[1, 2, 3, 4, 5])
    assert cfg.target_csv == "/tmp/x.csv" and cfg.formation_radii == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


# ---------------------------------------------------------------------------------------- CSV edges
def _csv(tmp_path: Path, data: str | bytes, name: str = "target.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    return p


def test_csv_two_rows_bom_crlf_blank_lines_and_any_column_order(tmp_path):
    tm = tg.from_csv(_csv(tmp_path, "t,v,omega\n0,1,0\n1,1.5,0\n"))
    assert tm.t.size == 2 and np.allclose(tm.vdot, 0.5) and np.isclose(tm.x[-1], 1.25)  # int of 1 + 0.5 t
    tm = tg.from_csv(_csv(tmp_path, "\ufefft,v,omega\r\n0,1,0\r\n\r\n1,1,0\r\n2,1,0\r\n"))
    assert tm.t.tolist() == [0.0, 1.0, 2.0]
    tm = tg.from_csv(_csv(tmp_path, 'x,omega,t,v\n9,0,0,"1"\n9,0, 1 ,1\n'))
    assert tm.t.tolist() == [0.0, 1.0] and tm.v.tolist() == [1.0, 1.0]


@pytest.mark.parametrize("data, pattern", [
    (b"t,v,omega\n0,1,0\n1,\xff,0\n", r"target\.csv' is not UTF-8 text \(byte 18"),
    ("t,v,omega\n0,1,0\n1," + "1" * 200_000 + ",0\n", r"line 3: field larger than field limit \(131072\)"),
    ("t,v," + "o" * 200_000 + "\n0,1,0\n", r"line 1: field larger than field limit"),
    ("t,v,omega\n0,1,0\n\n\n2,nan,0\n", r"line 5: column 'v' must be finite"),
    ("t,v,omega\n0,1,0\n\n1,1\n", r"line 4: column 'omega' is not a number \(None\)"),
    ("t,v,omega\n0,1,0\n2e-12,1,0\n", r"step of 2e-12 s, less than the allowed 0.0001 s"),
    ("t,v,omega\n0,1,0\n1,1000,0\n", r"line 3: column 'v' = 1000.0 is outside the allowed range \[-100, 100\] m/s"),
    ("", r"lacks column\(s\) \['t', 'v', 'omega'\]"),
    ("t,v,omega\n", r"needs at least 2 data rows, got 0"),
])
def test_csv_errors_name_the_file_and_line(tmp_path, data, pattern):
    with pytest.raises(ValueError, match=pattern):
        tg.from_csv(_csv(tmp_path, data))


def test_csv_too_many_rows_refused_without_reading_them_all(tmp_path, monkeypatch):
    monkeypatch.setattr(target_csv, "PROFILE_MAX_SAMPLES", 100)  # the loader reads its own limit
    rows = "\n".join(f"{k * 0.1:.1f},1,0" for k in range(1000))
    with pytest.raises(ValueError, match="more than the allowed 100 rows"):
        tg.from_csv(_csv(tmp_path, "t,v,omega\n" + rows + "\n"))


def test_csv_fast_path_equals_python_float_of_every_field(tmp_path):
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.01, 1.0, 500))
    v = rng.uniform(-3, 3, 500)
    w = rng.uniform(-1, 1, 500)
    lines = [f"{float(a)!r},{float(b):.3e},{float(c):.17g}" for a, b, c in zip(t, v, w)]
    path = _csv(tmp_path, "t,v,omega\n" + "\n".join(lines) + "\n")
    got = target_csv.load_columns(path)
    rows = [tuple(float(x) for x in ln.split(",")) for ln in lines]
    for k in range(3):
        assert np.array_equal(got[k], np.array([r[k] for r in rows]))  # bit for bit


def test_csv_target_shorter_than_one_step_says_so(tmp_path):
    path = _csv(tmp_path, "t,v,omega\n0,1,0\n0.01,1,0\n")
    with pytest.raises(ValueError, match=r"lasts 0.01 s, less than one control period dt = 0.1 s"):
        EncloseCore(EnvConfig(target="csv", target_csv=str(path)))


# ---------------------------------------------------------------------------------------- actions
@pytest.mark.parametrize("bad, pattern", [
    ("ab", r"actions\['robot_0'\] must hold real numbers, got 'ab' \(str\)"),
    (["a", "b"], r"got 'a' \(str\)"),
    ([1 + 1j, 0.0], r"got \(1\+1j\) \(complex\)"),
    (np.array([0.5 + 0.5j, 0.0]), r"\(complex\)"),
    (None, r"got None \(NoneType\)"),
    ([None, 0.0], r"got None \(NoneType\)"),
    ([[0.1, 0.2]], r"must have shape \(2,\), got \(1, 2\)"),
    ([[0.1], [0.2, 0.3]], r"must be an array of real numbers of one shape"),
])
def test_malformed_parallel_env_actions_give_one_line_value_errors(bad, pattern):
    env = EncloseParallelEnv(EnvConfig(horizon=10))
    env.reset(seed=0)
    acts = {ag: np.zeros(2) for ag in env.agents}
    acts[env.agents[0]] = bad
    with pytest.raises(ValueError, match=pattern):
        env.step(acts)


def test_complex_actions_refused_by_the_core():
    core = EncloseCore(EnvConfig(horizon=10))
    core.reset(0)
    with pytest.raises(ValueError, match=r"actions must hold real numbers, got 0j \(complex\)"):
        core.step(np.zeros((1, 5, 2), dtype=complex))


# ---------------------------------------------------------------------------------------- files
def test_stale_temporary_files_of_dead_writers_are_cleaned(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    old = time.time() - 3600
    stale = tmp_path / f".fig.png{TEMP_MARKER}{dead.pid}.x1y2.png"
    live = tmp_path / f".fig.png{TEMP_MARKER}{os.getppid()}.x1y2.png"  # our parent is running
    fresh = tmp_path / f".other.csv{TEMP_MARKER}{dead.pid}.q.csv"
    foreign = tmp_path / ".fig.png.abcd.png"  # not our pattern
    for p in (stale, live, fresh, foreign):
        p.write_bytes(b"x")
    for p in (stale, live, foreign):
        os.utime(p, (old, old))
    assert clean_stale(tmp_path) == [stale]
    assert live.exists() and fresh.exists() and foreign.exists()
    with atomic_path(tmp_path / "fig.png", suffix=".png") as tmp:
        assert TEMP_MARKER + str(os.getpid()) in tmp.name
        tmp.write_bytes(b"png")
    assert (tmp_path / "fig.png").read_bytes() == b"png"


def test_pool_workers_exit_when_their_parent_is_killed():
    parent = textwrap.dedent("""
        import os, sys, time
        from concurrent.futures import ProcessPoolExecutor
        from baselines.processes import exit_with_parent
        with ProcessPoolExecutor(2, initializer=exit_with_parent, initargs=(os.getpid(),)) as ex:
            futs = [ex.submit(os.getpid) for _ in range(8)]
            print(" ".join(str(p) for p in sorted({f.result() for f in futs})), flush=True)
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        workers = [int(x) for x in proc.stdout.readline().split()]
        assert workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)

        def alive(pid):
            try:
                return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
            except OSError:
                return False

        end = time.monotonic() + 10
        while any(alive(w) for w in workers) and time.monotonic() < end:
            time.sleep(0.05)
        assert not any(alive(w) for w in workers), "a worker outlived its parent"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
