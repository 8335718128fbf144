"""The study's learner training and its experts: how one unit trains a learner (PPO warm-started,
from scratch or with preview; RecurrentPPO) and which expert each learner is cloned from. Split from
:mod:`agents.study.runner`, which builds the units, runs them and resumes."""

from __future__ import annotations

import copy
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.safe_load import load_json, load_yaml
from enclose_env.util.atomic import write_text_atomic
from enclose_env.config import EnvConfig

WARM_EXPERT = "expert:constant-scale"  # online: the information of a policy without preview
#: the residual's bound (normalised action units): a third of the command range on top of the expert
RESIDUAL_SCALE = 0.3
#: offline: plans from the future the preview shows, and keeps d_0 (variable-scale's scale error is ~30 %)
PREVIEW_EXPERT = "expert:variable-angles"


def _experts() -> tuple[str, ...]:
    from baselines.strategies import ONLINE, STRATEGIES

    online = tuple(f"online:{s}" for s in STRATEGIES if ONLINE[s])
    # the online experts through the FOV safety filter: what the filter alone gives, beside the
    # residual learner that adds learning to it
    return online + tuple(f"offline:{s}" for s in STRATEGIES) + tuple(f"{n}{FILTERED}" for n in online)


#: the suffix of an expert run through the FOV safety filter (enclose_env.safety)
FILTERED = "+filter"


EXPERTS = _experts()


class RecurrentPolicy:
    """A RecurrentPPO model behind the rollout's policy protocol: the LSTM state lives here and is
    cleared for the robots of every env that (re)starts."""

    def __init__(self, model: Any):
        self.model = model
        self.state = None
        self.starts: np.ndarray | None = None
        self.n = 1

    def reset(self, core, env_mask=None) -> None:
        self.n = core.N
        if env_mask is None or self.starts is None or self.starts.size != core.B * core.N:
            self.state, self.starts = None, np.ones(core.B * core.N, dtype=bool)
        else:
            self.starts |= np.repeat(np.asarray(env_mask, bool), core.N)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        starts = self.starts if self.starts is not None else np.ones(obs.shape[0], dtype=bool)
        act, self.state = self.model.predict(obs, state=self.state, episode_start=starts, deterministic=True)
        self.starts = np.zeros(obs.shape[0], dtype=bool)
        return np.clip(np.asarray(act, dtype=np.float32), -1.0, 1.0), None


def make_study_expert(name: str) -> Any:
    """``online:<strategy>`` (planned from the curvature range) or ``offline:<strategy>`` (planned
    from the target's future path); infeasible plans fall back to the rigid formation.
    ``online:<strategy>+filter``: the same through the FOV safety filter."""
    from baselines.policy_spec import FallbackExpert

    if name not in EXPERTS:
        raise ValueError(f"expert = {name!r} is not one of {list(EXPERTS)}")
    if name.endswith(FILTERED):
        from enclose_env.safety import SafetyFilteredPolicy

        return SafetyFilteredPolicy(make_study_expert(name[: -len(FILTERED)]))
    mode, _, strategy = name.partition(":")
    return FallbackExpert(strategy, "rigid", offline=mode == "offline")


# ---------------------------------------------------------------------------------------- training
def _train_config(spec: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameter dict of :func:`agents.sb3.train.train` for a learner spec (from ppo.yml)."""

    from agents.sb3.train import HYPERPARAMS_DIR

    c = spec["study"]
    hp = load_yaml(HYPERPARAMS_DIR / "ppo.yml", "hyperparameter file")
    hp = copy.deepcopy(hp)
    hp.pop("algo", None)
    hp.pop("validation", None)  # the bank is the evaluation; no best-model selection during training
    hp["env"] = {**hp.get("env", {}), "horizon": c["train_horizon"], "preview_steps": spec.get("preview_steps", 0)}
    hp["n_envs"] = c["n_envs"]
    hp["algo_kwargs"].update(n_steps=c["n_steps"], batch_size=c["batch_size"], n_epochs=c["n_epochs"])
    hp["bc"].update(n_envs=c["n_envs"], steps=c["bc_steps"], heldout_steps=max(c["bc_steps"] // 4, 1),
                    epochs=c["bc_epochs"])
    hp["dagger"].update(iterations=c["dagger_iterations"], steps=c["dagger_steps"],
                        epochs=max(c["bc_epochs"] // 3, 1))
    hp["finetune"]["critic_warmup_rollouts"] = c["critic_warmup_rollouts"]
    hp["checkpoint_freq"] = 10 * int(spec["timesteps"])  # the unit, not checkpoints, is what resumes
    # the learner's own settings (LEARNER_SPECS), then any the spec itself carries (benchmarks' tries)
    _merge(hp, copy.deepcopy(LEARNER_SPECS.get(spec.get("policy"), {}).get("hp") or {}))
    _merge(hp, copy.deepcopy(spec.get("hp") or {}))
    ak = hp["algo_kwargs"]
    rollouts = int(spec["timesteps"]) // (ak["n_steps"] * hp["n_envs"] * EnvConfig().n_robots)
    # the actor stays frozen while the critic warms up: at most a third of a short run
    hp["finetune"]["critic_warmup_rollouts"] = min(hp["finetune"]["critic_warmup_rollouts"], rollouts // 3)
    return hp


def _merge(base: dict[str, Any], over: dict[str, Any]) -> None:
    """Deep-merge ``over`` into ``base`` (nested dicts merged, other values replaced)."""
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = v


def _settings(spec: dict[str, Any]) -> dict[str, Any]:
    """The unit's training settings: those recorded in its spec (what resume compares)."""
    return copy.deepcopy(spec["train_config"]) if "train_config" in spec else _train_config(spec)


def _train_recurrent(spec: dict[str, Any], run_dir: Path) -> tuple[Any, dict[str, Any]]:
    import torch
    from sb3_contrib import RecurrentPPO

    from agents.sb3.train import make_vec_env, quiet_logger

    hp = _settings(spec)
    env = make_vec_env(hp)
    warm = spec.get("warm_start")
    ak = {k: hp["algo_kwargs"][k] for k in ("n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
                                             "gae_lambda", "clip_range", "ent_coef", "max_grad_norm")}
    if warm:  # the gentler RL settings of a cloned policy (ppo.yml's finetune section)
        ak.update({k: v for k, v in hp["finetune"].items() if k in ("learning_rate", "target_kl")})
    ak["batch_size"] = min(ak["batch_size"], ak["n_steps"] * env.num_envs)
    model = RecurrentPPO("MlpLstmPolicy", env, seed=int(spec["seed"]), device="cpu", verbose=0,
                         policy_kwargs={"net_arch": {"pi": [128, 128], "vf": [128, 128]}, "lstm_hidden_size": 64,
                                        "log_std_init": -1.0},
                         **ak)
    model.set_logger(quiet_logger())  # no SB3-* folder in the temp dir
    warm_s = 0.0
    if warm:
        warm_s = _recurrent_warm_start(model, hp, warm, int(spec["seed"]))
    env.env_time, env.env_steps = 0.0, 0
    t0 = time.perf_counter()
    model.learn(int(spec["timesteps"]))
    wall = time.perf_counter() - t0
    from safetensors.torch import save_file

    run_dir.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in model.policy.state_dict().items()}, str(run_dir / "policy.safetensors"))
    timing = {"learn_wall_s": wall, "env_s": env.env_time, "env_fraction": env.env_time / wall if wall else 0.0,
              "warm_start_s": warm_s,
              "total_timesteps": int(model.num_timesteps), "torch_threads": torch.get_num_threads()}
    env.close()
    return RecurrentPolicy(model), timing


def _recurrent_warm_start(model: Any, hp: dict[str, Any], expert_spec: str, seed: int) -> float:
    """Behaviour cloning of ``expert_spec`` into a RecurrentPPO policy on sequences of expert
    demonstrations (:func:`agents.sb3.imitation.recurrent_bc_train`), then DAgger with the policy's LSTM
    state carried through each collection (:class:`agents.sb3.imitation.RecurrentLearner`). Returns
    the wall time."""
    import torch

    from baselines.policy_spec import make_analytic_policy

    from agents.sb3.imitation import collect_demonstrations, recurrent_bc_train
    from agents.sb3.train import make_vec_env
    from agents.seeds import DEMO_SEED_OFFSET

    t0 = time.perf_counter()
    bc = hp["bc"]
    venv = make_vec_env(hp, expert=make_analytic_policy(expert_spec, default_fallback="rigid"), n_envs=int(bc["n_envs"]))
    demos = collect_demonstrations(venv, int(bc["steps"]), gamma=float(model.gamma), seed=seed + DEMO_SEED_OFFSET)
    dg = hp["dagger"]
    seq = min(100, int(bc["steps"]), *([int(dg["steps"])] if dg["iterations"] else []))
    kw = {"seq_len": seq, "burn_in": seq // 10, "learning_rate": float(bc["learning_rate"]),
          "value_pretrain": bool(bc.get("value_pretrain", True))}
    recurrent_bc_train(model.policy, demos, venv.num_envs, epochs=int(bc["epochs"]), seed=seed,
                       log_std=bc.get("log_std"), **kw)
    if dg["iterations"]:  # DAgger with the LSTM's state carried through each collection
        from functools import partial

        from agents.sb3.imitation import RecurrentLearner, dagger

        def retrain(policy, data, seed=0, progress=False, desc="", epochs=1, **_):
            return recurrent_bc_train(policy, data, venv.num_envs, epochs=epochs, seed=seed, **kw)

        dagger(model.policy, venv, demos, iterations=int(dg["iterations"]), steps=int(dg["steps"]),
               expert_probability0=float(dg.get("expert_probability0", 0.5)), decay=float(dg.get("decay", 0.5)),
               seed=seed + DEMO_SEED_OFFSET + 2 * int(bc["n_envs"]), learner=RecurrentLearner(model.policy),
               train_fn=partial(retrain, epochs=int(dg.get("epochs", 1))))
        with torch.no_grad():
            if bc.get("log_std") is not None:
                model.policy.log_std.fill_(float(bc["log_std"]))
    venv.close()
    return time.perf_counter() - t0


def _train_ppo(spec: dict[str, Any], run_dir: Path) -> tuple[Any, dict[str, Any]]:
    import yaml

    from agents.evaluation.evaluate import load_model_policy
    from agents.sb3.train import train

    hp = _settings(spec)
    cfg_path = run_dir.parent / "ppo.yml"
    write_text_atomic(cfg_path, yaml.safe_dump({"algo": "ppo", **hp}, sort_keys=False))
    if run_dir.exists():  # a unit cut off mid-training starts again (it is deterministic)
        shutil.rmtree(run_dir)
    warm = spec.get("warm_start")
    model_path = train("ppo", cfg_path, int(spec["timesteps"]), run_dir, seed=int(spec["seed"]),
                       warm_start_expert=warm, use_dagger=bool(warm), progress=False, argv=["enclose", "study"])
    timing = load_json(run_dir / "timing.json", "run file")
    return load_model_policy(model_path), timing


def training_mixture(base: EnvConfig | None = None) -> list[dict[str, Any]]:
    """The hard-case training distribution: every study condition (nominal, noise, latency: the
    bank's own overrides) crossed with two curvature ranges of the random targets, the training
    default (kappa <= pi / 20) and the bank's (to 0.95 / max d_0i, the near-bound profile's), one
    equal share each. Fixed per env (each env of a group keeps its condition for the whole run)."""
    from agents.study.bank import CONDITIONS, condition_config

    base = base or EnvConfig()
    kappa_hard = 0.95 / float(np.max(base.radii))
    groups = []
    for cond in CONDITIONS:
        c = condition_config(base, cond)
        over = {k: getattr(c, k) for k in CONDITIONS[cond]}
        for kappa in (base.random_kappa_max, kappa_hard):
            groups.append({"share": 1, "env": {**over, "random_kappa_max": float(kappa)}})
    return groups


#: Each learner: ``algo``, optional ``warm_start`` (expert spec), ``preview``, ``hp`` (training settings
#: deep-merged over agents/hyperparams/ppo.yml and the study's budgets); ppo-scratch's time steps are
#: the study's own ``scratch_timesteps``. Why these values: docs/agents.md, "Learner settings".
LEARNER_SPECS: dict[str, dict[str, Any]] = {
    "ppo-warm": {"algo": "ppo", "warm_start": WARM_EXPERT},
    # nothing to start from: it trains for StudyConfig.scratch_timesteps, not timesteps
    "ppo-scratch": {"algo": "ppo"},
    "ppo-preview": {"algo": "ppo", "warm_start": PREVIEW_EXPERT, "preview": True},
    # cloned on sequences, then DAgger with its LSTM state (agents.sb3.imitation.RecurrentLearner); the
    # windowed cloning needs more data and epochs than the MLP's: 200 + 2 x 200 steps gave 25 %, this 97 %
    "recurrent-ppo": {"algo": "recurrent-ppo", "warm_start": WARM_EXPERT,
                      "hp": {"bc": {"steps": 500, "epochs": 15}, "dagger": {"iterations": 3, "steps": 300, "epochs": 5}}},
    # the expert plus a learned residual, on the hard-case distribution; with the filter, trained through
    # it (shielded) and evaluated with it
    "ppo-residual": {"algo": "ppo", "hp": {"residual": {"expert": WARM_EXPERT, "scale": RESIDUAL_SCALE},
                                           "mixture": training_mixture()}},
    "ppo-residual-filter": {"algo": "ppo", "hp": {"residual": {"expert": WARM_EXPERT, "scale": RESIDUAL_SCALE},
                                                  "mixture": training_mixture(), "safety_filter": True}},
    # ppo-warm on the hard-case distribution instead of the training default: its effect is this row
    "ppo-hard": {"algo": "ppo", "warm_start": WARM_EXPERT, "hp": {"mixture": training_mixture()}},
    "mappo": {"algo": "benchmarl", "marl": "mappo"},
    "ippo": {"algo": "benchmarl", "marl": "ippo"},
    "rllib-ppo": {"algo": "rllib", "rllib": "ppo"},
    "rllib-mappo": {"algo": "rllib", "rllib": "mappo"},
}


# ---------------------------------------------------------------------------------------- units
