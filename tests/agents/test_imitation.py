"""Behaviour cloning and DAgger on SB3 policies: cloning lowers the action error against the expert on
held-out states; the demonstrations carry the expert's labels and correct Monte-Carlo returns."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

from agents.sb3.imitation import action_error, bc_train, collect_demonstrations, dagger
from enclose_env.envs.vec_env import EncloseVecEnv
from baselines.policy_spec import make_analytic_policy as make_policy
from enclose_env.config import EnvConfig

torch.set_num_threads(1)

# sensing="full": the expert's labels are then a function of the observation alone (under camera
# sensing it also dead-reckons a lost target), which is what these tests of the BC machinery need
CFG = EnvConfig(target="random", horizon=60, init_position_noise=0.3, init_heading_noise=0.1, sensing="full")


def _venv(n_envs: int = 2) -> EncloseVecEnv:
    return EncloseVecEnv(CFG, n_envs=n_envs, expert=make_policy("expert:rigid"))


def test_demonstrations_are_expert_labels_on_visited_states():
    venv = _venv()
    demos = collect_demonstrations(venv, 20, seed=3)
    assert len(demos) == 20 * 10
    # brute force: replay the same seeds with the expert and compare every label
    ref = _venv()
    ref.seed(3)
    obs = ref.reset()
    for k in range(20):
        act = ref.expert_actions
        np.testing.assert_array_equal(demos.obs[k * 10 : (k + 1) * 10], obs)
        np.testing.assert_array_equal(demos.actions[k * 10 : (k + 1) * 10], act)
        obs, *_ = ref.step(act)


def test_monte_carlo_returns_match_a_direct_sum():
    gamma = 0.5  # horizon of 1% tail weight: h = 7 steps
    venv = _venv(1)
    demos = collect_demonstrations(venv, 80, seed=0, gamma=gamma)  # the episode ends at step 60
    ref = _venv(1)
    ref.seed(0)
    ref.reset()
    rewards = []
    for _ in range(80):
        _, r, _, _ = ref.step(ref.expert_actions)
        rewards.append(r)
    rewards = np.array(rewards, dtype=np.float64)  # (80, 5)
    ret = demos.returns.reshape(80, 5)
    for k in (0, 17, 59):  # inside the first episode: exact, a sum up to its end
        direct = sum(gamma ** (j - k) * rewards[j] for j in range(k, 60))
        np.testing.assert_allclose(ret[k], direct, rtol=1e-5)
    h = int(np.ceil(np.log(0.01) / np.log(gamma)))
    assert h == 7
    # second episode, cut by the chunk end: kept while the missing tail weighs < 1%, NaN after
    direct = sum(gamma ** (j - 65) * rewards[j] for j in range(65, 80))
    np.testing.assert_allclose(ret[65], direct, rtol=1e-5)
    assert np.isfinite(ret[: 80 - h]).all()
    assert np.isnan(ret[80 - h :]).all()


def test_bc_lowers_action_error_on_held_out_states():
    venv = _venv()
    train = collect_demonstrations(venv, 60, seed=0)
    heldout = collect_demonstrations(venv, 30, seed=100)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]})
    before = action_error(model.policy, heldout)
    res = bc_train(model.policy, train, epochs=40, batch_size=128, learning_rate=3e-3, seed=0, log_std=-2.0)
    after = action_error(model.policy, heldout)
    assert res.train_loss[-1] < res.train_loss[0]
    assert after < 0.25 * before, (before, after)
    assert torch.allclose(model.policy.log_std, torch.full_like(model.policy.log_std, -2.0))
    assert res.value_loss[-1] < res.value_loss[0]  # the value head learned the returns too


def test_bc_on_sac_actor():
    venv = _venv()
    train = collect_demonstrations(venv, 60, seed=0)
    heldout = collect_demonstrations(venv, 30, seed=100)
    model = SAC("MlpPolicy", venv, seed=0, device="cpu", buffer_size=1000, policy_kwargs={"net_arch": [64, 64]})
    before = action_error(model.policy, heldout)
    bc_train(model.policy, train, epochs=40, batch_size=128, learning_rate=3e-3, seed=0)
    assert action_error(model.policy, heldout) < 0.25 * before


def test_dagger_mixture_and_aggregation():
    venv = _venv()
    demos = collect_demonstrations(venv, 30, seed=0)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [32]})
    data, log = dagger(
        model.policy, venv, demos, iterations=2, steps=20, expert_probability0=0.5, decay=0.5, seed=1, epochs=5, batch_size=128
    )
    assert len(data) == len(demos) + 2 * 20 * 10
    assert [e["expert_probability"] for e in log] == [0.5, 0.25]
    with pytest.raises(ValueError, match="expert_probability"):
        collect_demonstrations(venv, 5, learner=model.policy, expert_probability=1.5)
    with pytest.raises(ValueError, match="learner"):
        collect_demonstrations(venv, 5, expert_probability=0.5)
    with pytest.raises(ValueError, match="expert"):
        collect_demonstrations(EncloseVecEnv(CFG), 5)


def test_bc_is_reproducible():
    venv = _venv()
    demos = collect_demonstrations(venv, 20, seed=0)

    def fit():
        m = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
        bc_train(m.policy, demos, epochs=2, batch_size=64, seed=4)
        return [p.detach().clone() for p in m.policy.parameters()]

    assert all(torch.equal(a, b) for a, b in zip(fit(), fit(), strict=True))


def test_every_stage_shows_progress(capsys):
    venv = _venv()
    demos = collect_demonstrations(venv, 5, seed=0, progress=True)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    bc_train(model.policy, demos, epochs=3, progress=True)
    dagger(model.policy, venv, demos, iterations=2, steps=3, epochs=2, progress=True)
    err = capsys.readouterr().err
    assert "demonstrations" in err and "/5 steps" in err  # stderr is not a terminal: plain lines
    assert "\r" not in err and "\x1b" not in err
    assert "behaviour cloning" in err and "batch" in err
    assert "DAgger" in err and "2/2" in err and "DAgger 2/2 collect" in err and "DAgger 2/2 retrain" in err
    collect_demonstrations(venv, 2, seed=0)
    bc_train(model.policy, demos, epochs=1)
    assert capsys.readouterr().err == ""  # silent unless asked


def test_recurrent_bc_lowers_the_stepwise_action_error_on_held_out_episodes():
    from sb3_contrib import RecurrentPPO

    from agents.sb3.imitation import recurrent_bc_train

    venv = _venv()
    train = collect_demonstrations(venv, 60, seed=0)
    heldout = collect_demonstrations(venv, 60, seed=100)
    model = RecurrentPPO("MlpLstmPolicy", venv, seed=0, device="cpu", n_steps=16, batch_size=64,
                         policy_kwargs={"net_arch": [32], "lstm_hidden_size": 16})

    def stepwise_error() -> float:
        # the deployed way: one step at a time, carrying the LSTM state from the episode's start,
        # not the windowed pass the cloning trains with
        M = venv.num_envs
        obs = heldout.obs.reshape(60, M, -1)
        act = heldout.actions.reshape(60, M, -1)
        state, err = None, 0.0
        for k in range(60):
            a, state = model.predict(obs[k], state=state, episode_start=np.full(M, k == 0), deterministic=True)
            err += float(np.mean((np.clip(a, -1, 1) - act[k]) ** 2))
        return err / 60

    before = stepwise_error()
    res = recurrent_bc_train(model.policy, train, venv.num_envs, seq_len=20, burn_in=5, epochs=60, batch_size=8,
                             learning_rate=3e-3, seed=0, log_std=-2.0)
    after = stepwise_error()
    assert res.train_loss[-1] < res.train_loss[0] and res.value_loss[-1] < res.value_loss[0]
    assert after < 0.25 * before, (before, after)
    assert torch.allclose(model.policy.log_std, torch.full_like(model.policy.log_std, -2.0))
    # DAgger with the LSTM state carried through the collection: the learner drives, the expert labels
    from functools import partial

    from agents.sb3.imitation import RecurrentLearner

    learner = RecurrentLearner(model.policy)
    data, log = dagger(model.policy, venv, train, iterations=1, steps=40, expert_probability0=0.0, seed=5,
                       learner=learner, train_fn=partial(recurrent_bc_train, n_slots=venv.num_envs, seq_len=20,
                                                         burn_in=5, batch_size=8))
    assert len(data) == len(train) + 40 * venv.num_envs
    assert 0.0 <= log[0]["new_state_error"] < 4 * before  # the clone's own actions on the states it visited
    ref = collect_demonstrations(venv, 40, seed=5)  # the expert alone visits other states
    assert not np.array_equal(ref.obs, data.obs[len(train):])
    with pytest.raises(ValueError, match="burn_in"):
        recurrent_bc_train(model.policy, train, venv.num_envs, seq_len=20, burn_in=20)
    with pytest.raises(ValueError, match="slots"):
        recurrent_bc_train(model.policy, train, 7, seq_len=20)  # 600 samples
