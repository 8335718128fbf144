"""The batched core as a native TorchRL env (extra ``marl``): :class:`EncloseTorchRLEnv`.

``EncloseTorchRLEnv(config, num_envs=B)`` is a TorchRL ``EnvBase`` with ``batch_size = [B]`` over one
:class:`~enclose_env.core.EncloseCore` of B envs: a step is one core call for every env and robot,
with no per-env Python loop and no copy of the env per batch entry. The robots form one group,
``robots``, laid out as TorchRL's multi-agent envs (VMAS's) lay theirs out:

================================  ====================  =============================================
key                               shape                 what
================================  ====================  =============================================
``("robots", "observation")``     [B, N, obs_dim]       each robot's observation (``core.obs_fields``), float32 in [-10, 10]
``("robots", "info", k)``         [B, N]                the core's info fields (``INFO_KEYS``): float32, flags bool, ``unseen_reason`` int64
``"state"``                       [B, N obs_dim]        every robot's observation, robot-major (the PettingZoo env's ``state()``), for centralised critics
``("robots", "action")``          [B, N, 2]             (v / max_speed, omega / max_turn_rate), bounded [-1, 1]
``("robots", "reward")``          [B, N, 1]             each robot's reward, float32
``done``, ``terminated``,         [B, 1] and            the episode's end, shared by the robots; at the root and per group
``truncated`` (root, robots)      [B, N, 1]             (the group's entries repeat the env's)
================================  ====================  =============================================

Camera sensing is the default, as for every face (``EnvConfig.sensing = "camera"``).

Resets. ``reset()`` resets every env; a ``"_reset"`` entry [B, 1] (or ``("robots", "_reset")``
[B, N, 1]) resets only the envs it marks (``core.reset(env_mask=...)``), each continuing its own
generator, which is what ``env.rollout(..., break_when_any_done=False)`` and TorchRL's collectors
do when some envs end. The env never resets itself: TorchRL's ``step_and_maybe_reset`` does.

Seeding. ``set_seed(s)`` (or ``seed=s`` at construction) seeds the next reset: env b gets the seed
``s + b`` (the core's convention), so env b of a batch seeded ``s`` replays, bit for bit, a B = 1 env
seeded ``s + b`` given the same actions and resets. Unseeded, every env draws its generator from
fresh OS entropy; the global numpy and torch generators are never used. ``set_seed`` returns the
seed a next env should use, ``s + B``, so that envs seeded one after the other do not overlap.

Example::

    from agents.torchrl_env import EncloseTorchRLEnv
    env = EncloseTorchRLEnv(num_envs=64, horizon=500, target="random", seed=0)
    td = env.rollout(1000, break_when_any_done=False)  # random actions; [64, 1000] steps
    print(td["next", "robots", "info", "in_fov"].float().mean())
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - the extra is missing
    raise ImportError(
        f"the TorchRL env needs torch, torchrl and tensordict ({exc.name} is missing): "
        "install the extra with pip install 'enclose-env[marl]'"
    ) from exc

from enclose_env.config import EnvConfig
from enclose_env.core import INFO_KEYS, OBS_CLIP, EncloseCore
from enclose_env.envs.common import resolve_config
from enclose_env._layout import UnseenReason

#: the one group of agents
GROUP = "robots"
#: info fields that are flags (bool) and the one that is a code (int64); the others are float32
FLAG_INFO = ("in_fov", "collision", "target_visible")
CODE_INFO = ("unseen_reason",)
_DONE_KEYS = ("done", "terminated", "truncated")


class EncloseTorchRLEnv(EnvBase):
    """B enclosing envs as one TorchRL env with ``batch_size = [B]`` (see the module docstring).

    Args:
        config: an :class:`~enclose_env.config.EnvConfig`, a dict of its fields or None (defaults);
            ``overrides`` replace fields of it.
        num_envs: B, the number of envs stepped together (>= 1).
        seed: seeds the first reset (env b: ``seed + b``); None: fresh OS entropy.
        device: where the tensors are put (the core computes on the CPU).
        info: whether the core's info fields are returned under ``("robots", "info")``.
    """

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        num_envs: int = 1,
        *,
        seed: int | None = None,
        device: Any = "cpu",
        info: bool = True,
        **overrides: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} must be an integer in [1, inf)")
        cfg = resolve_config(config, overrides)
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.config = cfg
        self.core = EncloseCore(cfg, int(num_envs))
        self.num_envs, self.n_robots = self.core.B, self.core.N
        self.agent_names = [f"robot_{i}" for i in range(self.n_robots)]
        #: the group map of the multi-agent convention: one group, every robot in it
        self.group_map = {GROUP: list(self.agent_names)}
        self._info = bool(info)
        self._pending_seed: int | None = None
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        N, D, dev = self.n_robots, self.core.obs_dim, self.device
        group_obs: dict[str, Any] = {
            "observation": Bounded(-OBS_CLIP, OBS_CLIP, shape=(N, D), dtype=torch.float32, device=dev),
        }
        if self._info:
            fields = {}
            for k in INFO_KEYS:
                if k in FLAG_INFO:
                    fields[k] = Categorical(2, shape=(N,), dtype=torch.bool, device=dev)
                elif k in CODE_INFO:
                    fields[k] = Categorical(len(UnseenReason), shape=(N,), dtype=torch.int64, device=dev)
                else:
                    fields[k] = Unbounded(shape=(N,), dtype=torch.float32, device=dev)
            group_obs["info"] = Composite(fields, shape=(N,), device=dev)
        self.full_observation_spec_unbatched = Composite(
            {
                GROUP: Composite(group_obs, shape=(N,), device=dev),
                "state": Bounded(-OBS_CLIP, OBS_CLIP, shape=(N * D,), dtype=torch.float32, device=dev),
            },
            device=dev,
        )
        self.full_action_spec_unbatched = Composite(
            {GROUP: Composite({"action": Bounded(-1.0, 1.0, shape=(N, 2), dtype=torch.float32, device=dev)},
                              shape=(N,), device=dev)},
            device=dev,
        )
        self.full_reward_spec_unbatched = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(N, 1), dtype=torch.float32, device=dev)}, shape=(N,), device=dev)},
            device=dev,
        )
        flag = lambda *shape: Categorical(2, shape=shape, dtype=torch.bool, device=dev)  # noqa: E731
        self.full_done_spec_unbatched = Composite(
            {
                **{k: flag(1) for k in _DONE_KEYS},
                GROUP: Composite({k: flag(N, 1) for k in _DONE_KEYS}, shape=(N,), device=dev),
            },
            device=dev,
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Seed the next reset: env b gets ``seed + b`` (only the envs that reset take their seed)."""
        if seed is None:
            self._pending_seed = None
            return
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed = {seed!r} must be an integer in [0, inf) or None")
        self._pending_seed = int(seed)

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Seed the next reset (env b: ``seed + b``); returns ``seed + B``, the seed for a next env
        (``seed`` itself with ``static_seed``), so that seeds of envs made one after the other do not overlap."""
        self._set_seed(seed)
        if seed is None or static_seed:
            return seed
        return int(seed) + self.num_envs

    # ------------------------------------------------------------------ reset and step
    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        if tensordict is None:
            return None
        r = tensordict.get("_reset", None)
        if r is None:
            r = tensordict.get((GROUP, "_reset"), None)
        if r is None:
            return None
        return r.reshape(self.num_envs, -1).any(-1).cpu().numpy()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        seed, self._pending_seed = self._pending_seed, None
        obs, info = self.core.reset(seeds=seed, env_mask=mask)
        B, N = self.num_envs, self.n_robots
        false_root = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        false_group = torch.zeros((B, N, 1), dtype=torch.bool, device=self.device)
        return self._pack(obs, info, None, false_root, false_root, false_group, false_group)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        a = action.detach().to(device="cpu", dtype=torch.float64).numpy()
        obs, rewards, terminated, truncated, info = self.core.step(a)
        B, N = self.num_envs, self.n_robots
        term = torch.from_numpy(terminated).reshape(B, 1).to(self.device)
        trunc = torch.from_numpy(truncated).reshape(B, 1).to(self.device)
        rew = torch.from_numpy(rewards.astype(np.float32)).reshape(B, N, 1).to(self.device)
        return self._pack(obs, info, rew, term, trunc, term.unsqueeze(1).expand(B, N, 1),
                          trunc.unsqueeze(1).expand(B, N, 1))

    def _pack(self, obs, info, rew, term, trunc, term_g, trunc_g) -> TensorDictBase:
        """The output tensordict of a reset (``rew`` None) or a step."""
        B, N, dev = self.num_envs, self.n_robots, self.device
        o = torch.from_numpy(obs).to(dev)  # the core returns a fresh float32 array on every call
        group: dict[str, Any] = {"observation": o, "done": term_g | trunc_g, "terminated": term_g.clone(),
                                 "truncated": trunc_g.clone()}
        if rew is not None:
            group["reward"] = rew
        if self._info:
            fields = {}
            for k in INFO_KEYS:
                v = info[k]
                if k in FLAG_INFO:
                    fields[k] = torch.from_numpy(np.ascontiguousarray(v, dtype=bool))
                elif k in CODE_INFO:
                    fields[k] = torch.from_numpy(np.asarray(v, dtype=np.int64))
                else:
                    fields[k] = torch.from_numpy(np.asarray(v, dtype=np.float32))
            group["info"] = TensorDict(fields, batch_size=(B, N), device=dev)
        return TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(B, N), device=dev),
                "state": o.reshape(B, -1),
                "done": term | trunc,
                "terminated": term,
                "truncated": trunc,
            },
            batch_size=(B,),
            device=dev,
        )
