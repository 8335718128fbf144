"""The environment under PettingZoo's versioned-module convention::

    from enclose_env.envs import enclose_v0

    env = enclose_v0.parallel_env(n_robots=5)   # pettingzoo.ParallelEnv, one agent per robot
    aec = enclose_v0.env(n_robots=5)            # the AEC version (pettingzoo.utils.parallel_to_aec)
    venv = enclose_v0.vec_env(n_envs=16)        # SB3 VecEnv, B envs x N robots as parameter-sharing slots

The Gymnasium id of the same MDP (one centralised controller) is ``"Enclose-v0"``. The version
suffix changes whenever the observation, action, reward or dynamics change in a way that makes
results incomparable. Every keyword is an :class:`enclose_env.config.EnvConfig` field (or
``config=``), plus each face's own options (``expert=``, ``render_mode=``, ``n_envs=``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from enclose_env.envs.parallel_env import EncloseParallelEnv
from enclose_env.envs.parallel_env import env as _aec_env

if TYPE_CHECKING:
    from enclose_env.envs.vec_env import EncloseVecEnv

#: the Gymnasium id of the single-controller version of this env
GYM_ID = "Enclose-v0"


def parallel_env(**kwargs: Any) -> EncloseParallelEnv:
    """The PettingZoo ``ParallelEnv`` (agents ``robot_0 .. robot_{N-1}``, the paper's robots 1..N)."""
    return EncloseParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC env: :func:`parallel_env` through ``pettingzoo.utils.parallel_to_aec``."""
    return _aec_env(**kwargs)


def vec_env(n_envs: int = 1, **kwargs: Any) -> EncloseVecEnv:
    """The Stable-Baselines3 ``VecEnv`` with parameter sharing: ``n_envs`` worlds x N robots, one slot
    per robot (row = b * N + i)."""
    # imported here, not at module top, only so that the PettingZoo faces do not pay for importing
    # stable-baselines3 and torch; enclose_env.envs.vec_env is in this same layer
    from enclose_env.envs.vec_env import EncloseVecEnv

    return EncloseVecEnv(n_envs=n_envs, **kwargs)


__all__ = ["GYM_ID", "env", "parallel_env", "vec_env"]
