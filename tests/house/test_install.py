"""The quick start's two installs, run in order in one folder, leave a working package.

The real sequence, in a temporary folder: a normal ``pip install .`` into a fresh venv, a run that
compiles the kernels (the numba cache must land in the per-user cache folder, and no file may appear
under the installed packages), then an editable install over it, then ``gymnasium.make("Enclose-v0")``
and ``from enclose_env import EncloseCore`` from another folder. The fresh venv sees the current
environment's dependencies through a ``.pth`` path (so nothing is downloaded and each install takes
seconds: ``--no-deps --no-build-isolation``), while the project itself is only what it installs.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("enclose_env", "baselines", "agents", "enclose_cli")

# a run that compiles every cached numba function of the project: the core's kernel and sensing
# (through the Gymnasium env) and the planner's compiled FOV check (strategy D plans)
COMPILE_RUN = """
import gymnasium, numpy as np, enclose_env
env = gymnasium.make("Enclose-v0", horizon=5)
env.reset(seed=0)
env.step(env.action_space.sample())
from enclose_env.config import EnvConfig
from enclose_env.target import paper_ellipse
from baselines.strategies import plan_for_config
plan_for_config(EnvConfig(), "variable-angles", paper_ellipse())
print("ran", enclose_env.__file__)
"""

CHECK_RUN = """
import gymnasium, enclose_env
from enclose_env import EncloseCore
env = gymnasium.make("Enclose-v0", horizon=5)
env.reset(seed=0)
print("ok", enclose_env.__file__, EncloseCore.__name__)
"""


def _copy_source(dst: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "*.nbi", "*.nbc")
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=ignore)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / f, dst / f)


def _files_under(site: Path) -> set[str]:
    return {str(p.relative_to(site)) for pkg in PACKAGES if (site / pkg).exists() for p in (site / pkg).rglob("*")}


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    src, venv, elsewhere, cache = tmp / "src", tmp / "venv", tmp / "elsewhere", tmp / "cache"
    src.mkdir()
    elsewhere.mkdir()
    _copy_source(src)
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    # the current environment's dependencies (and pip), appended after the venv's own site-packages;
    # a plain path line does not run that folder's own .pth files, so the editable install of this
    # checkout that the current environment may hold stays invisible
    (site / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.update(XDG_CACHE_HOME=str(cache), PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1")

    def run(*args, cwd=elsewhere):
        return subprocess.run([str(py), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)

    pip = ("-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation")
    out = {"site": site, "cache": cache, "src": src}
    out["install"] = run(*pip, str(src))
    out["after_install"] = _files_under(site)
    out["compile"] = run("-c", COMPILE_RUN)
    out["after_compile"] = _files_under(site)
    out["editable"] = run(*pip, "-e", str(src))
    out["check"] = run("-c", CHECK_RUN)
    out["cli"] = subprocess.run([str(venv / "bin" / "enclose"), "--help"], cwd=elsewhere, env=env,
                                capture_output=True, text=True, timeout=300)
    return out


@pytest.mark.slow
def test_normal_install_then_a_run_writes_nothing_into_the_installed_package(sequence):
    assert sequence["install"].returncode == 0, sequence["install"].stderr
    assert "enclose_env/core.py" in sequence["after_install"]
    assert sequence["compile"].returncode == 0, sequence["compile"].stderr
    assert str(sequence["site"]) in sequence["compile"].stdout  # it ran the installed copy
    new = sequence["after_compile"] - sequence["after_install"]
    assert not new, f"files appeared under the installed package: {sorted(new)}"
    # the kernels were cached, in the per-user folder
    # (numba names each cache folder after the source's folder: enclose_env_<hash>, ...)
    cached = [(p.parent.name, p.name.split("-")[0]) for p in (sequence["cache"] / "enclose-env" / "numba").rglob("*.nbi")]
    assert any(d.startswith("enclose_env_") and n == "_kernels.step_observe" for d, n in cached), cached
    assert any(not d.startswith("enclose_env_") for d, _ in cached), cached  # the planner's compiled check


def test_editable_install_over_it_leaves_a_working_package(sequence):
    assert sequence["editable"].returncode == 0, sequence["editable"].stderr
    check = sequence["check"]
    assert check.returncode == 0, check.stderr
    m = re.search(r"^ok (\S+) EncloseCore$", check.stdout, re.M)
    assert m and Path(m.group(1)).is_relative_to(sequence["src"]), check.stdout
    # the old installed copy is gone entirely: no namespace-package shell is left behind
    assert not (sequence["site"] / "enclose_env").exists()
    assert sequence["cli"].returncode == 0 and "reproduce" in sequence["cli"].stdout, sequence["cli"].stderr


def test_every_cached_numba_function_goes_through_the_cache_helper():
    """A plain ``njit(cache=True)`` would put its cache next to the source, i.e. into site-packages."""
    offenders = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            if path.name == "compiled.py":
                continue
            text = path.read_text()
            if re.search(r"cache\s*=\s*True", text) or re.search(r"^from numba import .*\b(njit|jit|vectorize)\b", text, re.M):
                offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f"use enclose_env.util.compiled.njit_cached / vectorize_cached in {offenders}"


def test_cache_folder_respects_numba_cache_dir_and_xdg(tmp_path, monkeypatch):
    code = "from enclose_env.util.compiled import cache_dir; print(cache_dir())"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == tmp_path / "xdg" / "enclose-env" / "numba"
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == tmp_path / "mine"
