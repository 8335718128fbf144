"""Reliability props: the tests that also use `enclose_cli` (the others: tests/env/test_reliability_props.py)."""

from __future__ import annotations
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from enclose_cli.main import main


_arg = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**9, 10**9).map(str),
                 st.sampled_from(["", "x", "1e300", "-0", "nan"]))


@settings(max_examples=25, deadline=None)
@given(opt=st.sampled_from(["--d0", "--n-robots", "--fov-deg", "--target-radius", "--kappa-max", "--alpha",
                            "--fov-margin-deg", "--robot-safety-radius"]), value=_arg)
def test_plan_cli_never_shows_a_traceback(opt, value):
    res = CliRunner().invoke(main, ["plan", opt, value, "--json"])
    assert res.exit_code in (0, 2, 3), (opt, value, res.output, res.exception)
    assert res.exception is None or isinstance(res.exception, SystemExit), (opt, value, repr(res.exception))
    assert "Traceback" not in res.output
