"""The one strategy registry: the planner, the experts and the CLI read the same names."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import expert
from baselines.plan import ConstantFormationPlan
from baselines.strategies import ONLINE, STRATEGIES, SampledTarget, make_plan, registry
from enclose_env.geometry import default_formation_angles
from enclose_env.target import paper_ellipse


def test_registry_lists_the_paper_strategies_in_order():
    assert STRATEGIES[:5] == ("constant-scale", "variable-scale", "constant-angles", "variable-angles", "combined")
    assert ONLINE == {s.name: s.online for s in registry.strategies()}
    assert [s for s in STRATEGIES if ONLINE[s]][:2] == ["constant-scale", "constant-angles"]
    for s in registry.strategies():
        assert s.description and callable(s.build)
    assert expert.expert_strategies() == ("rigid",) + STRATEGIES
    with pytest.raises(ValueError, match="not one of"):
        registry.get("nope")
    with pytest.raises(ValueError, match="twice"):
        registry.register(registry.Strategy("constant-scale", lambda *a, **k: None, online=True, description="x"))




def test_a_registered_strategy_is_planned_through_make_plan(monkeypatch):
    """A new strategy is a module that registers itself: make_plan dispatches to it and hands it the
    target sampled once on the planning grid (with midpoints for an offline strategy)."""
    seen = {}

    def build(target, radii, angles, beta, **kw):
        seen["target"], seen["kw"] = target, kw
        # strategy A's scale d_c = 10/pi m on the paper's ellipse: a plan that passes make_plan's check
        return ConstantFormationPlan(strategy="probe", formation_angles=angles, fov_half_angle=beta,
                                     meta={}, radii=radii * 0 + 10 / math.pi, angles=angles)

    monkeypatch.setitem(registry._REGISTRY, "probe",
                        registry.Strategy("probe", build, online=False, description="test", options=("alpha",)))
    tg = paper_ellipse()
    p = make_plan("probe", tg, formation_radii=5.0, formation_angles=default_formation_angles(5),
                  fov_half_angle=math.radians(30), alpha=0.25)
    assert p.strategy == "probe" and p.meta["solve_time_s"] >= 0
    st = seen["target"]
    assert isinstance(st, SampledTarget) and st.t.size == 2 * tg.t.size - 1
    assert np.allclose(st.states.x[::2], tg.x, atol=1e-9)  # the knots, exactly where they are
    assert seen["kw"]["alpha"] == 0.25
    with pytest.raises(ValueError, match="offline"):
        make_plan("probe", None, kappa_max=0.1, formation_radii=5.0, formation_angles=default_formation_angles(5),
                  fov_half_angle=math.radians(30))


def test_sampled_target_remembers_only_for_itself():
    tg = paper_ellipse()
    a = SampledTarget.sample(tg)
    c = np.linspace(0, 200, 11)
    assert a.at(c) is a.at(c.copy())  # one evaluation per grid within one planning call
    b = SampledTarget.sample(tg)
    assert b.at(c) is not a.at(c)
    assert np.allclose(a.curvature, tg.omega / tg.v)
    with pytest.raises(ValueError, match="strictly increasing"):
        SampledTarget.sample(tg, np.array([0.0, 0.0, 1.0]))
