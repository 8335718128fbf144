"""The study's outputs: ``summary.json``, ``report.md``, the plots (time in FOV with CIs per
condition, a performance profile, the trajectories of the best and worst episodes) and one HTML
player per policy (``enclose view``'s page, written by :func:`agents.evaluation.evaluate.write_episode_pages`)
for its paper-scenario episode (nominal condition, its first training seed) and for its worst
episode (lowest time in FOV over every seed, episode and condition)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import write_text_atomic

from agents.study.learners import FILTERED, LEARNER_SPECS
from agents.study.stats import iqm_ci, performance_profile

METRICS = ("scale_error", "angle_error_deg", "effort", "collision_steps", "lost_events", "recovery_s")
#: learners with neither preview nor an expert inside them (a residual learner runs its expert)
NO_PREVIEW_LEARNERS = tuple(name for name, spec in LEARNER_SPECS.items()
                            if not spec.get("preview") and "residual" not in (spec.get("hp") or {}))
#: the residual learner whose goal is to beat every expert (with the filter)
RESIDUAL_LEARNER = "ppo-residual-filter"


def _scores(results: list[dict[str, Any]], policy: str, cond: str, key: str = "time_in_fov") -> np.ndarray:
    """(runs, tasks) matrix of ``key`` for ``policy`` under ``cond`` (tasks in bank order)."""
    rows = []
    for r in results:
        if r["spec"]["policy"] == policy:
            rows.append([e[key] for e in r["episodes"] if e["condition"] == cond])
    return np.asarray(rows, dtype=float)


def summarize_study(cfg, results: list[dict[str, Any]], bank: dict[str, Any], wall_s: float = 0.0,
                    not_run: dict[str, str] | None = None, pending: list[str] | None = None) -> dict[str, Any]:
    """The study's summary; ``bank``: ``{"bank_id", "bank_version", "entries"}`` of the bank used;
    ``not_run``: policy -> why its units were not run (a missing extra); ``pending``: ids of the
    units not run yet (the study was stopped part way, or only its report was asked for)."""
    policies: dict[str, Any] = {}
    for r in results:
        sp = r["spec"]
        policies.setdefault(sp["policy"], {"kind": sp["kind"], "runs": 0, "fallbacks": 0})
        policies[sp["policy"]]["runs"] += 1
        policies[sp["policy"]]["fallbacks"] += int(r.get("fallbacks", 0))
    entries = [e for r in results[:1] for e in r["episodes"] if e["condition"] == cfg.conditions[0]]
    for name, p in policies.items():
        p["conditions"] = {}
        for cond in cfg.conditions:
            s = _scores(results, name, cond)
            point, lo, hi = iqm_ci(s)
            d: dict[str, Any] = {"time_in_fov_iqm": point, "ci_low": lo, "ci_high": hi,
                                 "time_in_fov_mean": float(s.mean()), "time_in_fov_worst": float(s.min())}
            paper = [j for j, e in enumerate(entries) if e["entry"] == "paper"]
            if paper:
                d["paper_time_in_fov_min"] = float(s[:, paper[0]].min())
            for m in METRICS:
                d[m] = float(_scores(results, name, cond, m).mean())
            p["conditions"][cond] = d
    timing = {r["spec"]["id"]: r.get("timing", {}) for r in results}
    from agents.study.team import team_size_goals, team_size_table

    team = team_size_table(results)
    return {
        "bank_id": bank["bank_id"],
        "bank_version": bank["bank_version"],
        "bank": {"entries": list(bank["entries"]), "conditions": list(cfg.conditions), "horizon": cfg.horizon},
        "config": cfg.to_dict(),
        "wall_s": wall_s,
        "policies": policies,
        "not_run": dict(not_run or {}),
        "pending_units": list(pending or []),
        "timing": timing,
        "team_size": team,
        "goals": goals(policies, timing) + team_size_goals(team),
    }


def _best(policies, names, cond, key="time_in_fov_iqm"):
    cand = [(policies[n]["conditions"][cond][key], n) for n in names if n in policies]
    return max(cand) if cand else (None, None)


def goals(policies: dict[str, Any], timing: dict[str, Any]) -> list[dict[str, Any]]:
    """Each goal of the study: met or missed, and by how much."""
    out: list[dict[str, Any]] = []
    # the experts the goals name: the planner's own (an expert through the safety filter is a row of
    # its own, compared with the residual learner below)
    experts = [n for n, p in policies.items() if p["kind"] == "expert" and not n.endswith(FILTERED)]
    filtered = [n for n, p in policies.items() if p["kind"] == "expert" and n.endswith(FILTERED)]
    learners = [n for n, p in policies.items() if p["kind"] == "learner"]
    if "ppo-preview" in policies:
        c = policies["ppo-preview"]["conditions"]["nominal"]
        vals = [("paper time in FOV (worst seed) = 100 %", c.get("paper_time_in_fov_min", float("nan")), 100.0, ">="),
                ("bank IQM >= 99.9 %", c["time_in_fov_iqm"], 99.9, ">="),
                ("scale error <= 5 % of d_0", 100 * c["scale_error"], 5.0, "<=")]
        for what, v, lim, op in vals:
            ok = v >= lim if op == ">=" else v <= lim
            out.append({"goal": f"preview policy: {what}", "value": v, "limit": lim, "met": bool(ok),
                        "missed_by": 0.0 if ok else abs(v - lim)})
    online = [n for n in experts if n.startswith("online:")]
    best_e, e_name = _best(policies, online, "nominal")
    best_l, l_name = _best(policies, NO_PREVIEW_LEARNERS, "nominal")
    if best_e is not None and best_l is not None:
        lo = policies[l_name]["conditions"]["nominal"]["ci_low"]
        ok = best_l >= best_e and lo >= best_e
        out.append({"goal": f"best learner without preview ({l_name}) IQM and CI low >= best online expert ({e_name})",
                    "value": lo, "limit": best_e, "met": bool(ok), "missed_by": 0.0 if ok else best_e - min(lo, best_l)})
    for cond in ("noise", "latency"):
        if best_l is None or cond not in policies[l_name]["conditions"]:
            continue
        w = policies[l_name]["conditions"][cond]["time_in_fov_worst"]
        out.append({"goal": f"{cond}: best learner without preview ({l_name}) worst episode >= 95 %", "value": w,
                    "limit": 95.0, "met": bool(w >= 95.0), "missed_by": max(0.0, 95.0 - w)})
    if RESIDUAL_LEARNER in policies and experts:
        conds = policies[RESIDUAL_LEARNER]["conditions"]
        for cond in conds:
            for key, what in (("time_in_fov_iqm", "IQM"), ("time_in_fov_worst", "worst episode")):
                ev, en = _best(policies, experts, cond, key)
                rv = conds[cond][key]
                # strictly above an expert below 100 %, equal to one at 100 %
                ok = rv > ev if ev < 100.0 else rv >= 100.0
                out.append({"goal": f"{cond}: {RESIDUAL_LEARNER} {what} beats the best expert's ({en})", "value": rv,
                            "limit": ev, "met": bool(ok), "missed_by": 0.0 if ok else ev - rv})
        for cond in conds if filtered else ():  # what learning adds to the filter: >= the expert through it
            for key, what in (("time_in_fov_iqm", "IQM"), ("time_in_fov_worst", "worst episode")):
                fv, fn = _best(policies, filtered, cond, key)
                rv = conds[cond][key]
                out.append({"goal": f"{cond}: {RESIDUAL_LEARNER} {what} >= the best filtered expert's ({fn})",
                            "value": rv, "limit": fv, "met": bool(rv >= fv), "missed_by": max(0.0, fv - rv)})
    for cond in ("noise", "latency"):
        if not experts or not learners or cond not in policies[experts[0]]["conditions"]:
            continue
        le, ln = _best(policies, learners, cond, "time_in_fov_worst")
        ee, en = _best(policies, experts, cond, "time_in_fov_worst")
        ok = le > ee
        out.append({"goal": f"{cond}: best learned worst episode ({ln}) > best expert's ({en})", "value": le,
                    "limit": ee, "met": bool(ok), "missed_by": 0.0 if ok else ee - le})
    if "ppo-scratch" in policies:
        c = policies["ppo-scratch"]["conditions"]["nominal"]
        for what, v, lim, ok in (("time in FOV (mean) >= 99 %", c["time_in_fov_mean"], 99.0, c["time_in_fov_mean"] >= 99),
                                 ("scale error <= 20 % of d_0", 100 * c["scale_error"], 20.0, c["scale_error"] <= 0.2)):
            out.append({"goal": f"from scratch: {what}", "value": v, "limit": lim, "met": bool(ok),
                        "missed_by": 0.0 if ok else abs(v - lim)})
    walls = [t.get("learn_wall_s", 0.0) + t.get("warm_start_s", 0.0) for t in timing.values() if "learn_wall_s" in t]
    # BenchMARL does not time its env apart from its sampler: those runs have no env fraction
    fracs = [t["env_fraction"] for t in timing.values() if "env_fraction" in t]
    if walls:
        out.append({"goal": "each training run <= 20 min wall", "value": max(walls), "limit": 1200.0,
                    "met": max(walls) <= 1200.0, "missed_by": max(0.0, max(walls) - 1200.0)})
    if fracs:
        out.append({"goal": "env time <= 10 % of training time (SB3 runs)", "value": max(fracs), "limit": 0.10,
                    "met": max(fracs) <= 0.10, "missed_by": max(0.0, max(fracs) - 0.10)})
    return out


# ---------------------------------------------------------------------------------------- plots
def _plot_ci(summary: dict[str, Any], path: Path) -> None:
    from enclose_env.viz import plotstyle as ps

    conds = summary["bank"]["conditions"]
    names = list(summary["policies"])
    with ps.style():
        fig = ps.figure(height=0.9 + 0.22 * len(names))
        axes = fig.subplots(1, len(conds), sharey=True, squeeze=False)[0]
        for ax, cond in zip(axes, conds, strict=True):
            for k, n in enumerate(names):
                c = summary["policies"][n]["conditions"][cond]
                col = "#0072B2" if summary["policies"][n]["kind"] == "learner" else "#555555"
                ax.errorbar([c["time_in_fov_iqm"]], [k], xerr=[[c["time_in_fov_iqm"] - c["ci_low"]],
                                                               [c["ci_high"] - c["time_in_fov_iqm"]]],
                            fmt="o", color=col, capsize=2, ms=4)
            ax.set_title(cond)
            ax.set_xlabel("time in FOV, IQM (%)")
            ax.grid(axis="x", alpha=0.3)
        axes[0].set_yticks(range(len(names)), names)
        axes[0].invert_yaxis()
        ps.save_figure(fig, path)


def _plot_profile(results, summary, path: Path) -> None:
    from enclose_env.viz import plotstyle as ps

    conds = summary["bank"]["conditions"]
    taus = np.linspace(0, 100, 201)
    with ps.style():
        fig = ps.figure(height=2.8)
        axes = fig.subplots(1, len(conds), sharey=True, squeeze=False)[0]
        for ax, cond in zip(axes, conds, strict=True):
            for k, n in enumerate(summary["policies"]):
                prof = performance_profile(_scores(results, n, cond), taus)
                ls = "-" if summary["policies"][n]["kind"] == "learner" else "--"
                ax.plot(taus, prof, ls, lw=1.2, label=n, color=f"C{k % 10}")
            ax.set_title(cond)
            ax.set_xlabel(r"threshold $\tau$, time in FOV (%)")
            ax.set_xlim(50, 100)
        axes[0].set_ylabel(r"fraction of episodes > $\tau$")
        h, lab = axes[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="outside right center", frameon=False, fontsize=7)
        ps.save_figure(fig, path)


def _plot_trajectories(results, summary, path: Path) -> str | None:
    from enclose_env.viz import plotstyle as ps

    learners = [n for n, p in summary["policies"].items() if p["kind"] == "learner"] or list(summary["policies"])
    best = max(learners, key=lambda n: summary["policies"][n]["conditions"]["nominal"]["time_in_fov_iqm"])
    eps = [(e["time_in_fov"], e["entry"], r) for r in results if r["spec"]["policy"] == best
           for e in r["episodes"] if e["condition"] == "nominal"]
    if not eps:
        return None
    lo, hi = min(eps, key=lambda x: x[0]), max(eps, key=lambda x: x[0])
    with ps.style():
        fig = ps.figure(height=3.2)
        axes = fig.subplots(1, 2)
        for ax, (score, entry, r), what in zip(axes, (hi, lo), ("best", "worst"), strict=True):
            xy = np.asarray(r["paths"]["nominal"][entry])  # (T, N + 1, 2)
            n = xy.shape[1] - 1
            for i in range(n):
                ax.plot(xy[:, i, 0], xy[:, i, 1], color=ps.robot_color(i + 1), lw=0.9)
            ax.plot(xy[:, n, 0], xy[:, n, 1], color=ps.TARGET_COLOR, lw=1.6)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{what}: {entry}, seed {r['spec']['seed']}, {score:.1f} % in FOV", fontsize=8)
            ax.set_xlabel(ps.label("x", "m") if hasattr(ps, "label") else "x (m)")
            ax.set_ylabel("y (m)")
        ps.robot_key(fig, n)
        ps.save_figure(fig, path)
    return best


def _episode_pages(results: list[dict[str, Any]], out: Path) -> list[tuple[str, str, str]]:
    """The HTML players: per policy its first run's paper episode and its worst episode."""
    from enclose_env.io.episode import load_episode

    from agents.evaluation.evaluate import write_episode_pages

    pages: dict[str, dict[str, Any]] = {}
    for r in sorted(results, key=lambda r: int(r["spec"]["seed"])):
        kept, unit = r.get("kept") or {}, out / "units" / r["spec"]["id"]
        p = pages.setdefault(r["spec"]["policy"], {})
        if "paper" in kept and "paper" not in p:
            p["paper"] = load_episode(unit / kept["paper"]["file"])
        w = kept.get("worst")
        if w and ("worst" not in p or w["time_in_fov"] < p["worst_value"]):
            name = f"{w['entry']}, {w['condition']}"
            if r["spec"]["kind"] == "learner":
                name += f", training seed {r['spec']['seed']}"
            p.update(worst=load_episode(unit / w["file"]), worst_value=float(w["time_in_fov"]), worst_name=name)
    return write_episode_pages({k: v for k, v in pages.items() if v}, out)


def write_study_report(cfg, results: list[dict[str, Any]], outdir: str | os.PathLike, bank: dict[str, Any],
                       wall_s: float = 0.0, not_run: dict[str, str] | None = None, html: bool = True,
                       pending: list[str] | None = None) -> Path:
    """Write summary.json, report.md, plots/ and (``html``) episodes/ into ``outdir``."""
    out = Path(outdir)
    summary = summarize_study(cfg, results, bank, wall_s, not_run, pending)
    if not results:
        write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
        write_text_atomic(out / "report.md", _markdown(summary, None, []))
        return out / "report.md"
    plots = out / "plots"
    _plot_ci(summary, plots / "time_in_fov_ci.png")
    _plot_profile(results, summary, plots / "performance_profile.png")
    best = _plot_trajectories(results, summary, plots / "trajectories.png")
    summary["plots"] = ["plots/time_in_fov_ci.png", "plots/performance_profile.png", "plots/trajectories.png"]
    if summary.get("team_size"):
        from agents.study.team import plot_team_size

        plot_team_size(summary["team_size"], plots / "team_size.png")
        summary["plots"].append("plots/team_size.png")
    links = _episode_pages(results, out) if html else []
    summary["episode_pages"] = [{"policy": p, "episode": lab, "file": f} for p, lab, f in links]
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
    write_text_atomic(out / "report.md", _markdown(summary, best, links))
    return out / "report.md"


def _markdown(s: dict[str, Any], best: str | None, links: list[tuple[str, str, str]]) -> str:
    from agents.evaluation.evaluate import episode_links_markdown

    c = s["config"]
    L = ["# Learned vs planned: the study", "",
         f"Bank `{s['bank_id']}` version {s['bank_version']}: {len(s['bank']['entries'])} episodes "
         f"({', '.join(e for e in s['bank']['entries'] if not e.startswith('random_'))} and "
         f"{c['n_random']} held-out random targets), {c['horizon']} steps each, camera sensing, under "
         f"{', '.join(s['bank']['conditions'])}.",
         f"Learners: {c['seeds']} training seeds each ({c['recurrent_seeds']} for recurrent-ppo, whose LSTM "
         f"updates cost most), {c['timesteps']} time steps per PPO run (ppo-scratch "
         f"{c['scratch_timesteps']}), {c['recurrent_timesteps']} per recurrent run. Study wall time of this invocation: {s['wall_s']:.0f} s.", "",
         "Time in FOV: IQM over seeds x episodes with its 95 % stratified bootstrap CI; other metrics are means.", ""]
    hdr = ("| policy | runs | condition | IQM % | 95 % CI | mean % | worst % | scale err / d_0 | angle err (deg) | "
           "effort | collision steps | lost events | recovery (s) |")
    L += [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for n, p in s["policies"].items():
        for cond, d in p["conditions"].items():
            L.append(f"| {n} | {p['runs']} | {cond} | {d['time_in_fov_iqm']:.2f} | [{d['ci_low']:.2f}, {d['ci_high']:.2f}] | "
                     f"{d['time_in_fov_mean']:.2f} | {d['time_in_fov_worst']:.2f} | {d['scale_error']:.3f} | "
                     f"{d['angle_error_deg']:.2f} | {d['effort']:.3f} | {d['collision_steps']:.1f} | "
                     f"{d['lost_events']:.1f} | {d['recovery_s']:.2f} |")
    for n, why in s.get("not_run", {}).items():
        L += ["", f"Not run: {n}. {why}."]
    if s.get("pending_units"):
        L += ["", f"**Partial study**: {len(s['pending_units'])} unit(s) not run yet "
              f"({', '.join(s['pending_units'])}); the runs column says how many seeds each learner has. "
              "Rerunning the same command runs them and rewrites this report."]
    fb = [f"{n} ({p['fallbacks']})" for n, p in s["policies"].items() if p["fallbacks"]]
    if fb:
        L += ["", "Experts that followed the rigid formation where their plan was infeasible (episodes, all conditions): "
              + ", ".join(fb) + "."]
    L += ["", "## Goals", "", "| goal | value | limit | met | missed by |", "|---|---|---|---|---|"]
    for g in s["goals"]:
        L.append(f"| {g['goal']} | {g['value']:.4g} | {g['limit']:.4g} | {'yes' if g['met'] else 'no'} | "
                 f"{g['missed_by']:.4g} |")
    if any(not g["met"] for g in s["goals"]):
        L += ["", "Where a goal is missed, what was tried to meet it (each learner's settings, one change at a "
              "time, with the figures measured) is in the documentation, docs/agents.md, \"Learner settings: "
              "what was tried\"."]
    team = s.get("team_size") or {}
    if team:
        sizes = sorted({int(n) for per_n in team.values() for n in per_n})
        L += ["", "## Team size", "",
              "Trained at N = 5, evaluated at each N (paper scenario and the first random targets of the bank, "
              "nominal): mean time in FOV %, scale error / d_0 in brackets.", "",
              "| policy | " + " | ".join(f"N = {n}" for n in sizes) + " |", "|---|" + "---|" * len(sizes)]
        for name, per_n in team.items():
            cells = [f"{per_n[str(n)]['time_in_fov']:.2f} ({per_n[str(n)]['scale_error']:.3f})" if str(n) in per_n else "-"
                     for n in sizes]
            L.append(f"| {name} | " + " | ".join(cells) + " |")
        L += ["", "![time in FOV against team size](plots/team_size.png)"]
    L += ["", "## Training time", "", "| unit | learn wall (s) | warm start (s) | env fraction |", "|---|---|---|---|"]
    for u, t in s["timing"].items():
        if "learn_wall_s" in t:
            L.append(f"| {u} | {t['learn_wall_s']:.1f} | {t.get('warm_start_s', 0.0):.1f} | {t.get('env_fraction', 0):.3f} |")
    if not s["policies"]:
        return "\n".join(L + [""])
    L += [""] + episode_links_markdown(links)
    L += ["![time in FOV with CIs](plots/time_in_fov_ci.png)", "",
          "![performance profile](plots/performance_profile.png)", "",
          f"Best and worst nominal episodes of {best}:", "", "![trajectories](plots/trajectories.png)", ""]
    return "\n".join(L)
