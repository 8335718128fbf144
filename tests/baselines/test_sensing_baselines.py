"""Sensing: the tests that also use `baselines` (the others: tests/env/test_sensing.py)."""

import numpy as np
from enclose_env.sensing import usable_half_angle


def test_planner_constraint_uses_the_same_formula_less_its_margin():
    from baselines.constraints import effective_fov

    d = np.linspace(1.5, 9.0, 7)
    np.testing.assert_array_equal(effective_fov(0.5, 1.0, d, 0.01), usable_half_angle(0.5, 1.0, d) - 0.01)
