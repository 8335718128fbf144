"""The learned-vs-planned study: learners x training seeds and every expert, on one fixed, versioned
bank of episodes under three sensing conditions, with camera sensing.

A study is a list of *units*; each unit is one call of :func:`run_trial` (train one learner with one
seed, then evaluate it; or evaluate one expert) and writes ``units/<id>/result.json`` and then the
marker ``units/<id>/done``, both atomically (:mod:`enclose_env.util.atomic`). A rerun skips every unit
whose marker exists, so a stopped study resumes where it stopped; a unit that was cut off is run
again from its start (it is deterministic for its seed). :func:`run_trial` is a pure function of its
spec (a JSON-able dict) and a folder, so any engine that can call a function can run the units.

Learners (PPO on the parameter-sharing VecEnv, :mod:`agents.sb3.train`):

* ``ppo-warm``: behaviour cloning + DAgger from the online constant-scale expert, then PPO;
* ``ppo-scratch``: PPO from a random policy, with 10 times the PPO steps of the others;
* ``ppo-preview``: ``EnvConfig.preview_steps`` > 0 (the target's future motion in the observation),
  warm-started from the offline variable-angles expert (which plans from that future and keeps d_0);
* ``recurrent-ppo``: ``sb3_contrib.RecurrentPPO`` with an LSTM policy, memory instead of preview,
  cloned from the online constant-scale expert on sequences and by DAgger, then RecurrentPPO;
* ``mappo`` / ``ippo``: BenchMARL's MAPPO (centralised critic on the env's ``state()``) and IPPO, on
  the same training env (extra ``marl``, :mod:`agents.study.marl`);
* ``rllib-ppo`` / ``rllib-mappo``: RLlib's PPO with one shared module and its MAPPO variant (extra
  ``ray``). Without its extra a learner's units are not run and the report says so.

Units run one after another in this process (``engine="local"``) or as Ray Tune trials
(``engine="ray"``, :mod:`agents.study.ray_engine`); a unit's result depends only on its spec, so both
engines give the same results.

Experts: every strategy's online expert (planned from the curvature range, the information of a
policy without preview) where the strategy is online, and every strategy's offline expert (planned
from the target's known future path, compared with the preview policy). Where a plan is infeasible
the expert follows the rigid formation in that episode (counted as a fallback).

The bank (:mod:`agents.study.bank`: :func:`bank_entries`, id :data:`BANK_ID`, version :data:`BANK_VERSION`): the paper
scenario, ``n_random`` held-out seeded random targets (seeds from ``agents.evaluation.evaluate.EVAL_SEED_BASE``,
disjoint from training seeds) and three stress profiles (a one-sided slalom, a figure-eight and a
path whose curvature reaches 0.95 of Assumption 1's bound 1 / max d_0i). Conditions
(:data:`CONDITIONS`): nominal; bearing noise 2 deg + range noise 0.1 m; latency 0.5 s.

Metrics per episode: time in FOV (% of samples, mean over robots), scale error / d_0, angle error
(deg), control effort, collision steps (:func:`enclose_env.metrics.summarize`), target-lost events
(a robot's target leaving its usable FOV, counted per robot and summed) and recovery time (mean
duration, s, of the intervals out of view that ended inside the episode). Aggregation across seeds
is in :mod:`agents.study.stats` (IQM, stratified bootstrap), the report in :mod:`agents.study.report`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.safe_load import load_json
from enclose_env.util.atomic import write_text_atomic
from enclose_env.config import EnvConfig

from agents.study.bank import (
    BANK_ID,
    BANK_VERSION,
    CONDITIONS,
    EPISODE_METRICS,
    bank_entries,
    condition_config,
    lost_and_recovery,
    stress_profiles,
)

from agents.study.learners import (  # noqa: F401  (re-exported: the learners' experts and training)
    EXPERTS,
    LEARNER_SPECS,
    PREVIEW_EXPERT,
    WARM_EXPERT,
    RecurrentPolicy,
    _merge,
    _settings,
    _train_config,
    _train_ppo,
    _train_recurrent,
    make_study_expert,
)
from agents.study.team import TEAM_EXPERT, team_size_rows

__all__ = [
    "BANK_ID",
    "BANK_VERSION",
    "CONDITIONS",
    "ENGINES",
    "EPISODE_METRICS",
    "EXPERTS",
    "LEARNERS",
    "StudyConfig",
    "bank_entries",
    "condition_config",
    "evaluate_on_bank",
    "lost_and_recovery",
    "run_study",
    "run_trial",
    "run_unit",
    "stress_profiles",
    "study_units",
]

#: the StudyConfig fields that define the bank and its evaluation (an expert unit depends on these only)
BANK_FIELDS = ("n_random", "horizon", "stress", "conditions", "team_sizes", "team_random")
#: the fields that say how many units there are and their budgets (each unit carries its own)
_COUNTS = ("seeds", "recurrent_seeds", "marl_seeds", "timesteps", "scratch_timesteps", "recurrent_timesteps", "marl_timesteps",
           "learners", "experts")
HYPERPARAMS_RLLIB = Path(__file__).resolve().parents[1] / "hyperparams" / "rllib_ppo.yml"
LEARNERS = tuple(LEARNER_SPECS)  #: every learner, in the report's order (the registry: LEARNER_SPECS)
ENGINES = ("local", "ray")


# ---------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class StudyConfig:
    """What a study runs. The defaults are the full study; :meth:`quick` the small version."""

    seeds: int = 5
    recurrent_seeds: int = 3
    n_random: int = 50
    horizon: int = 2000  #: evaluation steps per episode (200 s at dt = 0.1 s)
    timesteps: int = 2_000_000  #: PPO time steps per training run (agent slots, as SB3 counts)
    scratch_timesteps: int = 20_480_000  #: ppo-scratch's (it starts from nothing: about 10 min per 16 M)
    recurrent_timesteps: int = 500_000
    marl_seeds: int = 3  #: seeds of the other engines' learners (BenchMARL MAPPO / IPPO, RLlib PPO / MAPPO)
    marl_timesteps: int = 240_000  #: their time steps per run (robot slots; BenchMARL frames x N)
    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 2048
    n_epochs: int = 5
    train_horizon: int = 1000
    bc_steps: int = 1000
    dagger_iterations: int = 4
    dagger_steps: int = 1000
    bc_epochs: int = 30
    critic_warmup_rollouts: int = 30
    preview_steps: int = 5
    stress: bool = True
    learners: tuple[str, ...] = LEARNERS
    experts: tuple[str, ...] = EXPERTS
    conditions: tuple[str, ...] = tuple(CONDITIONS)
    #: the team sizes every learner (trained at N = 5) and the team expert are evaluated at (agents.study.team)
    team_sizes: tuple[int, ...] = (3, 4, 5, 6, 8, 12)
    team_random: int = 10  #: random bank targets of the team-size evaluation (with the paper scenario)

    def __post_init__(self):
        for name in ("seeds", "recurrent_seeds", "marl_seeds", "marl_timesteps", "horizon", "timesteps", "scratch_timesteps",
                     "recurrent_timesteps", "n_envs", "n_steps",
                     "batch_size", "n_epochs", "train_horizon", "bc_steps", "dagger_steps", "bc_epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} = {v!r} is outside the allowed range [1, inf)")
        for name in ("n_random", "dagger_iterations", "critic_warmup_rollouts", "preview_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"{name} = {v!r} is outside the allowed range [0, inf)")
        from enclose_env.config import MAX_ROBOTS

        for n in self.team_sizes:
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_ROBOTS:
                raise ValueError(f"team_sizes entry {n!r} is outside the allowed range [1, {MAX_ROBOTS}]")
        if isinstance(self.team_random, bool) or not isinstance(self.team_random, (int, np.integer)) \
                or not 0 <= self.team_random <= self.n_random:
            raise ValueError(f"team_random = {self.team_random!r} is outside the allowed range [0, n_random = {self.n_random}]")
        if self.n_random > 10_000:
            raise ValueError(f"n_random = {self.n_random!r} is outside the allowed range [0, 10000]")
        for name, known in (("learners", LEARNERS), ("experts", EXPERTS), ("conditions", tuple(CONDITIONS))):
            bad = [x for x in getattr(self, name) if x not in known]
            if bad:
                raise ValueError(f"{name} = {bad!r}: not among {list(known)}")

    @classmethod
    def quick(cls) -> StudyConfig:
        """The small version (<= 10 min on 2 cores): 2 seeds per learner, 5 random targets,
        300-step episodes, a few PPO rollouts per run, short BC / DAgger."""
        return cls(seeds=2, recurrent_seeds=2, marl_seeds=2, marl_timesteps=1280, n_random=5, horizon=300,
                   team_sizes=(3, 5, 8), team_random=2,
                   timesteps=5120, scratch_timesteps=51_200, recurrent_timesteps=2560,
                   n_envs=4, n_steps=64, batch_size=320, n_epochs=2, train_horizon=300, bc_steps=100,
                   dagger_iterations=1, dagger_steps=50, bc_epochs=5, critic_warmup_rollouts=1)

    @classmethod
    def short(cls) -> StudyConfig:
        """The full bank and seeds with training budgets that fit a 2-core machine in about an hour
        with two workers: 40 960 PPO time steps per cloned learner's run, 16 384 000 for ppo-scratch
        (about 10 min each: the from-scratch agent settles in the formation only after about 10 M),
        20 480 per recurrent run; 200-step BC and 2 DAgger rounds of 200 steps (a larger warm start
        lifts the cloned learners a little at several times the time; the full budget has one, see
        docs/agents.md)."""
        return cls(timesteps=40_960, scratch_timesteps=16_384_000, recurrent_timesteps=20_480,
                   marl_timesteps=20_480, bc_steps=200, dagger_iterations=2, dagger_steps=200, bc_epochs=10)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("learners", "experts", "conditions", "team_sizes"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StudyConfig:
        d = dict(d)
        for k in ("learners", "experts", "conditions", "team_sizes"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def replace(self, **kw: Any) -> StudyConfig:
        return replace(self, **kw)


def evaluate_on_bank(policy: Any, base: EnvConfig, cfg: StudyConfig, folder: str | os.PathLike,
                     keep_paths: bool = True, episodes_dir: str | os.PathLike | None = None,
                     policy_name: str | None = None) -> dict[str, Any]:
    """Roll ``policy`` out on every bank entry under every condition of ``cfg``; returns
    ``{"episodes": [row, ...], "paths": {condition: {entry: (T, N+1, 2) xy list}}, "kept": {...}}``
    (paths of every entry's robots and target, every 10th sample, for the trajectory plots). With
    ``episodes_dir``, the paper scenario's nominal episode and the worst episode (lowest time in FOV,
    any condition) are saved there as episode files (``paper.npz``, ``worst.npz``; format of
    :mod:`enclose_env.io.episode`, what ``enclose view`` plays); ``kept`` says which they are."""
    from enclose_env.core import EncloseCore
    from enclose_env.io.episode import save_episode
    from enclose_env.rollout import rollout

    rows: list[dict[str, Any]] = []
    paths: dict[str, dict[str, list]] = {}
    kept: dict[str, dict[str, Any]] = {}
    ep_dir = Path(episodes_dir) if episodes_dir is not None else None
    for cond in cfg.conditions:
        ccfg = condition_config(base.replace(terminate_on_collision=False), cond)
        for g in bank_entries(cfg, folder):
            core = EncloseCore(ccfg.replace(**g["env"]), len(g["seeds"]))
            res = rollout(core, policy, list(g["seeds"]))
            summ = res.summarize()
            ev, recov = lost_and_recovery(np.asarray(res["in_fov"], bool), np.asarray(res["valid"], bool), core.dt)
            for b, s in enumerate(summ):
                rows.append({
                    "condition": cond, "entry": g["entries"][b], "group": g["group"], "seed": int(g["seeds"][b]),
                    "time_in_fov": float(s["time_in_fov_mean"]),
                    "scale_error": float(s["scale_error_rel_mean_overall"]),
                    "angle_error_deg": float(s["angle_error_mean_deg_overall"]),
                    "effort": float(s["control_effort_overall"]),
                    "collision_steps": int(s["collision_steps_overall"]),
                    "lost_events": int(ev[b]),
                    "recovery_s": float(recov[b]),
                })
                if keep_paths:
                    xy = np.concatenate([res["poses"][::10, b, :, :2], res["target"][::10, b, None, :2]], axis=1)
                    paths.setdefault(cond, {})[g["entries"][b]] = np.round(xy, 3).tolist()
            if ep_dir is None:
                continue
            scores = [float(s["time_in_fov_mean"]) for s in summ]
            picks = [("worst", int(np.argmin(scores)))]
            if g["group"] == "paper" and cond == cfg.conditions[0]:
                picks.append(("paper", 0))
            for what, b in picks:
                if what == "worst" and "worst" in kept and scores[b] >= kept["worst"]["time_in_fov"]:
                    continue
                save_episode(ep_dir / f"{what}.npz", res, b, policy=policy_name, seed=int(g["seeds"][b]))
                kept[what] = {"file": f"episodes/{what}.npz", "condition": cond, "entry": g["entries"][b],
                              "seed": int(g["seeds"][b]), "time_in_fov": scores[b]}
    return {"episodes": rows, "paths": paths, "kept": kept}


# ---------------------------------------------------------------------------------------- policies
def study_units(cfg: StudyConfig) -> list[dict[str, Any]]:
    """Every unit of the study, as the JSON-able spec :func:`run_trial` takes, in the order they run:
    the experts (cheap), then seed 0 of every learner, then seed 1 of every learner, and so on, so
    that a study stopped part way holds a balanced subset (every learner with as many seeds)."""
    c = cfg.to_dict()
    # a unit's spec holds what its result depends on, and no more: adding seeds or learners to a
    # study leaves the other units' specs (and so their results) as they are
    per_learner = {k: v for k, v in c.items() if k not in _COUNTS}
    learner_units = []
    for k, learner in enumerate(cfg.learners):
        ls = LEARNER_SPECS[learner]
        # (seeds, time steps) per learner: ppo-scratch has its own budget, the others go by algorithm
        n, steps = (cfg.seeds, cfg.scratch_timesteps) if learner == "ppo-scratch" else {
            "recurrent-ppo": (cfg.recurrent_seeds, cfg.recurrent_timesteps),
            "benchmarl": (cfg.marl_seeds, cfg.marl_timesteps),
            "rllib": (cfg.marl_seeds, cfg.marl_timesteps)}.get(ls["algo"], (cfg.seeds, cfg.timesteps))
        for seed in range(n):
            learner_units.append((seed, k, {
                "id": f"{learner}-seed{seed}", "kind": "learner", "policy": learner, "algo": ls["algo"],
                "seed": seed, "warm_start": ls.get("warm_start"),
                "preview_steps": cfg.preview_steps if ls.get("preview") else 0,
                "timesteps": int(steps), "study": per_learner, **{k: ls[k] for k in ("marl", "rllib") if k in ls},
            }))
    for _, _, u in learner_units:
        hp = _train_config(u)
        if u["algo"] in ("ppo", "recurrent-ppo"):
            u["train_config"] = hp
            continue
        # the other engines train with their own settings on the PPO runs' env: only that env and
        # the rollout size (their collection batch) count, not the SB3 learners' settings
        u["train_config"] = {"env": hp["env"]}
        u["study"] = {k: c[k] for k in (*BANK_FIELDS, "n_envs", "n_steps")}
        if u["algo"] == "rllib":
            u["settings_sha256"] = _file_digest(HYPERPARAMS_RLLIB)
    bank_only = {k: c[k] for k in BANK_FIELDS}
    experts = [{"id": name.replace(":", "-"), "kind": "expert", "policy": name, "seed": 0, "preview_steps": 0,
                "study": bank_only} for name in cfg.experts]
    return experts + [u for _, _, u in sorted(learner_units, key=lambda x: (x[0], x[1]))]


def _file_digest(path: Path) -> str | None:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _report_order(cfg: StudyConfig, units: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Learners (in ``cfg.learners`` order, by seed), then experts: the report's row order."""
    rank = {n: k for k, n in enumerate((*cfg.learners, *cfg.experts))}
    return sorted(units, key=lambda u: (u["kind"] != "learner", rank[u["policy"]], u["seed"]))


def run_trial(spec: dict[str, Any], outdir: str | os.PathLike) -> dict[str, Any]:
    """Run one unit (train + evaluate a learner, or evaluate an expert) in folder ``outdir`` and
    return its result: ``{"spec", "episodes", "paths", "timing", "fallbacks"}``. Deterministic for
    the spec's seed; writes only inside ``outdir`` (the bank's CSVs go to ``outdir/bank``)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small networks: one thread is faster than two contended ones
    try:
        return _run_trial(spec, Path(outdir))
    finally:
        torch.set_num_threads(threads)


def _run_trial(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    import torch

    torch.manual_seed(int(spec["seed"]))
    out.mkdir(parents=True, exist_ok=True)
    cfg = StudyConfig.from_dict(spec["study"])
    t0 = time.perf_counter()
    timing: dict[str, Any] = {}
    fallbacks = 0
    if spec["kind"] == "learner":
        if spec["algo"] in ("benchmarl", "rllib"):
            from agents.study.marl import train_marl, train_rllib_learner

            trainer = train_marl if spec["algo"] == "benchmarl" else train_rllib_learner
            policy, timing = trainer(spec, out / "run", _settings(spec)["env"])
        else:
            trainer = _train_recurrent if spec["algo"] == "recurrent-ppo" else _train_ppo
            policy, timing = trainer(spec, out / "run")
    else:
        policy = make_study_expert(spec["policy"])
    base = EnvConfig(preview_steps=int(spec.get("preview_steps", 0)))
    t1 = time.perf_counter()
    ev = evaluate_on_bank(policy, base, cfg, out, episodes_dir=out / "episodes", policy_name=spec["policy"])
    fallbacks = int(getattr(policy, "fallbacks", 0))
    team = None
    if cfg.team_sizes and (spec["kind"] == "learner" or spec["policy"] == TEAM_EXPERT):
        t2 = time.perf_counter()
        team = team_size_rows(policy, cfg, out, preview_steps=int(spec.get("preview_steps", 0)))
        timing["team_size_wall_s"] = time.perf_counter() - t2
    from enclose_env.util.numerics import NUMERICS

    timing["numerics"] = dict(NUMERICS)
    timing.update(unit_wall_s=time.perf_counter() - t0, eval_wall_s=time.perf_counter() - t1)
    return {"spec": spec, "episodes": ev["episodes"], "paths": ev["paths"], "kept": ev["kept"], "timing": timing,
            "fallbacks": fallbacks, "team_size": team}


# ---------------------------------------------------------------------------------------- runner
TrialFn = Callable[[dict[str, Any], str | os.PathLike], dict[str, Any]]


@dataclass
class StudyRun:
    outdir: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    not_run: dict[str, str] = field(default_factory=dict)  #: unit id -> why (an engine extra is missing)
    wall_s: float = 0.0


def unit_done(outdir: str | os.PathLike, unit_id: str) -> bool:
    return (Path(outdir) / "units" / unit_id / "done").is_file()


def unit_current(outdir: str | os.PathLike, spec: dict[str, Any]) -> bool:
    """Done, with this very spec (settings included): a unit whose settings changed runs again."""
    udir = Path(outdir) / "units" / spec["id"]
    if not unit_done(outdir, spec["id"]):
        return False
    stored = udir / "spec.json"
    have = load_json(stored, "run file") if stored.is_file() else load_json(udir / "result.json", "run file")["spec"]
    return have == json.loads(json.dumps(spec))


def unit_unavailable(spec: dict[str, Any]) -> str | None:
    """Why this unit cannot run in this install (a missing extra), or None."""
    if spec.get("algo") == "benchmarl":
        from agents.benchmarl.task import require_marl

        try:
            require_marl()
        except ImportError as exc:
            return str(exc)
    if spec.get("algo") == "rllib":
        from agents.study.marl import rllib_unavailable

        return rllib_unavailable()
    return None


def run_unit(spec: dict[str, Any], outdir: str | os.PathLike, trial_fn: TrialFn | None = None) -> dict[str, Any]:
    """Run one unit into ``outdir/units/<id>`` and mark it done: result.json, then ``done``, both
    atomic, so a unit either counts in full or runs again. Every engine calls this."""
    udir = Path(outdir) / "units" / spec["id"]
    (udir / "done").unlink(missing_ok=True)  # a unit run again (new settings) is not done until it is
    res = (trial_fn or run_trial)(spec, udir)
    write_text_atomic(udir / "result.json", json.dumps(res))
    write_text_atomic(udir / "spec.json", json.dumps(spec))
    write_text_atomic(udir / "done", time.strftime("%Y-%m-%dT%H:%M:%SZ\n", time.gmtime()))
    return res


def _check_spec(out: Path, cfg: StudyConfig) -> None:
    """One OUTDIR holds one bank: other bank settings are refused. Learner settings may change: the
    units whose spec changed run again, the others are kept (study.json records the latest)."""
    path = out / "study.json"
    c = cfg.to_dict()
    want = {"bank_id": BANK_ID, "bank_version": BANK_VERSION, "bank": {k: c[k] for k in BANK_FIELDS}}
    if path.exists():
        have = load_json(path, "run file")
        have_bank = have.get("bank", {k: have.get("config", {}).get(k) for k in BANK_FIELDS})
        if {k: have.get(k) for k in ("bank_id", "bank_version")} != {k: want[k] for k in ("bank_id", "bank_version")} \
                or have_bank != want["bank"]:
            diff = sorted(k for k in BANK_FIELDS if have_bank.get(k) != want["bank"][k])
            raise ValueError(f"outdir = {str(out)!r} holds a study of another bank ({', '.join(diff) or 'bank version'});"
                             " choose another OUTDIR or rerun with its bank settings")
    write_text_atomic(path, json.dumps({**want, "config": c}, indent=2))


def run_study(cfg: StudyConfig, outdir: str | os.PathLike, progress: bool = True,
              trial_fn: TrialFn | None = None, engine: str = "local", address: str | None = None,
              workers: int = 2, report_only: bool = False) -> StudyRun:
    """Run every unit not yet done (see the module docstring), then write the report.

    ``engine``: ``"local"`` (one unit after another here) or ``"ray"`` (Ray Tune trials, ``workers``
    at once on a private local Ray, or on the cluster at ``address``). Units whose extra is missing
    (MAPPO / IPPO without ``marl``) are not run; the report names them and why. ``report_only``:
    run nothing, write the report of the units done so far (it lists those still to run)."""
    from enclose_env.util.progress import progress_bar

    from agents.study.report import write_study_report

    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is not one of {list(ENGINES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} is outside the allowed range [1, inf)")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    _check_spec(out, cfg)
    run = StudyRun(out)
    t0 = time.perf_counter()
    units = study_units(cfg)
    todo = []
    for spec in units:
        if unit_current(out, spec):
            run.skipped.append(spec["id"])
        elif (why := unit_unavailable(spec)) is not None:
            run.not_run[spec["id"]] = why
        else:
            todo.append(spec)
    if report_only:
        pass
    elif engine == "ray" and todo:
        from agents.study.ray_engine import run_units_on_ray

        run.ran += run_units_on_ray(todo, out, run_unit, address=address, workers=workers, progress=progress,
                                    trial_fn=trial_fn)
    else:
        bar = progress_bar(desc="study", unit="unit", iterable=todo, enabled=progress)
        for spec in bar:
            bar.set_postfix_str(spec["id"])
            run_unit(spec, out, trial_fn)
            run.ran.append(spec["id"])
        bar.close()
    done = [s for s in _report_order(cfg, units) if unit_current(out, s)]
    results = [load_json(out / "units" / s["id"] / "result.json", "run file") for s in done]
    run.wall_s = time.perf_counter() - t0
    bank = {"bank_id": BANK_ID, "bank_version": BANK_VERSION,
            "entries": [e for g in bank_entries(cfg, out) for e in g["entries"]]}
    not_run = {s["policy"]: run.not_run[s["id"]] for s in units if s["id"] in run.not_run}
    pending = [s["id"] for s in units if s["id"] not in run.not_run and not unit_current(out, s)]
    write_study_report(cfg, results, out, bank, wall_s=run.wall_s, not_run=not_run, pending=pending)
    return run
