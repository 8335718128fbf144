"""Policy names to policy objects: the one place that does it (``rigid``, ``expert:<strategy>``, a model file).

The library below takes policies as objects with ``predict()``; only the CLI layer turns a name into
one.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

from .errors import CliError


def make_policy(spec: str, trust_pickle: bool = False, **kwargs: Any):
    """Resolve a policy name: ``rigid``, ``expert:<strategy>`` (:func:`baselines.expert.make_expert`) or
    a path to a trained model (:func:`agents.evaluate.load_model_policy`: a ``.safetensors`` file or
    run directory; an SB3 ``.zip`` only with ``trust_pickle``)."""
    if spec == "rigid":
        from baselines.policies import rigid_formation_policy

        return rigid_formation_policy()
    if spec.startswith("expert:"):
        from baselines.expert import make_expert

        return make_expert(spec.split(":", 1)[1], **kwargs)
    if spec.endswith((".safetensors", ".zip")) or Path(spec).is_dir():
        from agents.evaluate import load_model_policy

        from agents.model_format import UnsafeModelError

        try:
            return load_model_policy(spec, trust_pickle=trust_pickle, **kwargs)
        except (OSError, MemoryError, UnsafeModelError):  # said as they are by the error boundary
            raise
        except (ValueError, zipfile.BadZipFile, KeyError, EOFError, pickle.UnpicklingError, AttributeError,
                RuntimeError) as exc:
            # what a truncated, foreign or damaged file raises inside the loaders
            raise CliError("the model file is damaged or not a model", spec, f"{type(exc).__name__}: {exc}",
                           "give a model written by `enclose train`") from exc
    raise ValueError(
        f"policy = {spec!r} is not known; use 'rigid', 'expert:<strategy>' or a trained model"
        " (RUNDIR/model.safetensors or its run directory)"
    )
