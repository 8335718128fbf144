"""Strategy registry: the tests that also use `enclose_cli` (the others: tests/baselines/test_strategy_registry.py)."""

from __future__ import annotations
from baselines.strategies import STRATEGIES


def test_cli_choices_come_from_the_registry():
    from enclose_cli.plan import plan

    opt = next(p for p in plan.params if p.name == "strategy")
    assert tuple(opt.type.choices) == STRATEGIES
