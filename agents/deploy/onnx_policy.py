"""One robot's policy from an ONNX file (``enclose export``), with numpy and onnxruntime only.

This module imports nothing else: no torch, no Stable-Baselines3, not even the simulation, so a
robot's controller (a ROS 2 node, a script on the robot's computer) needs ``numpy`` and
``onnxruntime`` and this one file. The graph holds the whole policy: the observation's clip, the
time mask, the network and the action's mapping to [-1, 1] (see :mod:`agents.models.onnx_export`).

The observation is one float32 array of ``policy.width`` entries in the order of
``policy.fields`` (the env's ``OBS_FIELDS``, read from the file's metadata; docs/deploying.md
describes each one); the action is (2,) in [-1, 1]: v = action[0] * max_speed (m/s) and
omega = action[1] * max_turn_rate (rad/s) of the robot's limits (:meth:`OnnxPolicy.command`).

    policy = OnnxPolicy("policy.onnx")
    action = policy.act(observation)          # (26,) float32 -> (2,) float32
    v, omega = policy.command(action, max_speed=1.5, max_turn_rate=np.pi / 2)
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

ONNX_FORMAT = "enclose-onnx-policy"
#: the layout versions of the ONNX file this module reads
READS_VERSIONS = (1,)


def _runtime():
    try:
        import onnxruntime
    except ImportError:
        raise ImportError(
            "onnxruntime is not installed; running an ONNX policy needs the 'export' extra: "
            "pip install 'enclose-env[export]' (or pip install onnxruntime)"
        ) from None
    return onnxruntime


class OnnxPolicy:
    """An exported policy: :meth:`act` for one robot or a batch, :meth:`predict` for the project's
    policy protocol. ``expected_fields``: the observation fields the caller produces; a file made
    for another layout is refused (ValueError) instead of acting on misread entries. ``threads``:
    onnxruntime's intra-op threads (1: the lowest latency for one robot's small network)."""

    def __init__(self, path: str | os.PathLike, expected_fields: list[str] | tuple[str, ...] | None = None,
                 threads: int = 1):
        ort = _runtime()
        if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads = {threads!r} is outside the allowed range [1, inf)")
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise FileNotFoundError(f"policy = {self.path!r}: no such ONNX file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(self.path, sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for a damaged file
            first = (str(exc).strip().splitlines() or ["not an ONNX model"])[0]
            raise ValueError(f"policy = {self.path!r} is not a readable ONNX model: {first}") from None
        self.metadata: dict[str, str] = dict(self._session.get_modelmeta().custom_metadata_map)
        meta = self.metadata
        if meta.get("enclose.format") != ONNX_FORMAT:
            raise ValueError(f"policy = {self.path!r} is not an {ONNX_FORMAT} file (no enclose.format metadata); "
                             "export it with `enclose export`")
        try:
            version = int(meta["enclose.format_version"])
            self.fields: tuple[str, ...] = tuple(json.loads(meta["enclose.observation_fields"]))
            self.masked_fields = tuple(json.loads(meta["enclose.masked_fields"]))
            self.action_fields = tuple(json.loads(meta["enclose.action_fields"]))
            self.action_scaling: dict[str, Any] = json.loads(meta["enclose.action_scaling"])
            self.clip = float(meta["enclose.observation_clip"])
        except (KeyError, ValueError, TypeError) as exc:
            raise ValueError(f"policy = {self.path!r}: its enclose metadata is incomplete or damaged ({exc!r})") from None
        if version not in READS_VERSIONS:
            raise ValueError(f"policy = {self.path!r} has enclose.format_version {version}; this version reads {list(READS_VERSIONS)}")
        self.algorithm = meta.get("enclose.algorithm", "")
        self.observation_version = meta.get("enclose.observation_version", "")
        self.width = len(self.fields)
        inp, out = self._session.get_inputs()[0], self._session.get_outputs()[0]
        self._input, self._outputs = inp.name, [out.name]
        if inp.shape[-1] != self.width:
            raise ValueError(f"policy = {self.path!r}: the graph takes {inp.shape[-1]} entries but its metadata names {self.width}")
        if expected_fields is not None:
            self.check_fields(expected_fields)

    def check_fields(self, fields) -> None:
        """ValueError (one line) unless the caller's observation ``fields`` are the policy's, in order."""
        fields = tuple(fields)
        if fields != self.fields:
            diff = next((i for i, (a, b) in enumerate(zip(fields, self.fields)) if a != b), min(len(fields), self.width))
            raise ValueError(
                f"observation fields do not match the policy {self.path!r}: it was exported for {self.width} fields "
                f"(layout {self.observation_version}), the caller gives {len(fields)}; first difference at entry {diff}; "
                "export the policy again from a model of this layout"
            )

    def act(self, observation) -> np.ndarray:
        """The deterministic action (2,) of one robot's observation (D,), or (B, 2) of a batch (B, D)."""
        x = np.asarray(observation, dtype=np.float32)
        one = x.ndim == 1
        if one:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.width:
            raise ValueError(f"observation has shape {np.shape(observation)}; the policy takes ({self.width},) or (B, {self.width})")
        if not np.isfinite(x).all():
            raise ValueError("observation contains NaN or inf; every entry must be finite (the env clips to "
                             f"[-{self.clip:g}, {self.clip:g}])")
        a = self._session.run(self._outputs, {self._input: x})[0]
        return a[0] if one else a

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The policy protocol of the project (``predict(obs (B*N, D)) -> (actions, state)``)."""
        return self.act(observation), state

    def reset(self, core=None, env_mask=None) -> None:
        return None

    @staticmethod
    def command(action, max_speed: float, max_turn_rate: float) -> tuple[float, float]:
        """SI commands (v m/s, omega rad/s) of an action (2,) in [-1, 1] for the robot's limits."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action has shape {np.shape(action)}; one robot's action is (2,)")
        return float(a[0] * max_speed), float(a[1] * max_turn_rate)
