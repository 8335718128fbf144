"""Behaviour cloning and DAgger on SB3 policies, in plain torch (the ``imitation`` package cannot be
installed beside our SB3 / gymnasium versions).

* :func:`collect_demonstrations` rolls a :class:`~enclose_env.envs.vec_env.EncloseVecEnv` that carries an
  expert and records (observation, expert action) on the states visited. With a learner and
  ``expert_probability < 1`` it is DAgger's mixture policy: each env follows the expert with probability ``expert_probability``
  for the whole chunk and the learner otherwise, and the expert labels every visited state.
* :func:`bc_train` fits the policy's deterministic action (PPO: the Gaussian mean; SAC: the
  tanh-squashed actor mean) to the expert's by mean squared error, and optionally the PPO value head
  to discounted Monte-Carlo returns so RL fine-tuning starts from a critic that matches the cloned actor
  (otherwise the first advantage estimates are noise and undo the cloning).
* :func:`dagger` alternates collection with the learner in the loop and retraining on the aggregate.

Everything is seeded: a ``torch.Generator`` for minibatches, ``np.random.default_rng`` for the mixture.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from enclose_env.util.progress import progress_bar

from enclose_env.envs.vec_env import EncloseVecEnv


@dataclass
class Demonstrations:
    """Expert-labelled states: obs (M, OBS_DIM) float32, actions (M, 2) float32, and for value
    pre-training the discounted returns (M,) (NaN where the return is cut short by the chunk end)."""

    obs: np.ndarray
    actions: np.ndarray
    returns: np.ndarray

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def concat(self, other: Demonstrations) -> Demonstrations:
        return Demonstrations(
            np.concatenate([self.obs, other.obs]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.returns, other.returns]),
        )


def collect_demonstrations(
    venv: EncloseVecEnv,
    n_steps: int,
    learner: BasePolicy | None = None,
    expert_probability: float = 1.0,
    rng: np.random.Generator | None = None,
    gamma: float = 0.99,
    seed: int | None = None,
    progress: bool = False,
    desc: str = "demonstrations",
) -> Demonstrations:
    """Roll ``venv`` for ``n_steps`` vector steps and label every visited state with its expert.

    ``venv`` must carry an expert (``EncloseVecEnv(..., expert=...)``). ``expert_probability`` in [0, 1] is the
    probability that an env is driven by the expert (1: plain BC); otherwise the learner's
    deterministic action drives it. ``seed`` (optional) reseeds the venv before its reset.
    ``progress``: progress over the vector steps, named ``desc``. Returns n_steps * B * N samples.
    """
    if venv.expert is None:
        raise ValueError("venv has no expert: build EncloseVecEnv(..., expert=make_expert('<strategy>'))")
    if not 0.0 <= expert_probability <= 1.0:
        raise ValueError(f"expert_probability = {expert_probability!r} is outside the allowed range [0, 1]")
    if n_steps < 1:
        raise ValueError(f"n_steps = {n_steps!r} is outside the allowed range [1, inf)")
    if expert_probability < 1.0 and learner is None:
        raise ValueError("expert_probability < 1 (DAgger) needs a learner policy")
    rng = rng if rng is not None else np.random.default_rng(0)
    # the bar starts before the reset: the expert plans every world there, which takes a while
    bar = progress_bar(n_steps, desc, "step", enabled=progress)
    if seed is not None:
        venv.seed(seed)
    obs = venv.reset()
    M, N = venv.num_envs, venv.n_robots
    # a learner with memory (RecurrentLearner) is told where episodes start
    starts_hook = getattr(learner, "set_episode_starts", None)
    if starts_hook is not None:
        starts_hook(np.ones(M, dtype=bool))
    obs_buf = np.empty((n_steps, M, obs.shape[1]), dtype=np.float32)  # (T, M, OBS_DIM)
    act_buf = np.empty((n_steps, M, 2), dtype=np.float32)  # (T, M, 2)
    rew_buf = np.empty((n_steps, M), dtype=np.float64)
    done_buf = np.empty((n_steps, M), dtype=bool)
    use_expert = np.repeat(rng.random(venv.n_envs) < expert_probability, N)  # (M,) one choice per world
    for k in range(n_steps):
        expert_act = venv.expert_actions
        obs_buf[k], act_buf[k] = obs, expert_act
        if use_expert.all():
            act = expert_act
        else:
            learner_act, _ = learner.predict(obs, deterministic=True)
            act = np.where(use_expert[:, None], expert_act, learner_act)
        obs, rew, dones, _ = venv.step(act)
        if starts_hook is not None:
            starts_hook(np.asarray(dones, dtype=bool))
        rew_buf[k], done_buf[k] = rew, dones
        bar.update(1)
    bar.close()
    # Discounted returns, backwards. Exact where the episode ends inside the chunk; elsewhere the
    # unseen tail is cut, so keep only samples whose tail weighs < 1% (gamma^h <= 0.01).
    ret = np.empty((n_steps, M))
    exact = np.empty((n_steps, M), dtype=bool)
    running = np.zeros(M)
    ends_ahead = np.zeros(M, dtype=bool)
    for k in range(n_steps - 1, -1, -1):
        running = np.where(done_buf[k], rew_buf[k], rew_buf[k] + gamma * running)
        ends_ahead = ends_ahead | done_buf[k]
        ret[k], exact[k] = running, ends_ahead
    h = int(np.ceil(np.log(0.01) / np.log(gamma))) if 0 < gamma < 1 else n_steps
    keep = exact | (np.arange(n_steps) < n_steps - h)[:, None]
    ret[~keep] = np.nan
    return Demonstrations(obs_buf.reshape(-1, obs.shape[1]), act_buf.reshape(-1, 2), ret.reshape(-1))


def policy_actions(policy: BasePolicy, obs: torch.Tensor) -> torch.Tensor:
    """The policy's deterministic action, differentiable (PPO: Gaussian mean; SAC: tanh(mean))."""
    return policy._predict(obs, deterministic=True)


@dataclass
class BCResult:
    """Losses of a :func:`bc_train` run (per epoch) and the held-out action error."""

    train_loss: list[float] = field(default_factory=list)
    value_loss: list[float] = field(default_factory=list)
    n_samples: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"train_loss": self.train_loss, "value_loss": self.value_loss, "n_samples": self.n_samples}


def action_error(policy: BasePolicy, demos: Demonstrations, batch_size: int = 8192) -> float:
    """Mean squared error between the policy's deterministic actions (clipped to [-1, 1], as executed)
    and the expert's, over ``demos``."""
    policy.set_training_mode(False)
    err, n = 0.0, 0
    with torch.no_grad():
        for s in range(0, len(demos), batch_size):
            o = torch.as_tensor(demos.obs[s : s + batch_size], device=policy.device)
            a = torch.clamp(policy_actions(policy, o), -1.0, 1.0).cpu().numpy()
            err += float(np.sum((a - demos.actions[s : s + batch_size]) ** 2))
            n += a.shape[0]
    return err / max(n, 1)


def bc_train(
    policy: BasePolicy,
    demos: Demonstrations,
    epochs: int = 10,
    batch_size: int = 512,
    learning_rate: float = 1e-3,
    seed: int = 0,
    log_std: float | None = None,
    value_pretrain: bool = True,
    value_weight: float = 0.5,
    progress: bool = False,
    desc: str = "behaviour cloning",
) -> BCResult:
    """Behaviour cloning of ``demos`` into ``policy`` (an SB3 ``ActorCriticPolicy`` or SAC policy).

    The loss is the MSE between the policy's deterministic action and the expert's (actions in
    [-1, 1]); for PPO, ``log_std`` (if given) fixes the Gaussian's log standard deviation afterwards
    (low: the fine-tuning starts near the cloned behaviour) and ``value_pretrain`` fits the value head
    to the Monte-Carlo returns of the demonstrations (samples whose return is known).
    ``progress``: progress over the minibatches of all epochs (a large aggregate takes seconds per
    epoch), with the epoch and its last loss, named ``desc``.
    """
    if epochs < 1:
        raise ValueError(f"epochs = {epochs!r} is outside the allowed range [1, inf)")
    if batch_size < 1:
        raise ValueError(f"batch_size = {batch_size!r} is outside the allowed range [1, inf)")
    if not learning_rate > 0:
        raise ValueError(f"learning_rate = {learning_rate!r} is outside the allowed range (0, inf)")
    device = policy.device
    is_ac = isinstance(policy, ActorCriticPolicy)
    obs = torch.as_tensor(demos.obs, device=device)
    act = torch.as_tensor(demos.actions, device=device)
    ret = torch.as_tensor(demos.returns, dtype=torch.float32, device=device)
    has_ret = ~torch.isnan(ret)
    do_value = bool(is_ac and value_pretrain and has_ret.any())
    if is_ac:
        params = [p for n, p in policy.named_parameters() if n != "log_std"]
    else:  # SAC: the actor only (the critics learn from the replay buffer)
        params = list(policy.actor.parameters())
    opt = torch.optim.Adam(params, lr=learning_rate)
    gen = torch.Generator().manual_seed(int(seed))
    result = BCResult(n_samples=len(demos))
    policy.set_training_mode(True)
    M = obs.shape[0]
    n_batches = -(-M // batch_size)
    bar = progress_bar(epochs * n_batches, desc, "batch", enabled=progress)
    for epoch in range(epochs):
        perm = torch.randperm(M, generator=gen).to(device)
        tot, tot_v, nb = 0.0, 0.0, 0
        for s in range(0, M, batch_size):
            idx = perm[s : s + batch_size]
            o = obs[idx]
            loss = torch.mean((policy_actions(policy, o) - act[idx]) ** 2)
            vloss = torch.zeros((), device=device)
            if do_value:
                m = has_ret[idx]
                if m.any():
                    v = policy.predict_values(o[m]).squeeze(-1)
                    vloss = torch.mean((v - ret[idx][m]) ** 2)
            opt.zero_grad()
            (loss + value_weight * vloss).backward()
            opt.step()
            tot += loss.item()
            tot_v += vloss.item()
            nb += 1
            bar.update(1)
        result.train_loss.append(tot / nb)
        result.value_loss.append(tot_v / nb)
        bar.set_postfix(epoch=f"{epoch + 1}/{epochs}", loss=f"{tot / nb:.3g}", refresh=False)
    bar.close()
    policy.set_training_mode(False)
    if is_ac and log_std is not None and hasattr(policy, "log_std"):
        with torch.no_grad():
            policy.log_std.fill_(float(log_std))
    return result


def dagger(
    policy: BasePolicy,
    venv: EncloseVecEnv,
    initial: Demonstrations,
    iterations: int = 3,
    steps: int = 200,
    expert_probability0: float = 0.5,
    decay: float = 0.5,
    seed: int = 0,
    progress: bool = False,
    learner: Any | None = None,
    train_fn: Any | None = None,
    **bc_kwargs: Any,
) -> tuple[Demonstrations, list[dict[str, Any]]]:
    """DAgger (Ross et al. 2011): iteration j collects ``steps`` vector steps with the mixture policy
    (expert_probability_j = expert_probability0 * decay^j), labels them with the expert, aggregates and retrains with
    :func:`bc_train`. Returns the aggregate data set and a log per iteration. ``progress``: a progress
    bar over the iterations, with the collection and retraining bars of each inside it.
    ``learner`` (default ``policy``) drives the envs in the mixture and ``train_fn`` (default
    :func:`bc_train`, same arguments) retrains: a recurrent policy passes a
    :class:`RecurrentLearner` and :func:`recurrent_bc_train` (its new-state error is then that of
    the collection itself)."""
    if iterations < 0:
        raise ValueError(f"iterations = {iterations!r} is outside the allowed range [0, inf)")
    rng = np.random.default_rng(seed)
    data = initial
    log = []
    bar = progress_bar(iterations, "DAgger", "iter", enabled=progress, leave=True)
    for j in range(iterations):
        expert_probability = float(expert_probability0 * decay**j)
        new = collect_demonstrations(
            venv,
            steps,
            learner=learner if learner is not None else policy,
            expert_probability=expert_probability,
            rng=rng,
            seed=seed + 1000 * (j + 1),
            progress=progress,
            desc=f"DAgger {j + 1}/{iterations} collect",
        )
        if learner is None:
            err_before = action_error(policy, new)
        else:
            err_before = learner.last_error(new)
        data = data.concat(new)
        res = (train_fn or bc_train)(
            policy, data, seed=seed + j + 1, progress=progress, desc=f"DAgger {j + 1}/{iterations} retrain", **bc_kwargs
        )
        bar.set_postfix(samples=len(data), loss=f"{res.train_loss[-1]:.3g}", refresh=False)
        bar.update(1)
        log.append(
            {
                "iteration": j,
                "expert_probability": expert_probability,
                "samples": len(data),
                "new_state_error": err_before,
                "final_loss": res.train_loss[-1],
            }
        )
    bar.close()
    return data, log


class RecurrentLearner:
    """A recurrent SB3 policy (RecurrentPPO's) as DAgger's learner: it keeps the LSTM state between
    calls and clears it where :func:`collect_demonstrations` says an episode starts, and it records
    the actions it took so the collection's own action error is known (the windowed cloning cannot
    score single states)."""

    def __init__(self, policy: Any):
        self.policy = policy
        self.state: Any = None
        self.starts: np.ndarray | None = None
        self.taken: list[np.ndarray] = []

    def set_episode_starts(self, starts: np.ndarray) -> None:
        self.starts = starts if self.starts is None else (self.starts | starts)

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        starts = self.starts if self.starts is not None else np.ones(obs.shape[0], dtype=bool)
        act, self.state = self.policy.predict(obs, state=self.state, episode_start=starts, deterministic=True)
        self.starts = np.zeros(obs.shape[0], dtype=bool)
        act = np.clip(np.asarray(act, dtype=np.float32), -1.0, 1.0)
        self.taken.append(act)
        return act, None

    def last_error(self, demos: Demonstrations) -> float:
        """Mean squared error of the actions taken in the last collection against its labels, over the
        envs the learner drove (NaN if the expert drove them all)."""
        taken, self.taken = self.taken, []
        if not taken or sum(t.shape[0] for t in taken) != len(demos):
            return float("nan")
        return float(np.mean(np.sum((np.concatenate(taken) - demos.actions) ** 2, axis=1)))


def recurrent_bc_train(
    policy: Any,
    demos: Demonstrations,
    n_slots: int,
    seq_len: int = 64,
    burn_in: int = 16,
    epochs: int = 10,
    batch_size: int = 64,
    learning_rate: float = 1e-3,
    seed: int = 0,
    log_std: float | None = None,
    value_pretrain: bool = True,
    value_weight: float = 0.5,
    progress: bool = False,
    desc: str = "behaviour cloning (LSTM)",
) -> BCResult:
    """Behaviour cloning into an ``sb3_contrib`` recurrent actor-critic policy (RecurrentPPO).

    ``demos`` as :func:`collect_demonstrations` returns them (time-major: sample k * n_slots + m is
    slot m at step k, one uninterrupted stretch per slot). Each slot's stretch is cut into windows of
    ``seq_len`` steps; the LSTMs run over a window from a zero state and the loss (MSE of the Gaussian
    mean against the expert action; value head against the Monte-Carlo returns, where known) counts
    the steps after the first ``burn_in``, so the memory the policy learns to use is built in the
    window, as it is in an episode. ``batch_size`` counts windows."""
    if not 0 <= burn_in < seq_len:
        raise ValueError(f"burn_in = {burn_in!r} is outside the allowed range [0, seq_len = {seq_len})")
    if epochs < 1 or batch_size < 1:
        raise ValueError(f"epochs = {epochs!r}, batch_size = {batch_size!r}: both must be >= 1")
    M = int(n_slots)
    T = len(demos) // M
    if T * M != len(demos) or T < seq_len:
        raise ValueError(f"{len(demos)} samples are not {M} slots x at least seq_len = {seq_len} steps")
    W = T // seq_len  # windows per slot

    def windows(x: np.ndarray) -> torch.Tensor:  # (T * M, ...) -> (M * W, seq_len, ...)
        x = x.reshape(T, M, *x.shape[1:])[: W * seq_len]
        x = x.reshape(W, seq_len, M, *x.shape[2:]).swapaxes(1, 2)  # (W, M, L, ...)
        return torch.as_tensor(np.ascontiguousarray(x.reshape(W * M, seq_len, *x.shape[3:])))

    obs, act = windows(demos.obs), windows(demos.actions)
    ret = windows(demos.returns.astype(np.float32))
    n_seq = obs.shape[0]
    lstm_a = policy.lstm_actor
    lstm_c = getattr(policy, "lstm_critic", None)
    params = [p for n, p in policy.named_parameters() if n != "log_std"]
    opt = torch.optim.Adam(params, lr=learning_rate)
    gen = torch.Generator().manual_seed(int(seed))
    result = BCResult(n_samples=len(demos))
    policy.set_training_mode(True)

    def run(lstm, feats: torch.Tensor) -> torch.Tensor:  # (S, L, D) -> (S * L, H), zero initial state
        S = feats.shape[0]
        zeros = torch.zeros(lstm.num_layers, S, lstm.hidden_size)
        out, _ = lstm(feats.swapaxes(0, 1), (zeros, zeros.clone()))
        return out.swapaxes(0, 1).reshape(S * seq_len, -1)

    bar = progress_bar(epochs, desc, "epoch", enabled=progress)
    for _ in range(epochs):
        perm = torch.randperm(n_seq, generator=gen)
        tot, tot_v, nb = 0.0, 0.0, 0
        for s in range(0, n_seq, batch_size):
            idx = perm[s : s + batch_size]
            o = obs[idx]
            S = o.shape[0]
            feats = policy.extract_features(o.reshape(S * seq_len, -1), policy.pi_features_extractor)
            feats = feats.reshape(S, seq_len, -1)
            keep = torch.zeros(S, seq_len, dtype=torch.bool)
            keep[:, burn_in:] = True
            keep = keep.reshape(-1)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(run(lstm_a, feats)))
            loss = torch.mean((mean[keep] - act[idx].reshape(S * seq_len, -1)[keep]) ** 2)
            vloss = torch.zeros(())
            r = ret[idx].reshape(-1)
            m = keep & ~torch.isnan(r)
            if value_pretrain and m.any():
                if getattr(policy, "shared_lstm", False):
                    lat = run(lstm_a, feats).detach()  # as sb3_contrib does: the critic does not train the LSTM
                elif lstm_c is not None:
                    lat = run(lstm_c, feats)
                else:
                    lat = policy.critic(feats.reshape(S * seq_len, -1))
                v = policy.value_net(policy.mlp_extractor.forward_critic(lat)).squeeze(-1)
                vloss = torch.mean((v[m] - r[m]) ** 2)
            opt.zero_grad()
            (loss + value_weight * vloss).backward()
            opt.step()
            tot, tot_v, nb = tot + loss.item(), tot_v + vloss.item(), nb + 1
        result.train_loss.append(tot / nb)
        result.value_loss.append(tot_v / nb)
        bar.update(1)
    bar.close()
    policy.set_training_mode(False)
    if log_std is not None and hasattr(policy, "log_std"):
        with torch.no_grad():
            policy.log_std.fill_(float(log_std))
    return result
