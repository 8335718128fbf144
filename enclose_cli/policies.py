"""Policy names to policy objects: the one place that does it (``rigid``, ``expert:<strategy>``, a model file).

The library below takes policies as objects with ``predict()``; only the CLI layer turns a name into
one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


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

        return load_model_policy(spec, trust_pickle=trust_pickle, **kwargs)
    raise ValueError(
        f"policy = {spec!r} is not known; use 'rigid', 'expert:<strategy>' or a trained model"
        " (RUNDIR/model.safetensors or its run directory)"
    )
