"""Property tests: whatever CSV content, EnvConfig mapping or action dict a user gives, the library
raises only the documented ValueError (with a message) or works, and the CLI never shows a traceback."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enclose_env import target as tg
from enclose_env.config import EnvConfig
from enclose_env.envs.parallel_env import EncloseParallelEnv

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6))
_field = st.one_of(
    _number.map(repr), st.sampled_from(["", " ", "nan", "inf", "-inf", "abc", '"1"', "1e999", "0x10", "1_0", "\u00e9"]),
    st.text(max_size=8),
)
_values = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(), st.text(max_size=6),
    st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.text(max_size=3)), max_size=6),
    st.dictionaries(st.text(max_size=5), st.floats(), max_size=2),
)


@SETTINGS
@given(header=st.sampled_from(["t,v,omega", "\ufefft,v,omega", "omega,t,v,extra", "t,v", "t;v;omega", ""]),
       rows=st.lists(st.lists(_field, min_size=0, max_size=4), max_size=12),
       newline=st.sampled_from(["\n", "\r\n"]))
def test_csv_content_raises_only_value_errors(tmp_path_factory, header, rows, newline):
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    text = newline.join([header] + [",".join(r) for r in rows]) + newline
    path.write_text(text, encoding="utf-8")
    try:
        tm = tg.from_csv(path)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    for arr in (tm.t, tm.v, tm.omega, tm.vdot, tm.omegadot, tm.x, tm.y, tm.phi):
        assert np.all(np.isfinite(arr))
    assert np.all(np.diff(tm.t) > 0)


@SETTINGS
@given(data=st.dictionaries(st.sampled_from(sorted(EnvConfig.__dataclass_fields__) + ["bogus"]), _values, max_size=4))
def test_env_config_mappings_raise_only_value_errors(data):
    try:
        cfg = EnvConfig.from_dict(data)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


_action = st.one_of(
    st.lists(st.floats(), min_size=2, max_size=2), st.lists(st.floats(-1e6, 1e6), min_size=0, max_size=3),
    st.text(max_size=4), st.none(), st.just([1 + 2j, 0.0]), st.lists(st.text(max_size=2), min_size=2, max_size=2),
    st.builds(lambda a, b: np.array([a, b], dtype=np.float32), st.floats(width=32), st.floats(width=32)),
)


@SETTINGS
@given(actions=st.lists(_action, min_size=5, max_size=5))
def test_action_dicts_raise_only_value_errors_and_never_emit_non_finite(actions):
    env = EncloseParallelEnv(EnvConfig(horizon=20))
    env.reset(seed=1)
    acts = dict(zip(env.agents, actions))
    try:
        obs, rew, *_ = env.step(acts)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    assert all(math.isfinite(r) for r in rew.values())


_arg = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**9, 10**9).map(str),
                 st.sampled_from(["", "x", "1e300", "-0", "nan"]))


