"""Team size: every learner's observation is one robot's and does not depend on N, so a policy
trained at N = 5 can drive any team. :func:`team_size_rows` evaluates a policy at each N of
``StudyConfig.team_sizes`` on the paper scenario and the first ``team_random`` random targets of the
bank (nominal condition, camera sensing), each team on the formation of eq. 6 for its N; the report
compares each learner with the online expert planned for the same N (:data:`TEAM_EXPERT`) in a
table and a plot (:func:`team_size_table`, :func:`plot_team_size`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.config import EnvConfig

#: the expert the learners are compared with at every N (the study's best online expert)
TEAM_EXPERT = "online:constant-scale"
#: the goal: a learner within this many points of the expert's time in FOV at every N
TEAM_TOLERANCE = 0.5


def team_size_rows(policy: Any, cfg: Any, folder: str | Path, preview_steps: int = 0) -> list[dict[str, Any]]:
    """Mean time in FOV (%) and scale error (/ d_0) of ``policy`` per team size of ``cfg`` (a
    StudyConfig: ``team_sizes``, ``team_random``, ``horizon``), one row per (N, episode)."""
    from enclose_env.core import EncloseCore
    from enclose_env.rollout import rollout

    from agents.study.bank import bank_entries

    small = cfg.replace(n_random=cfg.team_random, stress=False)
    rows: list[dict[str, Any]] = []
    for n in cfg.team_sizes:
        base = EnvConfig(n_robots=int(n), terminate_on_collision=False, preview_steps=int(preview_steps))
        for g in bank_entries(small, folder):
            core = EncloseCore(base.replace(**g["env"]), len(g["seeds"]))
            res = rollout(core, policy, list(g["seeds"]))
            for b, s in enumerate(res.summarize()):
                rows.append({"n_robots": int(n), "entry": g["entries"][b], "time_in_fov": float(s["time_in_fov_mean"]),
                             "scale_error": float(s["scale_error_rel_mean_overall"])})
    return rows


def team_size_table(results: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """policy -> str(N) -> {time_in_fov, scale_error, runs}: means over the units' seeds and episodes
    (units without team rows are skipped)."""
    acc: dict[str, dict[int, list[dict[str, Any]]]] = {}
    for r in results:
        for row in r.get("team_size") or []:
            acc.setdefault(r["spec"]["policy"], {}).setdefault(int(row["n_robots"]), []).append(row)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, per_n in acc.items():
        out[name] = {str(n): {"time_in_fov": float(np.mean([x["time_in_fov"] for x in rows])),
                              "scale_error": float(np.mean([x["scale_error"] for x in rows])),
                              "episodes": len(rows)} for n, rows in sorted(per_n.items())}
    return out


def team_size_goals(table: dict[str, dict[str, dict[str, float]]]) -> list[dict[str, Any]]:
    """One goal per learner: within TEAM_TOLERANCE points of TEAM_EXPERT at every N (its worst gap)."""
    if TEAM_EXPERT not in table:
        return []
    ref = table[TEAM_EXPERT]
    out = []
    for name, per_n in table.items():
        if name == TEAM_EXPERT or ":" in name:
            continue
        gaps = [ref[n]["time_in_fov"] - v["time_in_fov"] for n, v in per_n.items() if n in ref]
        if not gaps:
            continue
        worst = max(gaps)
        ok = worst <= TEAM_TOLERANCE
        out.append({"goal": f"team size: {name} within {TEAM_TOLERANCE} points of {TEAM_EXPERT} at every N "
                            f"({', '.join(per_n)})", "value": worst, "limit": TEAM_TOLERANCE, "met": bool(ok),
                    "missed_by": 0.0 if ok else worst - TEAM_TOLERANCE})
    return out


def plot_team_size(table: dict[str, dict[str, dict[str, float]]], path: Path) -> None:
    """Time in FOV against N per policy (the expert dashed)."""
    from enclose_env.viz import plotstyle as ps

    with ps.style():
        fig = ps.figure(height=2.6)
        ax = fig.subplots()
        for k, (name, per_n) in enumerate(sorted(table.items(), key=lambda x: x[0] != TEAM_EXPERT)):
            ns = [int(n) for n in per_n]
            vals = [per_n[n]["time_in_fov"] for n in per_n]
            style = {"ls": "--", "color": "#555555", "marker": "s"} if name == TEAM_EXPERT else {"marker": "o"}
            ax.plot(ns, vals, label=name, ms=3.5, lw=1.2, **style)
        ax.set_xlabel(ps.label("team size N"))
        ax.set_ylabel(ps.label("time in FOV, mean", "%"))
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", ncol=2)
        ps.save_figure(fig, path)
