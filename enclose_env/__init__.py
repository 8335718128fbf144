"""enclose-env: multi-robot target enclosing under camera field-of-view limits."""

from .config import EnvConfig, RewardWeights
from .core import OBS_DIM, OBS_FIELDS, EncloseCore
from .target import TargetMotion
from . import gym_env as _gym_env  # noqa: F401  (registers Enclose-v0)

__all__ = ["EnvConfig", "RewardWeights", "EncloseCore", "OBS_DIM", "OBS_FIELDS", "TargetMotion"]
__version__ = "0.1.0"
