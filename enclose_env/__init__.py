"""enclose-env: multi-robot target enclosing under camera field-of-view limits."""

from enclose_env.util import numerics as _numerics  # noqa: F401  (first: torch's kernel paths, see there)
from enclose_env.config import EnvConfig, RewardWeights
from enclose_env.core import OBS_DIM, OBS_FIELDS, EncloseCore
from enclose_env.target import TargetMotion
from enclose_env.envs.common import register_envs as _register_envs

_register_envs()  # gymnasium.make("Enclose-v0") after `import enclose_env`

__all__ = ["EnvConfig", "RewardWeights", "EncloseCore", "OBS_DIM", "OBS_FIELDS", "TargetMotion", "enclose_v0"]


def __getattr__(name: str):
    # ``import enclose_env; enclose_env.enclose_v0`` works like ``from enclose_env import enclose_v0``
    # without importing the PettingZoo face for users of the core alone
    if name == "enclose_v0":
        import importlib

        return importlib.import_module(".envs.enclose_v0", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
__version__ = "0.1.0"
