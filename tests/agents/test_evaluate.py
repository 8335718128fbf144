"""Evaluation bank and report: deterministic for a seed, identical initial conditions for every
policy, held-out seeds, the expert at 100 % time-in-FOV on the paper scenario."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from agents.evaluation.evaluate import (
    EvalBank,
    ModelPolicy,
    evaluate_policies,
    write_report,
)
from agents.seeds import EVAL_SEED_BASE, TRAIN_SEED_LIMIT
from enclose_env.envs.vec_env import EncloseVecEnv
from baselines.policy_spec import make_analytic_policy as make_policy
from enclose_env.config import EnvConfig

torch.set_num_threads(1)


def _model() -> PPO:
    env = EncloseVecEnv(EnvConfig(target="random", horizon=20), n_envs=1)
    return PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})


def test_bank_seeds_are_held_out_and_fixed():
    bank = EvalBank(n_random=20, seed=0)
    groups = bank.groups()
    assert [g[0] for g in groups] == ["paper", "random"]
    seeds = groups[1][2]
    assert len(seeds) == 20 and min(seeds) >= EVAL_SEED_BASE > TRAIN_SEED_LIMIT
    assert groups[1][1].target == "random" and groups[0][1].target == "paper-ellipse"
    assert EvalBank(n_random=20, seed=1).groups()[1][2][0] != seeds[0]
    with pytest.raises(ValueError, match="n_random"):
        EvalBank(n_random=-1)
    with pytest.raises(ValueError, match="empty"):
        EvalBank(n_random=0, include_paper=False)
    with pytest.raises(ValueError, match="policies"):
        evaluate_policies({}, bank)


def test_evaluation_is_deterministic_and_policies_share_initial_conditions(tmp_path):
    bank = EvalBank(n_random=3, seed=2, horizon=120)
    policies = {"learned": ModelPolicy(_model()), "rigid": make_policy("expert:rigid")}
    r1 = evaluate_policies(policies, bank)
    r2 = evaluate_policies({"learned": ModelPolicy(_model()), "rigid": make_policy("expert:rigid")}, bank)
    assert r1.episodes == r2.episodes
    # identical initial conditions: the t = 0 sample of every policy is the same state
    np.testing.assert_array_equal(r1.paper["learned"]["poses"][0], r1.paper["rigid"]["poses"][0])
    np.testing.assert_array_equal(r1.paper["learned"]["bearing"][0], r1.paper["rigid"]["bearing"][0])
    assert len(r1.episodes) == 2 * 4
    write_report(r1, tmp_path / "a")
    write_report(r2, tmp_path / "b", plots=False)
    assert (tmp_path / "a" / "episodes.csv").read_text() == (tmp_path / "b" / "episodes.csv").read_text()
    for f in (
        "report.md",
        "summary.csv",
        "summary.json",
        "trajectories.png",
        "beta.png",
        "formation.png",
        "fov_bank.png",
    ):
        assert (tmp_path / "a" / f).is_file(), f
    rows = list(csv.DictReader((tmp_path / "a" / "episodes.csv").open()))
    for row in rows:
        for k, v in row.items():
            if k not in ("policy", "group", "episode"):
                assert math.isfinite(float(v)), (k, v)
    # the rigid formation's scale error is tiny and its effort is that of following the target
    rigid = [r for r in r1.episodes if r["policy"] == "rigid"]
    assert all(r["scale_error_rel_mean_overall"] < 0.01 for r in rigid)
    assert "| learned | bank |" in (tmp_path / "a" / "report.md").read_text()


def test_expert_scores_100_percent_in_fov_on_the_paper_scenario():
    res = evaluate_policies(
        {"ca": make_policy("expert:constant-angles"), "rigid": make_policy("rigid")}, EvalBank(n_random=0)
    )
    by = {r["policy"]: r for r in res.episodes}
    assert by["ca"]["time_in_fov_mean"] == 100.0 and by["ca"]["min_fov_margin_deg_overall"] >= 0.0
    # the rigid formation loses the target around the curvature peaks (paper Fig. 3), so the
    # metric is not trivially 100 %
    assert by["rigid"]["time_in_fov_mean"] < 95.0
    assert "constant-angles" in res.plans and res.plans["constant-angles"]["d"].shape == (2001, 5)


