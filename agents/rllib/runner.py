"""A batched RLlib env runner on the core (new API stack, extra ``ray``).

RLlib's multi-agent runner (``MultiAgentEnvRunner`` on ``ParallelPettingZooEnv``) steps one env at
a time and, per step, builds a ``MultiAgentEpisode`` entry, runs its connector pipelines and one
module forward over N rows; in Ray 2.60 it holds exactly one env (``num_envs_per_env_runner`` > 1
is refused for multi-agent envs; ray-project/ray#45802, #58681). That per-step Python work, not
the env, is what bounds its sampling speed.

:class:`BatchedEnvRunner` keeps RLlib's ``SingleAgentEnvRunner`` as it is for everything the
algorithm talks to (module building, weight sync, state, metrics) and replaces its sampling loop:

* one :class:`~enclose_env.core.EncloseCore` of B envs x N robots; each step is ONE core call and
  ONE module forward over all B * N robot rows (:class:`CoreSlots`, same-step auto-reset of the
  finished envs, each continuing its own seeded generator);
* the rollout is written into preallocated arrays; only at the end of ``sample()`` is every robot's
  trajectory cut into ``SingleAgentEpisode`` chunks (one per robot and episode segment), which is
  what RLlib's PPO learner pipeline (GAE, value bootstrapping at cuts) consumes.

Each robot slot is its own single-agent episode of the shared module: parameter sharing, the same
data RLlib's multi-agent path gives a module shared by all agents (per-agent GAE, one loss over
every agent's steps). RLlib counts time steps per robot slot here (as SB3 and ``enclose train``
do); one env step of the team is N of them. With ``global_state=True`` each row is the robot's
own observation followed by the env's ``state()``, for the centralised critic of MAPPO.

The connector pipelines are bypassed: the module reads the core's float32 rows directly and the
env clips actions to [-1, 1] itself, which is what RLlib's default pipelines do for this Box space.
Exploration noise comes from the runner's own ``torch.Generator`` (seeded from the run's seed and
the runner's index), never the global one.
"""

from __future__ import annotations

import time
import uuid
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.metrics import WEIGHTS_SEQ_NO

from enclose_env.config import EnvConfig
from enclose_env.core import OBS_CLIP, EncloseCore
from enclose_env.rollout import reset_finished

from agents.seeds import RUNNER_SEED_STRIDE

#: the env runner metric: wall seconds inside sample() (summed over calls and runners per iteration)
SAMPLE_WALL_S = "enclose_sample_wall_s"


def slot_observation_space(cfg: EnvConfig, global_state: bool) -> spaces.Box:
    """One robot row's space: its observation (and, with ``global_state``, the env's state after it)."""
    d = EncloseCore(cfg, 1).obs_dim
    width = d * (1 + cfg.n_robots) if global_state else d
    return spaces.Box(-OBS_CLIP, OBS_CLIP, (width,), np.float32)


class CoreSlots:
    """B envs x N robots of one core as B * N robot rows (row = b * N + i), same-step auto-reset."""

    def __init__(self, cfg: EnvConfig, n_envs: int, global_state: bool = False):
        if isinstance(n_envs, bool) or int(n_envs) < 1:
            raise ValueError(f"n_envs = {n_envs!r} must be an integer in [1, inf)")
        self.core = EncloseCore(cfg, int(n_envs))
        self.B, self.N, self.D = self.core.B, self.core.N, self.core.obs_dim
        self.global_state = bool(global_state)
        self.num_envs = self.B * self.N
        self.single_observation_space = slot_observation_space(cfg, global_state)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = self.single_observation_space
        self.action_space = self.single_action_space
        self.unwrapped = self

    def rows(self, obs: np.ndarray) -> np.ndarray:
        """(B, N, D) observations -> (B * N, width) rows."""
        flat = obs.reshape(self.num_envs, self.D)
        if not self.global_state:
            return flat
        state = np.broadcast_to(obs.reshape(self.B, 1, self.N * self.D), (self.B, self.N, self.N * self.D))
        return np.concatenate([flat, state.reshape(self.num_envs, self.N * self.D)], axis=1)

    def reset(self, seed: int) -> np.ndarray:
        obs, _ = self.core.reset(seeds=int(seed))  # env b gets seed + b
        return self.rows(obs)

    def step(self, actions: np.ndarray):
        """-> (next rows (reset rows for finished envs), final rows, rewards, terminated, truncated),
        the last three per row."""
        obs, rew, term, trunc, _ = self.core.step(actions.reshape(self.B, self.N, 2).astype(np.float64))
        final = self.rows(obs)
        done = term | trunc
        nxt = final
        if done.any():
            nxt = self.rows(reset_finished(self.core, done, obs)[0])
        return nxt, final, rew.reshape(-1), np.repeat(term, self.N), np.repeat(trunc, self.N)

    def close(self) -> None:
        pass


class BatchedEnvRunner(SingleAgentEnvRunner):
    """``SingleAgentEnvRunner`` whose env is :class:`CoreSlots` and whose sampling is one core call
    and one module forward per step (see the module docstring). ``config.env_config``: ``env`` (a
    dict of EnvConfig fields), ``n_envs`` (B), ``global_state`` (bool), ``seed`` (int)."""

    def make_env(self) -> None:
        ec = dict(self.config.env_config or {})
        self.env = CoreSlots(EnvConfig.from_dict(dict(ec.get("env") or {})), int(ec.get("n_envs", 8)), bool(ec.get("global_state", False)))
        self.num_envs = self.env.num_envs
        index = int(self.worker_index or 0)
        self._env_seed = int(ec.get("seed", 0)) + index * RUNNER_SEED_STRIDE
        self._gen = torch.Generator().manual_seed(int(ec.get("seed", 0)) * 1000 + index)
        self._needs_initial_reset = True
        self._obs: np.ndarray | None = None
        self._ids: list[str] = []
        self._t0 = np.zeros(self.num_envs, dtype=np.int64)

    def _reset_slots(self) -> None:
        self._obs = self.env.reset(self._env_seed)
        self._ids = [uuid.uuid4().hex for _ in range(self.num_envs)]
        self._t0[:] = 0
        self._partial: dict[str, tuple[int, float]] = {}  # open episodes: (length, return) so far
        self._needs_initial_reset = False

    def _sample(
        self,
        *,
        num_timesteps: int | None = None,
        num_episodes: int | None = None,
        explore: bool,
        random_actions: bool = False,
        force_reset: bool = False,
    ) -> list[SingleAgentEpisode]:
        if num_timesteps is None:
            raise NotImplementedError("the batched runner samples time steps (batch_mode='truncate_episodes')")
        t_start = time.perf_counter()
        if force_reset or self._needs_initial_reset:
            self._reset_slots()
        S = self.num_envs
        T = max(1, -(-int(num_timesteps) // S))
        width = self.env.single_observation_space.shape[0]
        obs = np.empty((T, S, width), np.float32)
        final = np.empty((T, S, width), np.float32)
        act = np.empty((T, S, 2), np.float32)
        logp = np.zeros((T, S), np.float32)
        dist_in = np.empty((T, S, 4), np.float32)
        rew = np.empty((T, S), np.float32)
        term = np.empty((T, S), bool)
        trunc = np.empty((T, S), bool)
        cur = self._obs
        module = self.module
        for t in range(T):
            obs[t] = cur
            with torch.no_grad():
                x = {Columns.OBS: torch.from_numpy(cur)}
                out = module.forward_exploration(x) if explore else module.forward_inference(x)
                logits = out[Columns.ACTION_DIST_INPUTS]
                mean, log_std = logits.chunk(2, dim=-1)
                if random_actions:
                    a = torch.rand(mean.shape, generator=self._gen) * 2.0 - 1.0
                elif explore:
                    a = mean + log_std.exp() * torch.randn(mean.shape, generator=self._gen)
                    # the same density RLlib's TorchDiagGaussian gives (sum over action entries)
                    logp[t] = (-0.5 * ((a - mean) / log_std.exp()) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1).numpy()
                else:
                    a = mean
            act[t] = a.numpy()
            dist_in[t] = logits.numpy()
            cur, final[t], rew[t], term[t], trunc[t] = self.env.step(np.clip(act[t], -1.0, 1.0))
        self._obs = cur
        episodes, done_eps = self._episodes(obs, final, act, logp, dist_in, rew, term, trunc, cur)
        ts = T * S
        self._done_episodes_for_metrics.extend(done_eps)
        self._log_env_steps(metric=self._metrics_num_env_steps_sampled, num_steps=ts)
        self._increase_sampled_metrics(ts, len(done_eps))
        self.metrics.log_value(SAMPLE_WALL_S, time.perf_counter() - t_start, reduce="sum")
        return episodes

    def _episodes(self, obs, final, act, logp, dist_in, rew, term, trunc, cur):
        """Cut every row's trajectory into SingleAgentEpisode chunks (a finished episode ends at its
        final observation; the open one ends at the current observation and is continued, with the
        same id, by the next ``sample()``)."""
        T, S = rew.shape
        done = term | trunc
        seq = np.full(T, self._weights_seq_no)
        out, finished = [], []
        obs_space, act_space = self.env.single_observation_space, self.env.single_action_space

        def chunk(s, a, b, last_obs, is_term, is_trunc):
            n = b - a
            return SingleAgentEpisode(
                self._ids[s],
                observations=np.concatenate([obs[a:b, s], last_obs[None]], axis=0),
                infos=[{} for _ in range(n + 1)],
                actions=act[a:b, s],
                rewards=rew[a:b, s],
                extra_model_outputs={
                    Columns.ACTION_LOGP: logp[a:b, s],
                    Columns.ACTION_DIST_INPUTS: dist_in[a:b, s],
                    WEIGHTS_SEQ_NO: seq[:n],
                },
                terminated=bool(is_term),
                truncated=bool(is_trunc),
                t_started=int(self._t0[s]),
                len_lookback_buffer=0,
                observation_space=obs_space,
                action_space=act_space,
            )

        for s in range(S):
            a = 0
            for k in np.flatnonzero(done[:, s]).tolist():
                ep = chunk(s, a, k + 1, final[k, s], term[k, s], trunc[k, s])
                n0, r0 = self._partial.pop(ep.id_, (0, 0.0))  # the whole episode's length and return
                finished.append((n0 + len(ep), r0 + float(rew[a : k + 1, s].sum())))
                out.append(ep)
                self._ids[s], self._t0[s], a = uuid.uuid4().hex, 0, k + 1
            if a < T:
                ep = chunk(s, a, T, cur[s], False, False)
                n0, r0 = self._partial.get(ep.id_, (0, 0.0))
                self._partial[ep.id_] = (n0 + T - a, r0 + float(rew[a:T, s].sum()))
                self._t0[s] += T - a
                out.append(ep)
        return out, finished

    def get_metrics(self) -> dict[str, Any]:
        for length, ret in self._done_episodes_for_metrics:  # (length, return) of finished episodes
            self._log_episode_metrics(length, ret, 0.0)
        self._done_episodes_for_metrics.clear()
        return self.metrics.reduce()
