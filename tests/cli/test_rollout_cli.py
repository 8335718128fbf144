"""Rollout: the tests that also use `enclose_cli` (the others: tests/env/test_rollout.py)."""

import numpy as np
from agents.evaluation.evaluate import _rollout as evaluate_rollout
from baselines.expert import make_expert, start_on_plan
from enclose_cli.simulate import plan_start
from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS
from enclose_env.metrics import summarize
from enclose_env.rollout import reset_perturbation, run_episode
from loops import NOISY, plain_loop




def test_the_evaluation_and_simulate_metrics_equal_the_plain_loop():
    pol = make_expert("constant-scale")
    core, ref = plain_loop(NOISY, pol, [7, 8])
    arrays = {k: ref[k] for k in INFO_KEYS}
    arrays.update(poses=ref["poses"], actions=ref["actions"], valid=np.ones(ref["in_fov"].shape[:2], bool),
                  action_valid=np.ones(ref["actions"].shape[:2], bool), times=NOISY.dt * np.arange(NOISY.horizon + 1))
    expected = summarize(arrays, dt=core.dt, radii=core.radii, speed_scale=core.speed_scale, theta0=core.theta0)
    rows, ev_arrays, _ = evaluate_rollout(make_expert("constant-scale"), NOISY, [7, 8])
    for b in range(2):
        got = dict(rows[b])
        assert got.pop("return") == float(ref["returns"][b])
        assert got == expected[b]
    np.testing.assert_array_equal(ev_arrays["target_xy"], ref["target"][..., :2])
    # simulate: B = 1, started on the plan plus the reset's perturbation
    cfg = EnvConfig(horizon=80, init_position_noise=0.4, init_heading_noise=0.2)
    _, ref1 = plain_loop(cfg, make_expert("variable-scale"), [2],
                         start=lambda c, p: start_on_plan(c, p, reset_perturbation(c)))
    summary, res = run_episode(cfg, make_expert("variable-scale"), 2, start=plan_start)
    np.testing.assert_array_equal(res["poses"], ref1["poses"])
    assert summary["n_steps"] == 80 and summary["time_in_fov"] == res.summarize()[0]["time_in_fov"]
