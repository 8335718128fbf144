"""``enclose onnx-check``: an exported ONNX policy against a saved episode of the torch policy.

Episode files (:mod:`enclose_env.io.episode`) store every step's executed action but not the
observations, so the observations are reconstructed: a B = 1 core is rebuilt from the file's
``config`` and reset with its ``seed`` (the robots placed on the file's first poses where they
differ, e.g. a start on a plan), and driven by the *recorded* actions. At each step the ONNX policy
(:class:`agents.deploy.onnx_policy.OnnxPolicy`, numpy and onnxruntime) acts on the reconstructed
observation and its action is compared with the recorded one; the replayed robot poses are compared
with the recorded poses, which shows the reconstruction itself is faithful. Neither torch nor
Stable-Baselines3 is imported.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore, obs_fields
from enclose_env.io.episode import load_episode

from agents.deploy.onnx_policy import OnnxPolicy

#: the default tolerance on actions (float32 networks evaluated by two runtimes)
ACTION_ATOL = 1e-5
#: the tolerance on the replayed poses (m, rad): the same float64 arithmetic gives the same poses
POSE_ATOL = 1e-9


@dataclass(frozen=True)
class ReplayReport:
    """What :func:`replay_check` found: ``ok`` when every action is within ``atol`` and the replay
    followed the recorded poses."""

    policy: str
    episode: str
    n_steps: int
    n_robots: int
    n_actions: int
    max_action_diff: float
    mismatched: int
    first_mismatch_step: int | None
    worst_step: int
    worst_robot: int
    max_pose_diff: float
    atol: float
    recorded_policy: str | None

    @property
    def replay_faithful(self) -> bool:
        return self.max_pose_diff <= POSE_ATOL

    @property
    def ok(self) -> bool:
        return self.mismatched == 0 and self.replay_faithful

    def as_dict(self) -> dict:
        return {**asdict(self), "replay_faithful": self.replay_faithful, "ok": self.ok}


def replay_check(policy: str | os.PathLike | OnnxPolicy, episode: str | os.PathLike, atol: float = ACTION_ATOL) -> ReplayReport:
    """Replay ``episode`` (an episode file) and compare the ONNX ``policy``'s actions with the recorded
    ones (see the module docstring). Bad input is a one-line ValueError naming the parameter."""
    if not (isinstance(atol, (int, float)) and not isinstance(atol, bool) and 0 <= atol < 1):
        raise ValueError(f"atol = {atol!r} is outside the allowed range [0, 1)")
    ep = load_episode(episode)
    meta = ep.meta
    if meta.get("target_policy"):
        raise ValueError(f"episode = {str(episode)!r} was run with a learned target policy "
                         f"({meta['target_policy']!r}); its target cannot be replayed without it")
    seed = meta.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ValueError(f"episode = {str(episode)!r} records seed = {seed!r}; a replay needs the integer seed of the run")
    cfg = EnvConfig.from_dict(meta["config"])
    pol = policy if isinstance(policy, OnnxPolicy) else OnnxPolicy(policy)
    pol.check_fields(obs_fields(cfg))
    actions, poses = ep["action"], ep["robot_pose"]
    T, N = actions.shape[0], actions.shape[1]
    core = EncloseCore(cfg, batch_size=1)
    if core.N != N:
        raise ValueError(f"episode = {str(episode)!r}: its config has {core.N} robots but its arrays {N}")
    obs, _ = core.reset(seeds=[seed])
    if not np.allclose(core.robots[0], poses[0], rtol=0.0, atol=POSE_ATOL):  # a start on a plan
        obs, _ = core.set_poses(poses[0][None])
    pose_diff = float(np.max(np.abs(core.robots[0] - poses[0])))
    diffs = np.zeros((T, N))
    for k in range(T):
        a = pol.act(obs[0])
        diffs[k] = np.max(np.abs(a.astype(np.float64) - actions[k]), axis=1)
        obs, _, term, trunc, _ = core.step(actions[k][None])
        pose_diff = max(pose_diff, float(np.max(np.abs(core.robots[0] - poses[k + 1]))))
        if (term[0] or trunc[0]) and k + 1 < T:
            raise ValueError(f"episode = {str(episode)!r}: the replay ended at step {k + 1} of {T}; the file does not "
                             "match its config")
    bad = diffs > atol
    worst = np.unravel_index(int(np.argmax(diffs)), diffs.shape) if T else (0, 0)
    return ReplayReport(
        policy=pol.path, episode=str(episode), n_steps=int(T), n_robots=int(N), n_actions=int(T * N),
        max_action_diff=float(diffs.max()) if T else 0.0, mismatched=int(bad.sum()),
        first_mismatch_step=int(np.argmax(bad.any(axis=1))) if bad.any() else None,
        worst_step=int(worst[0]), worst_robot=int(worst[1]), max_pose_diff=pose_diff, atol=float(atol),
        recorded_policy=meta.get("policy"),
    )
