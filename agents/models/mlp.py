"""Writing the ``mlp`` architecture of the model format (:class:`agents.models.format.MlpActor`: a
plain feed-forward actor whose first ``action_dim`` outputs, squashed by tanh, are the deterministic
action in [-1, 1]; the other outputs, a Gaussian's scale parameters, are unused for prediction).

It is how policies trained by other engines (BenchMARL's MAPPO / IPPO, :mod:`agents.benchmarl.task`)
are stored in the project's pickle-free format, so that ``enclose evaluate`` loads them with torch
alone: the network is rebuilt from the description's layer sizes and the activation's registry name,
never from code or class names in the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from enclose_env.util.atomic import atomic_path

from agents.models import format as mf
from agents.models.format import MlpActor

ARCHITECTURE = "mlp"


def save_mlp_policy(
    layers: list[tuple[np.ndarray, np.ndarray]],
    activation: str,
    observation_space: spaces.Box,
    action_space: spaces.Box,
    path: str | Path,
    num_timesteps: int,
    training: dict[str, Any] | None = None,
    versions: dict[str, str] | None = None,
) -> Path:
    """Write an actor given as ``layers`` [(weight (out, in), bias (out,)), ...] in our format."""
    from safetensors.torch import save_file

    p = Path(path)
    if p.is_dir() or p.suffix == "":
        p = p / f"model{mf.SUFFIX}"
    sizes = [int(layers[0][0].shape[1])] + [int(w.shape[0]) for w, _ in layers]
    actor = MlpActor(sizes, activation, int(np.prod(action_space.shape)))
    linear = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for lin, (w, b) in zip(linear, layers):
            lin.weight.copy_(torch.as_tensor(np.asarray(w)))
            lin.bias.copy_(torch.as_tensor(np.asarray(b)))
    desc = {
        "format": mf.FORMAT,
        "format_version": mf.FORMAT_VERSION,
        "algorithm": ARCHITECTURE,
        "network": {"sizes": sizes, "activation": activation, "output": "tanh of the first action_dim outputs"},
        "observation_space": mf._space_json(observation_space),
        "action_space": mf._space_json(action_space),
        "observation": mf.observation_layout(int(np.prod(observation_space.shape))),
        "normalisation": {
            "observation": "none beyond the env's own (OBS_FIELDS scaling, clipped to [-clip, clip])",
            "masked_fields": [],
            "action": "[-1, 1] per entry: v / max_speed and omega / max_turn_rate of the env configuration",
        },
        "num_timesteps": int(num_timesteps),
        "n_updates": 0,
        "training": mf.plain_json(training or {}),
        "versions": {"torch": torch.__version__, **(versions or {})},
    }
    tensors: dict[str, torch.Tensor] = {}
    mf._state_tensors("policy/", actor.state_dict(), tensors)
    with atomic_path(p, suffix=mf.SUFFIX) as tmp:
        save_file(tensors, str(tmp), metadata={mf.META_KEY: json.dumps(desc, allow_nan=False)})
    return p
