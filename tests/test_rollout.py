"""The one rollout loop (enclose_env.rollout) against a plain loop written here: the same samples for
every former caller (simulate, the experts' runs, the evaluation), early ends in a batch, callbacks."""

import numpy as np
import pytest

from agents.evaluate import _rollout as evaluate_rollout
from baselines.expert import make_expert, start_on_plan
from baselines.policies import rigid_formation_policy
from enclose_cli.simulate import plan_start
from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS, EncloseCore
from enclose_env.metrics import summarize
from enclose_env.rollout import reset_perturbation, rollout, run_episode


def plain_loop(cfg, policy, seeds, start=None):
    """The loop every caller had before: reset, policy.reset, optional start, predict/step to the horizon."""
    core = EncloseCore(cfg, len(seeds))
    obs, info = core.reset(seeds=list(seeds))
    policy.reset(core)
    if start is not None:
        obs, info = start(core, policy)
    infos, poses, targets, acts, ret = [info], [core.robots.copy()], [core.target_state().copy()], [], 0.0
    for _ in range(core.horizon):
        a, _ = policy.predict(obs.reshape(core.B * core.N, -1), deterministic=True)
        a = np.asarray(a, dtype=float).reshape(core.B, core.N, 2)
        obs, rew, _, _, info = core.step(a)
        ret = ret + rew.mean(axis=1)
        infos.append(info), poses.append(core.robots.copy()), targets.append(core.target_state().copy()), acts.append(a)
    out = {k: np.stack([i[k] for i in infos]) for k in INFO_KEYS}
    out.update(poses=np.stack(poses), target=np.stack(targets), actions=np.stack(acts), returns=ret)
    return core, out


NOISY = EnvConfig(horizon=120, target="random", init_position_noise=0.3, init_heading_noise=0.1, bearing_noise_std=0.01)


@pytest.mark.parametrize("make", [rigid_formation_policy, lambda: make_expert("constant-scale")])
def test_rollout_records_exactly_what_a_plain_loop_sees(make):
    core, ref = plain_loop(NOISY, make(), [3, 4, 5])
    res = rollout(EncloseCore(NOISY, 3), make(), [3, 4, 5])
    assert res.n_steps == NOISY.horizon and res.truncated.all() and not res.terminated.any()
    for k in (*INFO_KEYS, "poses", "target", "actions"):
        np.testing.assert_array_equal(res[k], ref[k], err_msg=k)
    np.testing.assert_array_equal(res.returns, ref["returns"])
    assert res["valid"].all() and res["times"][-1] == pytest.approx(NOISY.horizon * NOISY.dt)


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


def test_reset_perturbation_is_the_seeded_noise():
    """The perturbation is the difference to the poses of a noise-free reset of the same target."""
    cfg = EnvConfig(horizon=10, init_position_noise=0.5, init_heading_noise=0.3)
    clean = EncloseCore(cfg.replace(init_position_noise=0.0, init_heading_noise=0.0), 2)
    clean.reset(seeds=1)
    noisy = EncloseCore(cfg, 2)
    noisy.reset(seeds=1)
    pert = reset_perturbation(noisy)
    assert np.abs(reset_perturbation(clean)).max() < 1e-12
    np.testing.assert_allclose(pert[..., :2], noisy.robots[..., :2] - clean.robots[..., :2], atol=1e-12)
    assert 0.05 < np.std(pert[..., :2]) < 2.0 and np.abs(pert[..., 2]).max() <= np.pi


class StopInEnv1:
    """Rigid feed-forward in env 0; env 1's robots stand still, so the moving target runs into one."""

    def __init__(self):
        self.inner = rigid_formation_policy()
        self.masks = []

    def reset(self, core, env_mask=None):
        self.masks.append(None if env_mask is None else np.asarray(env_mask).copy())
        self.inner.reset(core, env_mask)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        act, state = self.inner.predict(obs, state, episode_start, deterministic)
        act = np.array(act).reshape(2, -1, 2)
        act[1] = 0.0
        return act.reshape(obs.shape[0], 2), state


COLLIDING = EnvConfig(horizon=300, robot_safety_radius=1.0, target_safety_radius=2.0, terminate_on_collision=True)


def test_an_env_that_ends_early_is_restarted_unrecorded_until_the_batch_ends():
    pol = StopInEnv1()
    calls = []
    res = rollout(EncloseCore(COLLIDING, 2), pol, 0, callback=lambda k, core, info, done: calls.append((k, done.copy())))
    ended = int(np.flatnonzero(res["valid"][:, 1])[-1])
    assert res.terminated[1] and not res.terminated[0] and res.truncated[0]
    assert 0 < ended < 300 and res["collision"][ended, 1].any() and not res["collision"][:, 0].any()
    assert not res["valid"][ended + 1:, 1].any() and res["valid"][:, 0].all()
    assert pol.masks[0] is None and len(pol.masks) > 2  # env 1 keeps running into the target
    assert all(np.array_equal(m, [False, True]) for m in pol.masks[1:])
    assert [k for k, _ in calls] == list(range(1, 301)) and calls[-1][1].all()
    assert calls[ended - 1][1].tolist() == [False, True]
    metrics = res.summarize()
    assert metrics[1]["n_steps"] == ended and metrics[0]["n_steps"] == 300


def test_a_single_env_stops_at_its_end_and_steps_can_be_fewer():
    class Stand:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((obs.shape[0], 2)), state

    res = rollout(EncloseCore(COLLIDING, 1), Stand(), 0)
    assert res.terminated[0] and res.n_steps < 300 and res["poses"].shape[0] == res.n_steps + 1
    short = rollout(EncloseCore(NOISY, 2), rigid_formation_policy(), 1, steps=7)
    assert short.n_steps == 7 and not short.truncated.any() and short["target"].shape == (8, 2, 7)
    with pytest.raises(ValueError, match="steps"):
        rollout(EncloseCore(NOISY, 1), rigid_formation_policy(), 1, steps=-1)
