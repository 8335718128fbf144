"""The enclosing env as a BenchMARL task, and MAPPO / IPPO training on it (extra ``marl``).

The task's env is :class:`agents.torchrl_env.EncloseTorchRLEnv`: the batched core as a native
TorchRL env with ``batch_size = [num_envs]`` (BenchMARL passes ``num_envs``, its
``on_policy_n_envs_per_worker``, to :meth:`get_env_fun` as it does for VMAS), one core call per step
for every env. It has one group, ``robots``, holding every robot's observation (the same vector as
everywhere else, ``OBS_FIELDS``), its (2,) action in [-1, 1] and its reward, plus ``"state"`` (all
observations concatenated, the PettingZoo env's ``state()``) for the centralised critic of MAPPO.

The earlier task, TorchRL's ``PettingZooWrapper`` around
:class:`~enclose_env.envs.parallel_env.EncloseParallelEnv` (B = 1), which BenchMARL steps one copy
at a time through a ``SerialEnv``, stays as ``env="pettingzoo"`` for comparison
(``benchmarks/bench_benchmarl.py``); both give the same keys and shapes per env.

benchmarl, torchrl and tensordict are imported only inside the functions below, so importing this
module (and the rest of the package) works without the extra; :func:`require_marl` says how to
install it.

The trained actor is exported to the project's model format (:mod:`agents.models.format`, the
``mlp`` architecture): its layers are plain linear layers, so the loader rebuilds them with torch
alone and never imports benchmarl.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: the task's YAML configuration (EnvConfig fields; see the file)
TASK_CONFIG = Path(__file__).resolve().parents[1] / "hyperparams" / "benchmarl_task.yml"
GROUP = "robots"
ALGOS = ("mappo", "ippo")
#: the task's envs: the batched TorchRL env (default), or the PettingZoo wrapper stepped one copy at a time
ENVS = ("batched", "pettingzoo")
#: the most envs make_experiment steps together when not told (see :func:`default_n_envs`)
MAX_AUTO_ENVS = 50


def require_marl() -> None:
    """Raise ImportError with the install command when the ``marl`` extra is missing."""
    missing = [m for m in ("benchmarl", "torchrl", "tensordict") if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(
            f"BenchMARL training needs {', '.join(missing)}: install the extra with pip install 'enclose-env[marl]'"
        )


def load_task_config(path: str | Path | None = None, **overrides: Any) -> dict[str, Any]:
    """The task configuration: the YAML file (default :data:`TASK_CONFIG`) updated with ``overrides``;
    the values are validated by building an EnvConfig from them."""
    from enclose_env.config import EnvConfig

    from enclose_env.util.safe_load import load_yaml

    cfg = load_yaml(TASK_CONFIG if path is None else path, "task config") or {}
    if not isinstance(cfg, dict):
        raise ValueError(f"task config {str(path)!r} must be a mapping of EnvConfig fields, got {type(cfg).__name__}")
    cfg.update(overrides)
    EnvConfig(**cfg)  # a clear error naming the bad field before any env is built
    return cfg


def _only(spec, key):
    """``spec`` (an unbatched Composite) with only the entries ``key`` of each group (no ``state``)."""
    out = spec.clone()
    for group in list(out.keys()):
        if group == "state":
            del out[group]
            continue
        for k in list(out[group].keys()):
            if k != key:
                del out[group][k]
    return out


def _task_base():
    """The methods both tasks share (defined on first use: benchmarl is imported only here)."""
    require_marl()
    from benchmarl.environments.common import TaskClass

    class _EncloseTaskBase(TaskClass):
        def supports_continuous_actions(self) -> bool:
            return True

        def supports_discrete_actions(self) -> bool:
            return False

        def max_steps(self, env) -> int:
            return int(self.config.get("horizon", 2000))

        def has_render(self, env) -> bool:
            return False

        def group_map(self, env):
            return env.group_map

        def observation_spec(self, env):
            return _only(env.full_observation_spec_unbatched, "observation")

        def info_spec(self, env):
            return _only(env.full_observation_spec_unbatched, "info")

        def state_spec(self, env):
            from torchrl.data import Composite

            return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

        def action_spec(self, env):
            return env.full_action_spec_unbatched

        def action_mask_spec(self, env):
            return None

        @staticmethod
        def env_name() -> str:
            return "enclose"

    return _EncloseTaskBase


def _named(cls, name: str):
    # BenchMARL pickles the task into its run folder: name the class as this module's attribute
    # (served by the module's __getattr__), so pickle finds it by reference.
    cls.__name__ = cls.__qualname__ = name
    cls.__module__ = __name__
    return cls


@functools.cache
def _task_class():
    """The batched task: ``get_env_fun(num_envs, ...)`` builds one EncloseTorchRLEnv of num_envs envs."""

    class EncloseTask(_task_base()):
        """One group ``robots``; continuous actions; ``state`` for centralised critics; batched."""

        def get_env_fun(self, num_envs, continuous_actions, seed, device):
            config = dict(self.config)

            def make():
                from agents.torchrl_env import EncloseTorchRLEnv

                return EncloseTorchRLEnv(config, num_envs=int(num_envs), seed=seed, device=device)

            return make

    return _named(EncloseTask, "EncloseTask")


@functools.cache
def _pettingzoo_task_class():
    """The earlier task: TorchRL's PettingZooWrapper around the B = 1 ParallelEnv (no batch size, so
    BenchMARL runs ``num_envs`` copies in a SerialEnv)."""

    class EnclosePettingZooTask(_task_base()):
        """The same group, spaces and state as EncloseTask, one env per TorchRL env."""

        def get_env_fun(self, num_envs, continuous_actions, seed, device):
            config = dict(self.config)

            def make():
                from torchrl.envs import PettingZooWrapper

                from enclose_env.envs.parallel_env import EncloseParallelEnv

                env = EncloseParallelEnv(**config)
                return PettingZooWrapper(
                    env=env,
                    return_state=True,
                    group_map={GROUP: list(env.possible_agents)},
                    use_mask=False,  # every robot lives until the team's episode ends
                    categorical_actions=True,
                    seed=seed,
                    device=device,
                )

            return make

    return _named(EnclosePettingZooTask, "EnclosePettingZooTask")


def __getattr__(name: str):
    if name == "EncloseTask":
        return _task_class()
    if name == "EnclosePettingZooTask":
        return _pettingzoo_task_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_task(config: dict[str, Any] | None = None, env: str = "batched"):
    """A BenchMARL ``TaskClass`` for the env with ``config`` (default: :func:`load_task_config`);
    ``env``: ``"batched"`` (the native batched TorchRL env) or ``"pettingzoo"`` (the earlier wrapper)."""
    if env not in ENVS:
        raise ValueError(f"env = {env!r} is not one of {list(ENVS)}")
    cls = _task_class() if env == "batched" else _pettingzoo_task_class()
    return cls(name="enclose", config=load_task_config() if config is None else dict(config))


def default_n_envs(frames_per_batch: int, cap: int = MAX_AUTO_ENVS) -> int:
    """The number of envs a batch is collected from when not told: the largest divisor of
    ``frames_per_batch`` that is at most ``cap``, so that the batch is whole steps of every env
    (TorchRL's collector would otherwise round the batch up)."""
    fpb = int(frames_per_batch)
    return max(d for d in range(1, min(cap, fpb) + 1) if fpb % d == 0)


def make_experiment(
    algo: str,
    task_config: dict[str, Any] | None = None,
    frames: int = 60_000,
    seed: int = 0,
    out_dir: str | Path = "runs/benchmarl",
    frames_per_batch: int = 6000,
    minibatch_size: int = 400,
    minibatch_iters: int = 45,
    n_envs: int | None = None,
    hidden: tuple[int, ...] = (256, 256),
    env: str = "batched",
    callbacks: list | None = None,
):
    """A BenchMARL ``Experiment`` of MAPPO or IPPO on the task, CPU, no loggers or evaluation (our
    evaluation is ``enclose evaluate`` on the exported policy). The algorithm and model settings are
    BenchMARL's defaults except those named here. ``n_envs``: the envs a batch is collected from
    (BenchMARL's ``on_policy_n_envs_per_worker``; default :func:`default_n_envs` of the batch), one
    batched env of that size for ``env="batched"``, a SerialEnv of that many copies for
    ``env="pettingzoo"``. ``callbacks``: BenchMARL ``Callback`` objects (e.g. timers)."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is not one of {list(ALGOS)}")
    if env not in ENVS:
        raise ValueError(f"env = {env!r} is not one of {list(ENVS)}")
    if frames < frames_per_batch:
        raise ValueError(f"frames = {frames} must be >= frames_per_batch = {frames_per_batch}")
    if minibatch_size > frames_per_batch:
        raise ValueError(f"minibatch_size = {minibatch_size} must be <= frames_per_batch = {frames_per_batch}")
    if n_envs is None:
        n_envs = default_n_envs(frames_per_batch)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or not 1 <= n_envs <= frames_per_batch:
        raise ValueError(f"n_envs = {n_envs!r} must be an integer in [1, frames_per_batch = {frames_per_batch}]")
    require_marl()
    import torch
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    exp = ExperimentConfig.get_from_yaml()
    exp.sampling_device = exp.train_device = exp.buffer_device = "cpu"
    exp.max_n_frames = int(frames)
    exp.max_n_iters = None
    exp.on_policy_collected_frames_per_batch = int(frames_per_batch)
    exp.on_policy_n_envs_per_worker = int(n_envs)
    exp.on_policy_minibatch_size = int(minibatch_size)
    exp.on_policy_n_minibatch_iters = int(minibatch_iters)
    exp.evaluation = False
    exp.loggers = []
    exp.create_json = False
    exp.render = False
    exp.checkpoint_interval = 0
    exp.checkpoint_at_end = False
    exp.parallel_collection = False
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    exp.save_folder = str(out_dir)
    algo_cfg = (MappoConfig if algo == "mappo" else IppoConfig).get_from_yaml()
    model = MlpConfig(num_cells=list(hidden), activation_class=torch.nn.Tanh, layer_class=torch.nn.Linear)
    critic = MlpConfig(num_cells=list(hidden), activation_class=torch.nn.Tanh, layer_class=torch.nn.Linear)
    return Experiment(
        task=make_task(task_config, env=env),
        algorithm_config=algo_cfg,
        model_config=model,
        critic_model_config=critic,
        seed=int(seed),
        config=exp,
        callbacks=list(callbacks or []),
    )


def actor_layers(experiment) -> list[tuple[np.ndarray, np.ndarray]]:
    """The trained actor's linear layers [(weight (out, in), bias (out,)), ...] in order. The robots
    share one actor (BenchMARL's ``share_policy_params``), so each tensor has no agent dimension; the
    last layer's outputs are (loc, scale parameter) per action entry."""
    state = experiment.policy.state_dict()
    keys = sorted((k for k in state if ".mlp.params." in k and k.endswith((".weight", ".bias"))), key=lambda k: (int(k.split(".")[-2]), k.endswith("bias")))
    weights = [k for k in keys if k.endswith(".weight")]
    if not weights:
        raise ValueError("the BenchMARL policy has no MLP parameters (only the Mlp model is exported)")
    layers = []
    for wk in weights:
        w = state[wk].detach().cpu().numpy()
        b = state[wk[: -len("weight")] + "bias"].detach().cpu().numpy()
        if w.ndim != 2:  # an agent dimension: the actor is not shared
            raise ValueError(f"actor layer {wk} has shape {w.shape}; only a shared actor (share_policy_params) is exported")
        layers.append((w.astype(np.float32), b.astype(np.float32)))
    return layers


def export_policy(experiment, path: str | Path, training: dict[str, Any] | None = None) -> Path:
    """Write the experiment's actor in our model format (the ``mlp`` architecture): the deterministic
    action tanh(loc), which is what BenchMARL's TanhNormal actor returns in deterministic mode."""
    import benchmarl
    import torchrl

    from enclose_env.envs.parallel_env import EncloseParallelEnv

    from agents.models.mlp import save_mlp_policy

    env = EncloseParallelEnv(**experiment.task.config)
    agent = env.possible_agents[0]
    return save_mlp_policy(
        actor_layers(experiment),
        "tanh",
        env.observation_space(agent),
        env.action_space(agent),
        path,
        num_timesteps=int(experiment.total_frames) * env.config.n_robots,
        training=training,
        versions={"benchmarl": benchmarl.__version__, "torchrl": torchrl.__version__},
    )


def train_run(
    algo: str,
    frames: int,
    out_dir: str | Path,
    seed: int = 0,
    task_config: str | Path | None = None,
    frames_per_batch: int = 6000,
    argv: list[str] | None = None,
) -> Path:
    """``enclose train --engine benchmarl``: train ``algo`` for ``frames`` env steps (each steps every
    robot) and write a run folder: ``model.safetensors`` (the actor, our format), ``config.yml``
    (task and training settings) and BenchMARL's own folder under ``benchmarl/``. Returns the model."""
    out = Path(out_dir)
    cfg = load_task_config(task_config)
    fpb = min(int(frames_per_batch), int(frames))
    settings = {"engine": "benchmarl", "algo": algo, "frames": int(frames), "seed": int(seed),
                "frames_per_batch": fpb, "task": cfg, "argv": list(argv or [])}
    exp = make_experiment(algo, cfg, frames=int(frames), seed=seed, out_dir=out / "benchmarl",
                          frames_per_batch=fpb, minibatch_size=min(400, fpb))
    exp.run()
    from enclose_env.util.atomic import atomic_path

    with atomic_path(out / "config.yml", suffix=".yml") as tmp:
        Path(tmp).write_text(yaml.safe_dump(settings, sort_keys=False), encoding="utf-8")
    return export_policy(exp, out / "model.safetensors", training=settings)
