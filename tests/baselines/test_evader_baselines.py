"""Evader: the tests that also use `baselines` (the others: tests/env/test_evader.py)."""

import pytest
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout


def test_online_experts_plan_from_the_curvature_bound_offline_ones_are_refused():
    from baselines.expert import curvature_bound, make_expert, start_on_plan

    core = EncloseCore(EnvConfig(target="evader-gap", horizon=300, formation_radius=3.0), 2)
    core.reset(seeds=0)
    k = core.cfg.random_kappa_max
    assert curvature_bound(core) == (-k, k)
    with pytest.raises(ValueError, match="online strategy"):
        make_expert("variable-scale").reset(core)
    r = rollout(core, make_expert("constant-angles"), seeds=0, start=start_on_plan)
    assert r["in_fov"].mean() > 0.99  # the gap law turns slowly: the plan holds (measured 100 %)
