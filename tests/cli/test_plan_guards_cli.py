"""Plan guards: the tests that also use `enclose_cli` (the others: tests/baselines/test_plan_guards.py)."""

from __future__ import annotations
import math
import numpy as np
import pytest
from click.testing import CliRunner
from enclose_cli.main import main


def _csv(tmp_path, rows, name="tg.csv"):
    p = tmp_path / name
    p.write_text("t,v,omega\n" + "".join(f"{t!r},{v!r},{w!r}\n" for t, v, w in rows))
    return p


def _profile(t_end=60.0, v=0.5, n=601):
    t = np.linspace(0.0, t_end, n)
    return [(float(x), v, 0.02 * math.sin(0.1 * x)) for x in t]


@pytest.mark.parametrize("strategy", ["constant-scale", "variable-angles"])
@pytest.mark.parametrize(("rows", "column"), [
    (lambda: [(t, 1e300 if k == 7 else v, w) for k, (t, v, w) in enumerate(_profile())], "'v'"),
    (lambda: _profile(t_end=1e300), "'t'"),
    (lambda: [(t, v, 50.0 if k == 3 else w) for k, (t, v, w) in enumerate(_profile())], "'omega'"),
    (lambda: _profile(t_end=5e6, n=50), "spans"),
    (lambda: _profile(t_end=1e-3, n=50), "step"),
])
def test_cli_refuses_profiles_outside_the_physical_range(tmp_path, strategy, rows, column):
    path = _csv(tmp_path, rows())
    out = tmp_path / "plan.npz"
    res = CliRunner().invoke(main, ["plan", "--strategy", strategy, "--target-csv", str(path), "--json",
                                    "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert column in res.output and "allowed" in res.output and "Traceback" not in res.output
    assert not out.exists()
