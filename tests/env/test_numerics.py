"""Importing the project pins torch's CPU kernel paths (enclose_env/util/numerics.py), so a seeded
training run gives the same model on every x86 processor with AVX2."""

import subprocess
import sys
from pathlib import Path

import pytest

HAS_AVX2 = Path("/proc/cpuinfo").is_file() and " avx2 " in Path("/proc/cpuinfo").read_text().replace("\n", " ")


@pytest.mark.skipif(not HAS_AVX2, reason="the pin applies to x86 processors with AVX2 only")
def test_importing_the_project_first_pins_the_kernel_paths():
    code = ("import os, enclose_env, torch; from enclose_env.util.numerics import NUMERICS; "
            "print(os.environ['MKL_CBWR'], os.environ['ATEN_CPU_CAPABILITY'], NUMERICS['torch_imported_first'])")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["AVX2", "avx2", "False"]


def test_torch_first_is_said_and_a_users_setting_is_kept():
    code = ("import os; os.environ['MKL_CBWR'] = 'COMPATIBLE'; import torch, enclose_env; "
            "from enclose_env.util.numerics import NUMERICS; print(NUMERICS['MKL_CBWR'], NUMERICS['torch_imported_first'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["COMPATIBLE", "True"]
