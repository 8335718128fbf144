"""Target registry: the tests that also use `enclose_cli` (the others: tests/env/test_target_registry.py)."""

import pytest
from enclose_cli.plan import plan as plan_cmd
from enclose_cli.simulate import simulate as simulate_cmd
from enclose_env import target as T
from enclose_env.config import EnvConfig


def _choices(cmd, name):
    return tuple(next(p for p in cmd.params if p.name == name).type.choices)


def test_every_reader_lists_the_registry():
    assert T.TARGET_NAMES == tuple(T.TARGETS) == (
        "paper-ellipse", "line", "circle", "figure-eight", "random", "csv", "evader", "evader-gap")
    assert _choices(simulate_cmd, "target") == T.TARGET_NAMES
    assert _choices(plan_cmd, "target") == (*T.FIXED_TARGETS, "csv")
    assert T.FIXED_TARGETS == ("paper-ellipse", "line", "circle", "figure-eight")
    # a scene (target, obstacles) is one name in both commands, from the one scene registry
    from enclose_env.scenarios import SCENARIOS

    assert _choices(plan_cmd, "scenario") == _choices(simulate_cmd, "scenario") == tuple(SCENARIOS)
    with pytest.raises(ValueError) as err:
        EnvConfig(target="spiral")
    assert str(list(T.TARGETS)) in str(err.value)
