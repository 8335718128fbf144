"""Team size (agents.study.team): a policy trained at N = 5 evaluated at other N, and the goal that
compares it with the expert planned for each N."""

import numpy as np
import pytest

from baselines.policy_spec import make_analytic_policy

from agents.study.runner import StudyConfig
from agents.study.team import TEAM_EXPERT, team_size_goals, team_size_rows, team_size_table


def test_rows_cover_every_team_size_and_entry(tmp_path):
    cfg = StudyConfig.quick().replace(team_sizes=(3, 6), team_random=1, horizon=40)
    rows = team_size_rows(make_analytic_policy("expert:constant-scale", default_fallback="rigid"), cfg, tmp_path)
    assert sorted({r["n_robots"] for r in rows}) == [3, 6]
    assert [r["entry"] for r in rows if r["n_robots"] == 3] == ["paper", "random_00"]
    assert all(0.0 <= r["time_in_fov"] <= 100.0 and np.isfinite(r["scale_error"]) for r in rows)


def _result(policy, values):
    return {"spec": {"policy": policy}, "team_size": [
        {"n_robots": n, "entry": "paper", "time_in_fov": v, "scale_error": 0.1} for n, v in values.items()]}


def test_the_goal_is_the_worst_gap_to_the_expert():
    results = [_result(TEAM_EXPERT, {3: 99.0, 5: 100.0}), _result("ppo-a", {3: 98.6, 5: 100.0}),
               _result("ppo-a", {3: 98.6, 5: 100.0}), _result("ppo-b", {3: 98.4, 5: 99.9})]
    table = team_size_table(results)
    assert table["ppo-a"]["3"]["episodes"] == 2 and table[TEAM_EXPERT]["5"]["time_in_fov"] == 100.0
    goals = {g["goal"].split(":")[1].split()[0]: g for g in team_size_goals(table)}
    assert goals["ppo-a"]["met"] and goals["ppo-a"]["value"] == pytest.approx(0.4)
    assert not goals["ppo-b"]["met"] and goals["ppo-b"]["missed_by"] == pytest.approx(0.1)


def test_bad_team_settings_name_the_parameter():
    with pytest.raises(ValueError, match=r"team_sizes entry 0 is outside the allowed range \[1, "):
        StudyConfig(team_sizes=(0, 5))
    with pytest.raises(ValueError, match=r"team_random = 60 is outside the allowed range \[0, n_random = 50\]"):
        StudyConfig(team_random=60)
