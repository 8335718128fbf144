"""ONNX export of a policy file of ours: one graph from the robot's observation to its action.

:func:`export_onnx` reads a model file (``.safetensors`` or a run directory; every ``algorithm`` the
format writes: SB3 ``ppo`` and ``sac``, and the ``mlp`` actor of RLlib / BenchMARL exports) and writes
an ONNX file whose one input ``observation`` (batch, D) float32 gives ``action`` (batch, 2) float32,
the deterministic action exactly as :func:`agents.models.format.load_policy` computes it:

* inside the graph: the observation clipped to [-clip, clip] (the env's own bound, so a clean
  observation passes unchanged), the ``time_fraction`` entry zeroed where the policy masks it
  (:class:`~agents.models.format.TimeMaskedExtractor`), the network, the action's mapping to the
  action space (PPO: the Gaussian's mean clipped to the space; SAC and ``mlp``: tanh, then SAC's
  rescaling to the space's bounds) and the final clip to [-1, 1];
* in ``metadata_props`` (string keys and values, JSON where structured): the observation layout
  (``OBS_FIELDS`` with the preview fields, its version and clip), the masked fields, the action's
  fields and scaling to SI units, and the source model's whole description (:data:`METADATA_KEYS`).

``onnx`` and ``onnxruntime`` (which runs the result, :mod:`agents.deploy.onnx_policy`) come with the
``export`` extra; ``onnx`` is imported in this module only, inside its functions, and a missing one is
a one-line :class:`ImportError` that names the extra. The file is written atomically (:mod:`enclose_env.util.atomic`).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from enclose_env import core as _core
from enclose_env.util.atomic import atomic_path

from agents.models import format as mf

#: the ONNX file's format name and version (``enclose.format``, ``enclose.format_version``)
ONNX_FORMAT = "enclose-onnx-policy"
ONNX_FORMAT_VERSION = 1
INPUT_NAME = "observation"
OUTPUT_NAME = "action"
#: the action entries, in order, and their SI meaning
ACTION_FIELDS = ("v", "omega")
#: the opset the graph is written with (onnxruntime 1.18 and newer run it)
OPSET = 17
#: metadata_props key -> what it holds (all values are strings; JSON where structured)
METADATA_KEYS = {
    "enclose.format": f"{ONNX_FORMAT!r}",
    "enclose.format_version": "the version of this ONNX layout (an integer)",
    "enclose.algorithm": "the source model's algorithm: ppo, sac or mlp",
    "enclose.observation_fields": "JSON list: the name of each observation entry, in order (OBS_FIELDS, then preview fields)",
    "enclose.observation_version": "the observation layout's version (agents.models.format.layout_version)",
    "enclose.observation_clip": "the bound every observation entry is clipped to, inside the graph too",
    "enclose.masked_fields": "JSON list: the fields the graph zeroes before the network (time_fraction for time-masked policies)",
    "enclose.action_fields": "JSON list: the action entries, ['v', 'omega']",
    "enclose.action_scaling": "JSON: the action space's low and high, and v = action[0] * max_speed, omega = action[1] * max_turn_rate",
    "enclose.source_sha256": "SHA-256 of the model file the graph was exported from",
    "enclose.description": "JSON: the source model's description (the model format's header), optimiser records left out",
}
EXTRA = "export"


def require(module: str):
    """Import ``onnx`` or ``onnxruntime``; a missing one is a one-line ImportError naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(
            f"{module} is not installed; the ONNX export needs the '{EXTRA}' extra: pip install 'enclose-env[{EXTRA}]'"
        ) from None


class DeterministicActor(torch.nn.Module):
    """The deterministic action of a loaded policy as one traceable module (see the module docstring)."""

    def __init__(self, loaded: mf.LoadedPolicy):
        super().__init__()
        desc = loaded.description
        self.algorithm = desc["algorithm"]
        width = int(np.prod(desc["observation_space"]["shape"]))
        act = desc["action_space"]
        self.register_buffer("low", torch.tensor(act["low"], dtype=torch.float32))
        self.register_buffer("high", torch.tensor(act["high"], dtype=torch.float32))
        self.clip = float(desc.get("observation", {}).get("clip", _core.OBS_CLIP))
        mask = torch.ones(width)
        for name in masked_fields(desc):
            mask[desc["observation"]["fields"].index(name)] = 0.0
        self.register_buffer("mask", mask)
        policy = loaded.policy
        if self.algorithm == "ppo":
            if getattr(policy, "squash_output", False):
                raise mf.ModelFileError("policy_kwargs.squash_output = True is not supported by the ONNX export")
            self.extractor = policy.pi_features_extractor
            self.latent = policy.mlp_extractor.policy_net
            self.head = policy.action_net
        elif self.algorithm == "sac":
            actor = policy.actor
            self.extractor = actor.features_extractor
            self.latent = actor.latent_pi
            self.head = actor.mu
        else:
            self.net = policy.net
            self.action_dim = policy.action_dim

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        # the mask is applied here for every kind (TimeMaskedExtractor applies it again: idempotent)
        obs = torch.clamp(observation, -self.clip, self.clip) * self.mask
        if self.algorithm == "mlp":
            a = torch.tanh(self.net(obs)[:, : self.action_dim])
        else:
            mean = self.head(self.latent(self.extractor(obs)))
            if self.algorithm == "ppo":  # the Gaussian's mode, clipped to the space (SB3's predict)
                a = torch.maximum(torch.minimum(mean, self.high), self.low)
            else:  # SAC: tanh-squashed mode, rescaled from [-1, 1] to the space (SB3's unscale_action)
                a = self.low + 0.5 * (torch.tanh(mean) + 1.0) * (self.high - self.low)
        return torch.clamp(a, -1.0, 1.0)  # LoadedPolicy.predict's final clip


def masked_fields(desc: dict[str, Any]) -> list[str]:
    """The observation fields the policy zeroes (its time mask)."""
    norm = desc.get("normalisation") or {}
    names = list(norm.get("masked_fields") or [])
    kw = desc.get("policy_kwargs") or {}
    if kw.get("features_extractor_class") == "TimeMaskedExtractor" and "time_fraction" not in names:
        names.append("time_fraction")
    return names


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def onnx_metadata(desc: dict[str, Any], source: Path) -> dict[str, str]:
    """The ``metadata_props`` of the exported graph (keys: :data:`METADATA_KEYS`)."""
    kept = {k: v for k, v in desc.items() if k not in ("optimizers", "variables")}
    env = (desc.get("training") or {}).get("env") or {}
    act = desc["action_space"]
    scaling = {
        "low": act["low"], "high": act["high"],
        "v": "action[0] * max_speed (m/s)", "omega": "action[1] * max_turn_rate (rad/s)",
        "max_speed": env.get("max_speed"), "max_turn_rate": env.get("max_turn_rate"),
        "note": "max_speed and max_turn_rate are the robot's limits of the env configuration; null: the "
                "training configuration did not set them (the env's defaults)",
    }
    obs = desc["observation"]
    return {
        "enclose.format": ONNX_FORMAT,
        "enclose.format_version": str(ONNX_FORMAT_VERSION),
        "enclose.algorithm": desc["algorithm"],
        "enclose.observation_fields": json.dumps(obs["fields"]),
        "enclose.observation_version": str(obs.get("version")),
        "enclose.observation_clip": repr(float(obs.get("clip", _core.OBS_CLIP))),
        "enclose.masked_fields": json.dumps(masked_fields(desc)),
        "enclose.action_fields": json.dumps(list(ACTION_FIELDS)),
        "enclose.action_scaling": json.dumps(mf.plain_json(scaling)),
        "enclose.source_sha256": _sha256(source),
        "enclose.description": json.dumps(kept, allow_nan=False),
    }


def _check_out(out: str | os.PathLike) -> Path:
    p = Path(out)
    if p.suffix.lower() != ".onnx":
        raise ValueError(f"out = {str(out)!r} must end with .onnx")
    if p.is_dir():
        raise ValueError(f"out = {str(out)!r} is a folder; give a file name ending with .onnx")
    return p


def export_onnx(model: str | os.PathLike | mf.LoadedPolicy, out: str | os.PathLike, opset: int = OPSET) -> Path:
    """Export a policy file of ours (path, run directory, or a :class:`~agents.models.format.LoadedPolicy`)
    to ``out`` (``.onnx``) atomically; the graph passes ``onnx.checker``. Returns the file written."""
    onnx = require("onnx")
    out_path = _check_out(out)
    if not isinstance(opset, int) or not 13 <= opset <= 21:
        raise ValueError(f"opset = {opset!r} is outside the allowed range [13, 21]")
    loaded = model if isinstance(model, mf.LoadedPolicy) else mf.load_policy(model)
    if loaded.description.get("agent", "robots") != "robots":
        raise mf.ModelFileError(f"model = {str(loaded.path)!r} is a policy of the target; export a robots' policy")
    tcfg = (loaded.description.get("training") or {}).get("config") or {}
    if tcfg.get("residual"):
        raise mf.ModelFileError(
            f"model = {str(loaded.path)!r} is a residual on the expert {tcfg['residual'].get('expert')!r}: its network "
            "is only the correction to a planner that runs in Python, so one ONNX graph cannot hold the policy; "
            "export a policy trained without residual")
    actor = DeterministicActor(loaded).eval()
    width = int(np.prod(loaded.description["observation_space"]["shape"]))
    dummy = torch.zeros(1, width, dtype=torch.float32)
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(actor, (dummy,), buf, input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                          opset_version=opset, dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    proto.doc_string = f"enclose-env {loaded.description['algorithm']} policy: observation (batch, {width}) -> action (batch, 2)"
    del proto.metadata_props[:]
    for key, value in onnx_metadata(loaded.description, loaded.path).items():
        proto.metadata_props.add(key=key, value=value)
    if tcfg.get("safety_filter"):  # trained through the filter: the deployment must run it beside the graph
        proto.metadata_props.add(key="enclose.safety_filter", value=json.dumps(tcfg["safety_filter"]))
    onnx.checker.check_model(proto, full_check=True)
    with atomic_path(out_path, suffix=".onnx") as tmp:
        onnx.save_model(proto, str(tmp))
    return out_path


def torch_actions(model: mf.LoadedPolicy, observations: np.ndarray) -> np.ndarray:
    """The torch path's deterministic actions (float32) for ``observations`` (rows), for comparisons."""
    act, _ = model.predict(np.asarray(observations, dtype=np.float32), deterministic=True)
    return np.asarray(act, dtype=np.float32)
