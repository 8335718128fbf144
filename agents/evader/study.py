"""The online experts against evasive targets: the scripted evaders and a learned one.

:func:`run_study` trains a target (PPO, :func:`agents.evader.train.train_evader`) against the online
constant-scale expert, then runs every expert of :data:`EXPERTS` against every target of
:data:`TARGET_KINDS` on the same seeds (one batched rollout each, the one rollout loop) and writes

    summary.json          per expert and target: time in FOV (mean, worst robot, all robots at once),
                          lost-target events, the smallest FOV margin, per-robot figures
    results.md            the same as a markdown table, with the command and the settings
    evader_paths.png      one episode of four targets against constant-scale: paths and the places
                          where a camera loses the target
    evader_fov.png        time in FOV per robot, per expert and target (robot colour key)
    evader_learning.png   the learned target's training curve (cameras on it per step)
    learned/              the target policy (evader.safetensors, our format) and its training record

A lost-target event is a step at which a robot's camera stops having the target in its usable FOV
(``in_fov`` true at k - 1, false at k). The ``random`` target (a seeded smooth path within the same
speed and curvature bounds, not evasive) is the reference.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.safe_load import load_json
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout

#: the experts compared: label -> (strategy, EnvConfig overrides, fov_margin in deg or None: default)
EXPERTS: dict[str, tuple[str, dict[str, Any], float | None]] = {
    "constant-scale": ("constant-scale", {}, None),
    "constant-scale, margin 3 deg": ("constant-scale", {}, 3.0),
    "constant-angles (d0 = 3 m)": ("constant-angles", {"formation_radius": 3.0}, None),
}
#: the targets: label -> EnvConfig.target ("learned": the evader steered by the trained policy's mean
#: action; "learned, sampled": by actions drawn from its Gaussian, a mixed strategy)
TARGET_KINDS: dict[str, str] = {"random": "random", "evader": "evader", "evader-gap": "evader-gap", "learned": "evader",
                                "learned, sampled": "evader"}
#: the expert the target is trained against
TRAIN_AGAINST = "constant-scale"


@dataclass(frozen=True)
class StudySettings:
    timesteps: int = 200_000  #: target steps of PPO
    n_envs: int = 16  #: envs of the training VecEnv
    episodes: int = 8  #: evaluation episodes per expert and target (seeds seed_base ..)
    horizon: int = 1000  #: steps per episode (dt = 0.1 s)
    seed: int = 0  #: PPO seed
    seed_base: int = 20_000  #: first evaluation seed (training uses seed .. seed + n_envs - 1 and on)
    init_position_noise: float = 0.3  #: m
    warm_start_steps: int = 2000  #: steps per env of the scripted law cloned before PPO (0: from scratch)
    settle_s: float = 10.0  #: the smallest FOV margin is taken after this start transient, s


def study_config(settings: StudySettings, target: str, overrides: dict[str, Any]) -> EnvConfig:
    return EnvConfig(target=target, horizon=settings.horizon, init_position_noise=settings.init_position_noise,
                     **overrides)


def _expert(strategy: str, margin_deg: float | None):
    from baselines.expert import make_expert

    return make_expert(strategy) if margin_deg is None else make_expert(strategy, fov_margin=math.radians(margin_deg))


class SampledPolicy:
    """A PPO policy's actions drawn from its Gaussian with a seeded generator of its own: the mean
    action (clipped to [-1, 1]) plus noise of the policy's learned standard deviation, clipped."""

    def __init__(self, loaded: Any, seed: int):
        import torch

        self.policy = loaded
        with torch.no_grad():
            self.std = np.exp(loaded.policy.log_std.detach().cpu().numpy().astype(np.float64))
        self.rng = np.random.default_rng(seed)

    def reset(self, core=None, env_mask=None) -> None:
        return None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        mean, _ = self.policy.predict(observation)
        a = np.asarray(mean, dtype=np.float64)
        return np.clip(a + self.std * self.rng.normal(size=a.shape), -1.0, 1.0).astype(np.float32), state


def lost_events(in_fov: np.ndarray) -> np.ndarray:
    """(B, N) counts of steps at which a robot's camera loses the target, from (T + 1, B, N) flags."""
    f = np.asarray(in_fov, dtype=bool)
    return (f[:-1] & ~f[1:]).sum(axis=0)


def evaluate(strategy: str, margin_deg: float | None, cfg: EnvConfig, seeds: list[int], target_policy=None,
             settle_s: float = 10.0):
    """One batched rollout of the expert on ``cfg`` (B = len(seeds)) started on its plan plus the
    seeded start perturbation: the metrics and the rollout."""
    from baselines.expert import start_on_plan

    from enclose_env.rollout import reset_perturbation

    def start(core, policy):  # on the plan, plus the reset's seeded perturbation (as enclose simulate)
        return start_on_plan(core, policy, reset_perturbation(core))

    core = EncloseCore(cfg, len(seeds))
    r = rollout(core, _expert(strategy, margin_deg), seeds=seeds, start=start, target_policy=target_policy)
    f = r["in_fov"]  # (T + 1, B, N)
    settle = min(int(round(settle_s / cfg.dt)), r.n_steps)
    per_robot = 100.0 * f.mean(axis=(0, 1))  # (N,)
    duration = r.n_steps * cfg.dt
    lost = lost_events(f)  # (B, N)
    metrics = {
        "time_in_fov_pct": float(100.0 * f.mean()),
        "worst_robot_pct": float(per_robot.min()),
        "all_at_once_pct": float(100.0 * f.all(axis=2).mean()),
        "lost_events_per_robot_per_100s": float(lost.mean() * 100.0 / duration),
        "lost_events_total": int(lost.sum()),
        "min_fov_margin_deg": float(np.degrees(r["fov_margin"].min())),
        "min_fov_margin_after_settle_deg": float(np.degrees(r["fov_margin"][settle:].min())),
        "per_robot_pct": per_robot.round(4).tolist(),
        "episodes": len(seeds), "steps": r.n_steps,
    }
    return metrics, r


def run_study(out: str | Path, settings: StudySettings | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Train, evaluate and draw (see the module docstring); returns the summary."""
    from baselines.expert import make_expert

    from agents.evader.train import train_evader
    from agents.models.format import load_policy

    s = settings or StudySettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    train_cfg = study_config(s, "evader", EXPERTS[TRAIN_AGAINST][1])
    record = _finished_training(out / "learned", s)
    if record is None:
        record = train_evader(train_cfg, make_expert(EXPERTS[TRAIN_AGAINST][0]), out / "learned",
                              timesteps=s.timesteps, n_envs=s.n_envs, seed=s.seed, progress=progress,
                              warm_start=s.warm_start_steps > 0, warm_start_steps=s.warm_start_steps)
    learned = load_policy(out / "learned" / "evader.safetensors", agent="target")
    seeds = list(range(s.seed_base, s.seed_base + s.episodes))
    results: dict[str, dict[str, Any]] = {}
    rollouts: dict[tuple[str, str], Any] = {}
    for label, (strategy, overrides, margin) in EXPERTS.items():
        results[label] = {}
        for tlabel, target in TARGET_KINDS.items():
            cfg = study_config(s, target, overrides)
            policy = {"learned": learned, "learned, sampled": SampledPolicy(learned, s.seed_base)}.get(tlabel)
            m, r = evaluate(strategy, margin, cfg, seeds, policy, s.settle_s)
            results[label][tlabel] = m
            rollouts[label, tlabel] = r
    summary = {
        "settings": s.__dict__, "trained_against": TRAIN_AGAINST,
        "training": {k: record[k] for k in ("timesteps", "wall_s", "env_s", "n_envs", "seed", "warm_start")},
        "results": results, "wall_s": time.perf_counter() - t0,
    }
    from enclose_env.util.atomic import write_text_atomic

    from agents.evader.plots import draw_fov, draw_learning, draw_paths

    write_text_atomic(out / "summary.json", json.dumps(summary, indent=1))
    write_text_atomic(out / "results.md", results_table(summary))
    draw_paths({t: rollouts[TRAIN_AGAINST, t] for t in ("random", "evader", "evader-gap", "learned, sampled")},
               out / "evader_paths.png")
    draw_fov(results, out / "evader_fov.png")
    draw_learning(record, out / "evader_learning.png")
    return summary


def _finished_training(folder: Path, s: StudySettings) -> dict[str, Any] | None:
    """The record of a training already in ``folder`` with these settings (then it is not run
    again: rerunning the study re-evaluates), else None."""
    try:
        rec = load_json(folder / "evader_training.json", "run file")
    except (OSError, ValueError):
        return None
    warm = rec.get("warm_start")
    same = (rec.get("timesteps", -1) >= s.timesteps and rec.get("n_envs") == s.n_envs and rec.get("seed") == s.seed
            and rec.get("horizon", s.horizon) == s.horizon and (warm["samples"] if warm else 0) == s.warm_start_steps * s.n_envs)
    return rec if same and (folder / "evader.safetensors").is_file() else None


def results_table(summary: dict[str, Any]) -> str:
    """The markdown table of a study summary."""
    settle = summary["settings"].get("settle_s", 10.0)
    rows = ["| expert | target | time in FOV (%) | worst robot (%) | all at once (%) | lost events / robot / 100 s "
            f"| min margin (deg) | min margin after {settle:g} s (deg) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, per in summary["results"].items():
        for tlabel, m in per.items():
            rows.append(f"| {label} | {tlabel} | {m['time_in_fov_pct']:.2f} | {m['worst_robot_pct']:.2f} | "
                        f"{m['all_at_once_pct']:.2f} | {m['lost_events_per_robot_per_100s']:.2f} | "
                        f"{m['min_fov_margin_deg']:.2f} | {m.get('min_fov_margin_after_settle_deg', float('nan')):.2f} |")
    s = summary["settings"]
    tr = summary["training"]
    warm = tr.get("warm_start")
    start = (f"warm-started by cloning the scripted evader ({warm['samples']} samples), then " if warm else "")
    rows += ["", f"{s['episodes']} episodes of {s['horizon']} steps (dt = 0.1 s) per row; the learned target: {start}"
                 f"PPO, {tr['timesteps']} target steps against {summary['trained_against']}, {tr['wall_s']:.0f} s wall."]
    return "\n".join(rows) + "\n"
