"""Never a non-finite or absurd plan: profiles outside a physical range are refused (exit 2, naming
the column and the range), and no plan whose references are non-finite or leave the usable FOV is
called feasible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.plan import rigid_plan
from baselines.strategies import InfeasiblePlanError, make_plan, registry
from enclose_env.geometry import default_formation_angles
from enclose_env.target import PROFILE_RANGES, TargetMotion, from_csv, paper_ellipse

TH0 = default_formation_angles(5)
PAPER = dict(formation_radii=5.0, formation_angles=TH0, fov_half_angle=math.radians(30.0))


def _csv(tmp_path, rows, name="tg.csv"):
    p = tmp_path / name
    p.write_text("t,v,omega\n" + "".join(f"{t!r},{v!r},{w!r}\n" for t, v, w in rows))
    return p


def _profile(t_end=60.0, v=0.5, n=601):
    t = np.linspace(0.0, t_end, n)
    return [(float(x), v, 0.02 * math.sin(0.1 * x)) for x in t]




def test_loader_names_the_line_and_the_range(tmp_path):
    rows = _profile()
    rows[4] = (rows[4][0], -250.0, 0.0)
    with pytest.raises(ValueError, match=r"line 6: column 'v' = -250.0 is outside the allowed range \[-100, 100\] m/s"):
        from_csv(_csv(tmp_path, rows))
    lo, hi = PROFILE_RANGES["v"]
    ok = _profile(v=hi)  # the bounds themselves are allowed
    assert from_csv(_csv(tmp_path, ok, "ok.csv")).v.max() == hi


def test_planner_refuses_a_profile_built_in_code():
    t = np.linspace(0.0, 10.0, 101)
    tg = TargetMotion.from_velocity_profile(t, np.full(101, 1e300), np.zeros(101))
    for s in ("constant-scale", "variable-scale", "constant-angles", "variable-angles", "combined"):
        with pytest.raises(ValueError, match="'v' = 1e\\+300 is outside the allowed range"):
            make_plan(s, tg, **PAPER)


def test_a_plan_that_leaves_the_fov_is_never_feasible(monkeypatch):
    """Whatever a strategy returns, make_plan checks its references: the rigid formation loses the
    target on the paper's ellipse (Fig. 3), so a strategy returning it is refused."""
    build = lambda target, radii, angles, beta, **kw: rigid_plan(radii, angles, beta)
    monkeypatch.setitem(registry._REGISTRY, "rigid-probe",
                        registry.Strategy("rigid-probe", build, online=True, description="test"))
    with pytest.raises(InfeasiblePlanError, match="leave the usable FOV") as exc:
        make_plan("rigid-probe", paper_ellipse(), **PAPER)
    assert exc.value.robots and exc.value.times.size > 0
    nan_build = lambda target, radii, angles, beta, **kw: rigid_plan(radii * np.nan, angles, beta)
    monkeypatch.setitem(registry._REGISTRY, "nan-probe",
                        registry.Strategy("nan-probe", nan_build, online=True, description="test"))
    with pytest.raises(InfeasiblePlanError, match="not finite"):
        make_plan("nan-probe", paper_ellipse(), **PAPER)


def test_every_strategy_reports_a_non_negative_margin():
    tg = paper_ellipse()
    for s in registry.names():
        p = make_plan(s, tg, **PAPER)
        assert p.meta["min_fov_margin"] >= 0, s
