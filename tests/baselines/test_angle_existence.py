"""Section IV-D's guarantee: wherever constant angles (strategy C) exist for a robot, the variable
angles of strategy D and the combined strategy exist for it too; and every plan keeps the target in
view between its samples (camera geometry on a grid 4 times finer than the samples, not aligned)."""

from __future__ import annotations

import pytest
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as hst

from baselines.strategies import InfeasiblePlanError, make_plan
from baselines.target_bank import bank_target
from enclose_env.geometry import camera_angles, default_formation_angles
from enclose_env.references import projection_angle

BETA = math.radians(30.0)
TH0 = default_formation_angles(5)


def _fov_excess(plan, target) -> float:
    """max |beta_ti| - usable beta over a grid 4 times finer than the target's samples (rad)."""
    tt = np.linspace(target.t[0], target.t[-1], 4 * target.t.size + 7)
    st, r = target.evaluate(tt), plan.references(target, tt)
    b = projection_angle(st.x[:, None] - r.x, st.y[:, None] - r.y, r.phi, camera_angles(TH0))
    assert np.all(np.isfinite(b)) and np.all(np.isfinite(r.velocity))
    return float(np.max(np.abs(b)) - plan.fov_half_angle)


@pytest.mark.slow
@settings(max_examples=200, deadline=None, derandomize=True)
@given(k=hst.integers(0, 10**6), d0=hst.sampled_from([4.0, 6.0, 8.0]))
def test_variable_angles_exist_wherever_constant_angles_do(k, d0):
    target = bank_target(k, duration=40.0)
    kw = dict(formation_radii=d0, formation_angles=TH0, fov_half_angle=BETA)
    failed = {}
    for s in ("constant-angles", "variable-angles", "combined"):
        try:
            plan = make_plan(s, target, **kw)
        except InfeasiblePlanError as exc:
            assert exc.robots, s  # an infeasible plan names its robots
            failed[s] = set(exc.robots)
            continue
        failed[s] = set()
        assert _fov_excess(plan, target) <= 1e-9, (s, k, d0)
        assert plan.meta["min_fov_margin" if s != "constant-angles" else "fov_margin"] >= 0
    c_exists = set(range(TH0.size)) - failed["constant-angles"]
    assert not failed["variable-angles"] & c_exists, (k, d0, failed)
    assert not failed["combined"] & c_exists, (k, d0, failed)


def test_the_bank_holds_one_sided_targets_of_both_signs():
    for k, sign in ((1, 1.0), (2, -1.0)):
        tg = bank_target(k)
        assert np.all(sign * tg.omega / tg.v > 0)
    tg = bank_target(0)
    kap = tg.omega / tg.v
    assert kap.min() < 0 < kap.max()
