"""The study's fixed, versioned bank of episodes, its sensing conditions and the target-lost metric
(:mod:`agents.study.runner`).

The bank (:func:`bank_entries`, id :data:`BANK_ID`, version :data:`BANK_VERSION`): the paper
scenario, ``n_random`` held-out seeded random targets (seeds from ``agents.evaluation.evaluate.EVAL_SEED_BASE``,
disjoint from training seeds) and three stress profiles (a one-sided slalom, a figure-eight and a
path whose curvature reaches 0.95 of Assumption 1's bound 1 / max d_0i). Conditions
(:data:`CONDITIONS`): nominal; bearing noise 2 deg + range noise 0.1 m; latency 0.5 s.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import write_text_atomic
from enclose_env.config import EnvConfig

__all__ = ["BANK_ID", "BANK_VERSION", "CONDITIONS", "EPISODE_METRICS", "bank_entries", "condition_config",
           "lost_and_recovery", "stress_profiles"]

BANK_ID = "enclose-study-bank"
#: bump when an entry, a condition or a metric definition changes: results of two versions differ
BANK_VERSION = "1"

#: condition name -> EnvConfig overrides
CONDITIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "noise": {"bearing_noise_std": math.radians(2.0), "range_noise_std": 0.1},
    "latency": {"latency_steps": 5},  # 0.5 s at dt = 0.1 s (set from dt in condition_config)
}


# ---------------------------------------------------------------------------------------- bank
def _write_profile(path: Path, t: np.ndarray, v: np.ndarray, omega: np.ndarray) -> str:
    buf = "t,v,omega\n" + "".join(f"{a:.12g},{b:.12g},{c:.12g}\n" for a, b, c in zip(t, v, omega, strict=True))
    if not path.exists() or path.read_text() != buf:
        write_text_atomic(path, buf)
    return str(path)


def stress_profiles(folder: str | os.PathLike, base: EnvConfig | None = None) -> dict[str, str]:
    """Write the stress profiles' CSVs (header t,v,omega, 200 s at 0.1 s) into ``folder``; name -> path.

    ``slalom``: turns left only, curvature 0.02..0.148 1/m with a 40 s period, speed 0.4..0.6 m/s;
    ``near-bound``: curvature swinging to +-0.95 / max d_0i (Assumption 1: kappa_t_max < 1 / d_i)."""
    base = base or EnvConfig()
    folder = Path(folder)
    t = np.round(np.arange(0.0, 200.0 + 1e-9, 0.1), 10)
    v = 0.5 + 0.1 * np.sin(2 * np.pi * t / 50)
    slalom = 0.084 - 0.064 * np.sin(2 * np.pi * t / 40)
    bound = 1.0 / float(np.max(base.radii))
    near = 0.95 * bound * np.sin(2 * np.pi * t / 60)
    return {
        "slalom": _write_profile(folder / "slalom.csv", t, v, v * slalom),
        "near-bound": _write_profile(folder / "near-bound.csv", t, v, v * near),
    }


def bank_entries(cfg: Any, folder: str | os.PathLike) -> list[dict[str, Any]]:
    """The bank's groups for ``cfg`` (a StudyConfig: its ``n_random``, ``stress`` and ``horizon``): dicts with ``group`` (a batch evaluated on one core), ``entries`` (one
    name per env), ``seeds`` and the ``env`` overrides (target, horizon)."""
    from agents.seeds import EVAL_SEED_BASE

    groups: list[dict[str, Any]] = [
        {"group": "paper", "entries": ["paper"], "seeds": [EVAL_SEED_BASE - 1], "env": {"target": "paper-ellipse"}}
    ]
    if cfg.n_random:
        groups.append({
            "group": "random",
            "entries": [f"random_{j:02d}" for j in range(cfg.n_random)],
            "seeds": [EVAL_SEED_BASE + j for j in range(cfg.n_random)],
            "env": {"target": "random"},
        })
    if cfg.stress:
        csvs = stress_profiles(Path(folder) / "bank")
        groups.append({"group": "figure-eight", "entries": ["figure-eight"], "seeds": [EVAL_SEED_BASE - 2],
                       "env": {"target": "figure-eight"}})
        for name, path in csvs.items():
            groups.append({"group": name, "entries": [name], "seeds": [EVAL_SEED_BASE - 3],
                           "env": {"target": "csv", "target_csv": path}})
    for g in groups:
        g["env"]["horizon"] = cfg.horizon
    return groups


def condition_config(base: EnvConfig, condition: str) -> EnvConfig:
    over = dict(CONDITIONS[condition])
    if "latency_steps" in over:
        over["latency_steps"] = int(round(0.5 / base.dt))
    return base.replace(**over)


# ---------------------------------------------------------------------------------------- metrics
def lost_and_recovery(in_fov: np.ndarray, valid: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Per env: target-lost events (visible -> out of view transitions, summed over robots) and the
    mean recovery time, s (length of the out-of-view intervals that ended in the episode; 0 if none).
    ``in_fov`` (T, B, N) bool, ``valid`` (T, B) bool."""
    T, B, N = in_fov.shape
    events = np.zeros(B, dtype=int)
    rec = np.zeros(B)
    for b in range(B):
        m = in_fov[valid[:, b], b, :]  # (T_b, N)
        lost = m[:-1] & ~m[1:]
        found = ~m[:-1] & m[1:]
        events[b] = int(lost.sum())
        durs = []
        for i in range(N):
            t_lost = np.flatnonzero(lost[:, i])
            t_found = np.flatnonzero(found[:, i])
            for k in t_lost:
                later = t_found[t_found >= k + 1]
                if later.size:
                    durs.append((later[0] - k) * dt)
        rec[b] = float(np.mean(durs)) if durs else 0.0
    return events, rec


EPISODE_METRICS = (
    "time_in_fov", "scale_error", "angle_error_deg", "effort", "collision_steps", "lost_events", "recovery_s",
)
