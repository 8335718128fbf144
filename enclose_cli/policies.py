"""Policy names to policy objects: the one place that does it (``rigid``, ``expert:<strategy>``, a model file).

The library below takes policies as objects with ``predict()``; only the CLI layer turns a name into
one.
"""

from __future__ import annotations

from typing import Any


def make_policy(spec: str, **kwargs: Any):
    """Resolve a policy name: ``rigid``, ``expert:<strategy>`` (:func:`baselines.expert.make_expert`) or
    a path to a trained model (:func:`agents.evaluate.load_model_policy`)."""
    if spec == "rigid":
        from baselines.policies import rigid_formation_policy

        return rigid_formation_policy()
    if spec.startswith("expert:"):
        from baselines.expert import make_expert

        return make_expert(spec.split(":", 1)[1], **kwargs)
    if spec.endswith(".zip"):
        from agents.evaluate import load_model_policy

        return load_model_policy(spec, **kwargs)
    raise ValueError(
        f"policy = {spec!r} is not known; use 'rigid', 'expert:<strategy>' or a path to a trained model .zip"
    )
