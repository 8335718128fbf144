"""The RLlib RLModule of ``enclose train --engine rllib`` (new API stack, extra ``ray``).

One module is shared by every robot. Its input is one robot's row: the robot's own observation
(``core.obs_dim`` entries, ``OBS_FIELDS``), followed, for MAPPO, by the env's global state
(``EncloseParallelEnv.state()``: every robot's observation, robot-major), as the batched env runner
(:mod:`agents.rllib.runner`) lays it out.

* actor: an MLP on the robot's own observation only (decentralised execution); the Gaussian's
  mean is ``tanh`` of its outputs and its log standard deviation a free parameter vector (as
  SB3's PPO), so the deterministic action is ``tanh(mlp(obs))``, exactly what the project's ``mlp``
  model entry computes (:class:`agents.models.format.MlpActor`). ``time_fraction`` is zeroed before
  the first layer (as SB3's ``TimeMaskedExtractor``), so the exported first layer has that column
  zeroed and gives the same actions without a mask.
* critic (:class:`ray.rllib.core.rl_module.apis.ValueFunctionAPI`): ``critic="local"`` (PPO / IPPO)
  reads the same input as the actor; ``critic="central"`` (MAPPO) reads the whole row, own
  observation plus global state (the agent-specific global state of MAPPO, Yu et al. 2022), during
  training only: the actor never sees the state, so execution stays decentralised.

The module is written here rather than taken from RLlib's default PPO module because the default
module's critic reads the actor's input and its Gaussian mean is unsquashed, which our model format
cannot hold; this one stays a plain torch MLP that exports layer for layer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule

from enclose_env import core as _core

from agents.models.format import ACTIVATIONS

CRITICS = ("local", "central")


def _mlp(sizes: list[int], activation: str) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(torch.nn.Linear(int(a), int(b)))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return torch.nn.Sequential(*layers)


class EncloseRLModule(TorchRLModule, ValueFunctionAPI):
    """Shared actor-critic for the robots (see the module docstring). ``model_config`` keys:
    ``obs_dim`` (the actor's input width, required), ``hidden`` ([128, 128]), ``vf_hidden`` (=
    ``hidden``), ``activation`` ("tanh"), ``log_std_init`` (-1.0), ``critic`` ("local" | "central"),
    ``time_masked`` (True)."""

    def setup(self) -> None:
        cfg = dict(self.model_config or {})
        self.obs_dim = int(cfg["obs_dim"])
        width = int(np.prod(self.observation_space.shape))
        self.critic = str(cfg.get("critic", "local"))
        if self.critic not in CRITICS:
            raise ValueError(f"critic = {self.critic!r} is not one of {list(CRITICS)}")
        activation = str(cfg.get("activation", "tanh"))
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation = {activation!r} is not one of {sorted(ACTIVATIONS)}")
        self.activation = activation
        hidden = [int(h) for h in cfg.get("hidden", [128, 128])]
        vf_hidden = [int(h) for h in cfg.get("vf_hidden", hidden)]
        act_dim = int(np.prod(self.action_space.shape))
        self.pi = _mlp([self.obs_dim, *hidden, act_dim], activation)
        self.log_std = torch.nn.Parameter(torch.full((act_dim,), float(cfg.get("log_std_init", -1.0))))
        critic_in = width if self.critic == "central" else self.obs_dim
        self.vf = _mlp([critic_in, *vf_hidden, 1], activation)
        mask = torch.ones(self.obs_dim)
        if cfg.get("time_masked", True):
            mask[_core.OBS_FIELDS.index("time_fraction")] = 0.0
        self.register_buffer("obs_mask", mask)

    def _own(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., : self.obs_dim] * self.obs_mask

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        mean = torch.tanh(self.pi(self._own(batch[Columns.OBS])))
        return {Columns.ACTION_DIST_INPUTS: torch.cat([mean, self.log_std.expand_as(mean)], dim=-1)}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        obs = batch[Columns.OBS]
        x = obs if self.critic == "central" else self._own(obs)
        return self.vf(x).squeeze(-1)

    def deterministic_actions(self, obs: np.ndarray) -> np.ndarray:
        """RLlib's deterministic (inference) action for rows ``obs``: the action distribution's
        ``to_deterministic()`` sample of ``forward_inference`` (the Gaussian's mean)."""
        with torch.no_grad():
            out = self.forward_inference({Columns.OBS: torch.as_tensor(np.asarray(obs, dtype=np.float32))})
            dist = self.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
            return dist.to_deterministic().sample().numpy()

    def actor_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The actor's linear layers [(weight (out, in), bias (out,)), ...] for the ``mlp`` entry; the
        time mask is folded into the first layer's weight (W (x * m) = (W diag(m)) x)."""
        linear = [m for m in self.pi if isinstance(m, torch.nn.Linear)]
        out = []
        for k, lin in enumerate(linear):
            w = lin.weight.detach().cpu().numpy().astype(np.float32)
            if k == 0:
                w = w * self.obs_mask.cpu().numpy()[None, :]
            out.append((w, lin.bias.detach().cpu().numpy().astype(np.float32)))
        return out
