"""Every benchmark script imports on the core install (the bench extra's packages load lazily), and
the bench extra pins the versions whose modules the benchmarks use."""

import ast
import importlib.util
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_script_imports(script, monkeypatch):
    monkeypatch.syspath_prepend(str(script.parent))
    spec = importlib.util.spec_from_file_location(f"_bench_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # module level only: main() runs under `if __name__ == "__main__"`
    assert module.__doc__, f"{script.name} has no docstring saying what it measures"


def test_bench_extra_pins_the_modules_the_benchmarks_import():
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["bench"]
    pins = dict(re.fullmatch(r"([\w-]+)==([\w.]+)", req).groups() for req in extra)
    assert set(pins) == {"mpe2", "vmas", "supersuit"}, extra
    imported = set()
    for script in SCRIPTS:
        for node in ast.walk(ast.parse(script.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "mpe2":
                imported |= {a.name for a in node.names}
    # mpe2 1.2 renamed its modules; 1.1.x has simple_spread_v3
    assert imported == {"simple_spread_v3"} and pins["mpe2"].startswith("1.1.")
