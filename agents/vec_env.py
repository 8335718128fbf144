"""The parameter-sharing SB3 ``VecEnv``: a face of the simulation, defined in
:mod:`enclose_env.vec_env` (it needs nothing above the simulation layer) and re-exported here, where
the training code has always found it."""

from enclose_env.vec_env import EncloseVecEnv

__all__ = ["EncloseVecEnv"]
