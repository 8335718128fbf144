"""Rollout: the tests that also use `baselines` (the others: tests/env/test_rollout.py)."""

import numpy as np
import pytest
from baselines.expert import make_expert
from baselines.policies import rigid_formation_policy
from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS, EncloseCore
from enclose_env.rollout import rollout
from loops import NOISY, plain_loop




@pytest.mark.parametrize("make", [rigid_formation_policy, lambda: make_expert("constant-scale")])
def test_rollout_records_exactly_what_a_plain_loop_sees(make):
    core, ref = plain_loop(NOISY, make(), [3, 4, 5])
    res = rollout(EncloseCore(NOISY, 3), make(), [3, 4, 5])
    assert res.n_steps == NOISY.horizon and res.truncated.all() and not res.terminated.any()
    for k in (*INFO_KEYS, "poses", "target", "actions"):
        np.testing.assert_array_equal(res[k], ref[k], err_msg=k)
    np.testing.assert_array_equal(res.returns, ref["returns"])
    assert res["valid"].all() and res["times"][-1] == pytest.approx(NOISY.horizon * NOISY.dt)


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
