"""Reliability: the tests that also use `baselines` (the others: tests/env/test_reliability.py)."""

from __future__ import annotations
import tracemalloc
from enclose_env.util import budget
from enclose_env import target as tg


def test_plan_estimate_bounds_what_the_planner_allocates():
    import math

    from baselines.strategies import STRATEGIES, make_plan
    from enclose_env.geometry import default_formation_angles

    target = tg.paper_ellipse(duration=60.0)
    for strategy in STRATEGIES:
        kw = dict(formation_radii=5.0, formation_angles=default_formation_angles(12), fov_half_angle=math.radians(30))
        make_plan(strategy, target, **kw)
        tracemalloc.start()
        make_plan(strategy, target, **kw)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= budget.estimate_plan_bytes(2 * target.t.size, 12), strategy
