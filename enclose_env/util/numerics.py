"""Reproducible numerics across x86 CPUs. torch's CPU wheel picks its matrix and element-wise kernels by
the processor's vector instructions (MKL's AVX-512 or AVX2 code path; ATen's AVX2 or scalar kernels),
and they round differently: the same seeded 25 600-step PPO run gives a different model on each path,
and after millions of steps a different policy. Importing the project therefore pins both to their
AVX2 paths, which every AVX2 processor has (``MKL_CBWR=AVX2``: MKL's conditional numerical
reproducibility; ``ATEN_CPU_CAPABILITY=avx2``), unless the environment sets them already, torch was
imported before (then it is too late, and :data:`NUMERICS` says so), or the processor has no AVX2.
:data:`NUMERICS` is recorded with every training run.

This module runs first when ``enclose_env`` (which every other package of the project imports, and
whose VecEnv face imports torch through SB3) is imported; it reads only ``/proc/cpuinfo`` and the
environment.
"""

from __future__ import annotations

import os as _os
import sys as _sys


def _pin_numerics() -> dict[str, str | None]:
    try:
        with open("/proc/cpuinfo") as f:
            avx2 = " avx2 " in f.read(1 << 20).replace("\n", " ")
    except OSError:
        avx2 = False
    first = "torch" in _sys.modules
    if avx2 and not first:
        _os.environ.setdefault("MKL_CBWR", "AVX2")
        _os.environ.setdefault("ATEN_CPU_CAPABILITY", "avx2")
    return {"MKL_CBWR": _os.environ.get("MKL_CBWR"), "ATEN_CPU_CAPABILITY": _os.environ.get("ATEN_CPU_CAPABILITY"),
            "torch_imported_first": first}


#: the numerics settings in force (see the module docstring)
NUMERICS = _pin_numerics()
