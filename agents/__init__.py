"""Learned agents: the SB3 parameter-sharing VecEnv, training with warm start (BC / DAgger) and the
evaluation of any ``predict()`` policy against the paper's planned references."""

from .vec_env import EncloseVecEnv

__all__ = ["EncloseVecEnv"]
