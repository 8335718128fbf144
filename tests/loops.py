"""The plain reset/predict/step loop that the one rollout loop is checked against, shared by the
rollout tests of every layer (the directory of the root conftest is on sys.path)."""

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS, EncloseCore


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
