"""Evaluation of any ``predict()`` policy (SB3 models, experts, feed-forward plans) on one fixed bank
of episodes, against the planned references of the paper's strategies.

The bank (:class:`EvalBank`) is the paper scenario (the paper's ellipse, N = 5,
beta = 30 deg, d_0 = 5 m, 200 s) plus ``n_random`` seeded smooth random targets whose seeds
(``EVAL_SEED_BASE + 10000 * seed + j``) are disjoint from every training seed (training seeds are
checked to stay below ``agents.sb3.train.TRAIN_SEED_LIMIT``). Every policy starts from identical initial
conditions (the core's reset for those seeds); the random targets run through one batched
``EncloseCore(B = n_random)`` per policy, the paper scenario through a B = 1 core.

Metrics per episode come from :func:`enclose_env.metrics.summarize` (definitions there): time-in-FOV
per robot and overall, the minimum FOV margin, scale error |d_i - d_0i| / d_0i and angle error
|theta_i - theta_0i| against the desired formation, control effort and smoothness, peak speeds,
collisions; plus the episode return of the env's reward.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.safe_load import json_loads, load_yaml, read_zip_member
from enclose_env.util.atomic import atomic_path
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout

from agents.evaluation.plots import draw_report_figures
from agents.seeds import EVAL_SEED_BASE


#: the per-episode columns of episodes.csv (besides policy, group, episode, seed and per-robot FOV)
METRIC_COLUMNS = (
    "time_in_fov_mean",
    "time_all_in_fov",
    "min_fov_margin_deg_overall",
    "scale_error_rel_mean_overall",
    "scale_error_mean_overall",
    "angle_error_mean_deg_overall",
    "control_effort_overall",
    "smoothness_overall",
    "peak_v_overall",
    "peak_omega_deg_overall",
    "collision_steps_overall",
    "return",
)


class ModelPolicy:
    """An SB3 model behind the policy protocol of :mod:`baselines.policies` (``reset`` is a no-op:
    the learned policy is a function of the observation)."""

    def __init__(self, model, deterministic: bool = True):
        self.model = model
        self.deterministic = deterministic

    def reset(self, core: EncloseCore, env_mask=None) -> None:
        return None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool | None = None):
        det = self.deterministic if deterministic is None else deterministic
        act, state = self.model.predict(np.asarray(observation, dtype=np.float32), state, episode_start, det)
        return np.clip(np.asarray(act, dtype=np.float32), -1.0, 1.0), state


def _algo_of_zip(path: Path) -> str:
    """'ppo' or 'sac', from the run's config.yml next to the model or the zip's policy class (both
    read as plain YAML / JSON text: nothing is unpickled)."""
    cfg = path.parent / "config.yml"
    if cfg.exists():
        algo = (load_yaml(cfg, "run config") or {}).get("algo")
        if algo in ("ppo", "sac"):
            return algo
    with zipfile.ZipFile(path) as zf:
        data = json_loads(read_zip_member(zf, "data", f"SB3 zip {str(path)!r}"), f"SB3 zip {str(path)!r} data")
    cls = str(data.get("policy_class", {}).get(":serialized:", "")) + json.dumps(data.get("policy_class", ""))
    return "sac" if "SACPolicy" in cls or "sac" in cls.lower() else "ppo"


def load_model_policy(
    path: str | os.PathLike,
    algo: str | None = None,
    device: str = "cpu",
    deterministic: bool = True,
    trust_pickle: bool = False,
    **_: Any,
):
    """Load a trained model as a protocol policy.

    ``path``: a ``.safetensors`` file of ours (:mod:`agents.models.format`, read without unpickling),
    a run directory (its ``model.safetensors``), or an SB3 ``.zip``, which is refused unless
    ``trust_pickle=True`` (loading one can run code from the file; it then warns).
    """
    from agents.models.format import SUFFIX, load_policy, load_sb3_zip

    p = Path(path)
    if p.is_dir():  # a run directory: ours, or (refused unless trusted) an older run's SB3 zip
        p = p / f"model{SUFFIX}" if (p / f"model{SUFFIX}").is_file() or not (p / "model.zip").is_file() else p / "model.zip"
    if not p.exists():
        raise FileNotFoundError(f"policy = {str(path)!r}: no such model file")
    if p.suffix == SUFFIX:
        from agents.models.format import read_description
        from agents.sb3.residual import wrap_loaded_policy

        loaded = load_policy(p, device=device, deterministic=deterministic)
        # a residual or filtered model is the policy it was trained as (expert + residual, filter)
        return wrap_loaded_policy(loaded, (read_description(p).get("training") or {}).get("config"))
    if p.suffix != ".zip":
        raise ValueError(f"policy = {str(path)!r} is neither a {SUFFIX} model file nor an SB3 .zip")
    if not trust_pickle:  # refuse before reading anything from the zip
        load_sb3_zip(p, "ppo", trust_pickle=False)
    algo = algo or _algo_of_zip(p)
    return ModelPolicy(load_sb3_zip(p, algo, trust_pickle=True, device=device), deterministic=deterministic)


# ---------------------------------------------------------------------------------------- the bank
@dataclass(frozen=True)
class EvalBank:
    """The fixed set of evaluation episodes: the paper scenario and ``n_random`` random targets.

    ``config``: the base env configuration (default ``EnvConfig()``, the paper's settings; its
    ``target`` is replaced per group). ``horizon`` overrides its steps per episode.
    ``terminate_on_collision`` is forced off so that every policy runs the whole episode.
    """

    n_random: int = 20
    seed: int = 0
    horizon: int | None = None
    include_paper: bool = True
    config: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self):
        if isinstance(self.n_random, bool) or not isinstance(self.n_random, (int, np.integer)) or self.n_random < 0:
            raise ValueError(f"n_random = {self.n_random!r} is outside the allowed range [0, inf)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 100_000:
            raise ValueError(f"seed = {self.seed!r} is outside the allowed range [0, 100000)")
        if self.n_random > 10_000:
            raise ValueError(f"n_random = {self.n_random!r} is outside the allowed range [0, 10000]")
        if not self.include_paper and self.n_random == 0:
            raise ValueError("the bank is empty: include_paper = False and n_random = 0")

    def groups(self) -> list[tuple[str, EnvConfig, list[int]]]:
        """(group name, config, seeds per env) for each batched group of the bank."""
        base = self.config.replace(terminate_on_collision=False)
        if self.horizon is not None:
            base = base.replace(horizon=int(self.horizon))
        out = []
        if self.include_paper:
            out.append(("paper", base.replace(target="paper-ellipse"), [EVAL_SEED_BASE - 1 - self.seed]))
        if self.n_random:
            s0 = EVAL_SEED_BASE + 10_000 * self.seed
            out.append(("random", base.replace(target="random"), [s0 + j for j in range(self.n_random)]))
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "n_random": self.n_random,
            "seed": self.seed,
            "include_paper": self.include_paper,
            "random_seeds": next((g[2] for g in self.groups() if g[0] == "random"), []),
            "horizon": self.groups()[0][1].horizon,
            "dt": self.config.dt,
        }


@dataclass
class EvalResult:
    """Metrics per policy and episode, and the recorded arrays of the paper scenario (for plots)."""

    bank: EvalBank
    episodes: list[dict[str, Any]]  # one row per (policy, episode)
    paper: dict[str, dict[str, np.ndarray]]  # policy -> arrays of the paper episode
    plans: dict[str, dict[str, np.ndarray]]  # strategy -> planned x, y, d, theta (T, N) on the paper scenario
    target_xy: np.ndarray | None = None  # (T, 2) paper scenario target path
    policy_plan: dict[str, str] = field(default_factory=dict)  # policy -> name of its own plan, if any
    fallbacks: dict[str, int] = field(default_factory=dict)  # expert -> episodes planned by its fallback
    # policy -> {"paper": Episode, "worst": Episode} for the HTML players; "paper_plan": policy -> PlanTrack
    pages: dict[str, dict[str, Any]] = field(default_factory=dict)
    paper_plan: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> list[dict[str, Any]]:
        """Per policy: mean over the whole bank, over the random targets and on the paper scenario."""
        out = []
        for pol in dict.fromkeys(r["policy"] for r in self.episodes):
            rows = [r for r in self.episodes if r["policy"] == pol]
            for scope, sel in (
                ("bank", rows),
                ("random", [r for r in rows if r["group"] == "random"]),
                ("paper", [r for r in rows if r["group"] == "paper"]),
            ):
                if not sel:
                    continue
                d: dict[str, Any] = {"policy": pol, "scope": scope, "episodes": len(sel)}
                for c in METRIC_COLUMNS:
                    vals = np.array([r[c] for r in sel], dtype=float)
                    agg = {
                        "min_fov_margin_deg_overall": np.min,
                        "peak_v_overall": np.max,
                        "peak_omega_deg_overall": np.max,
                        "collision_steps_overall": np.sum,
                    }.get(c, np.mean)
                    d[c] = float(agg(vals))
                d["worst_time_in_fov"] = float(min(r["time_in_fov_mean"] for r in sel))
                n = len(sel[0]["time_in_fov"])
                d["time_in_fov"] = [float(np.mean([r["time_in_fov"][i] for r in sel])) for i in range(n)]
                out.append(d)
        return out


def _rollout(
    policy: Any, cfg: EnvConfig, seeds: list[int]
) -> tuple[list[dict[str, Any]], dict[str, np.ndarray], EncloseCore]:
    rows, arrays, core, _ = _rollout_kept(policy, cfg, seeds)
    return rows, arrays, core


def _rollout_kept(
    policy: Any, cfg: EnvConfig, seeds: list[int]
) -> tuple[list[dict[str, Any]], dict[str, np.ndarray], EncloseCore, Any]:
    """:func:`_rollout` and the Rollout itself (for the episodes kept as HTML players)."""
    res = rollout(EncloseCore(cfg, len(seeds)), policy, list(seeds))
    arrays = dict(res.arrays)
    arrays["target_xy"] = arrays.pop("target")[..., :2]  # (T, B, 2)
    del arrays["reward"]  # the return below is what the report keeps
    rows = res.summarize()
    for b, r in enumerate(rows):
        r["return"] = float(res.returns[b])
    return rows, arrays, res.core, res


def evaluate_policies(policies: Mapping[str, Any], bank: EvalBank | None = None, progress: bool = False) -> EvalResult:
    """Roll every policy out on ``bank`` (default: paper scenario + 20 random targets).

    ``policies``: name -> object with ``predict(obs (B*N, OBS_DIM)) -> (actions, state)`` and optionally
    ``reset(core, env_mask)``. Policies that carry plans (``.plans``, the experts) also give the planned
    references the plots compare the learned formation with.
    """
    if not policies:
        raise ValueError("policies is empty: give at least one policy")
    bank = bank if bank is not None else EvalBank()
    groups = bank.groups()
    from enclose_env.util.progress import progress_bar

    episodes: list[dict[str, Any]] = []
    paper: dict[str, dict[str, np.ndarray]] = {}
    plans: dict[str, dict[str, np.ndarray]] = {}
    policy_plan: dict[str, str] = {}
    pages: dict[str, dict[str, Any]] = {}
    paper_plan: dict[str, Any] = {}
    target_xy = None
    bar = progress_bar(len(policies) * len(groups), "evaluate", "rollout", enabled=progress)
    for name, pol in policies.items():
        for gname, cfg, seeds in groups:
            rows, arrays, core, res = _rollout_kept(pol, cfg, seeds)
            _keep_pages(pages.setdefault(name, {}), res, rows, name, gname, seeds)
            for b, r in enumerate(rows):
                ep = "paper" if gname == "paper" else f"random_{b:02d}"
                row = {"policy": name, "group": gname, "episode": ep, "seed": int(seeds[b])}
                row.update({c: r[c] for c in METRIC_COLUMNS})
                row["time_in_fov"] = r["time_in_fov"]
                row["fov_violation_intervals"] = r["fov_violation_intervals"]
                episodes.append(row)
            if gname == "paper":
                paper[name] = {k: v[:, 0] for k, v in arrays.items() if isinstance(v, np.ndarray) and v.ndim >= 2}
                paper[name]["times"] = arrays["times"]
                target_xy = arrays["target_xy"][:, 0]
                pl = getattr(pol, "plans", None)
                if pl and pl[0] is not None:
                    strategy = str(getattr(pl[0], "strategy", name))
                    policy_plan[name] = strategy
                    if strategy not in plans:
                        t = arrays["times"]
                        ref = pl[0].references(core.target_motion(0), t)
                        f = pl[0].formation(t)
                        N = core.N
                        plans[strategy] = {
                            "x": np.asarray(ref.x),
                            "y": np.asarray(ref.y),
                            "d": np.broadcast_to(np.asarray(f.d, float), (t.size, N)).copy(),
                            "theta": np.broadcast_to(np.asarray(f.theta, float), (t.size, N)).copy(),
                        }
                    paper_plan[name] = _plan_track(strategy, pl[0], core, arrays["times"])
            bar.update(1)
    bar.close()
    fallbacks = {n: int(p.fallbacks) for n, p in policies.items() if getattr(p, "fallbacks", 0)}
    return EvalResult(bank, episodes, paper, plans, target_xy, policy_plan, fallbacks, pages, paper_plan)


def _keep_pages(kept: dict[str, Any], res: Any, rows: list[dict[str, Any]], policy: str, group: str,
                seeds: list[int]) -> None:
    """Keep, as episode-file content, the paper episode and the policy's worst episode so far."""
    from enclose_env.io.episode import Episode, episode_arrays, episode_meta

    def ep(b: int) -> Episode:
        return Episode(episode_arrays(res, b), episode_meta(res, b, policy=policy, seed=int(seeds[b])))

    if group == "paper":
        kept["paper"] = ep(0)
    b = int(np.argmin([r["time_in_fov_mean"] for r in rows]))
    if "worst" not in kept or rows[b]["time_in_fov_mean"] < kept["worst_value"]:
        kept.update(worst=ep(b), worst_value=float(rows[b]["time_in_fov_mean"]),
                    worst_name="paper" if group == "paper" else f"random_{b:02d}")


def _plan_track(strategy: str, plan: Any, core: EncloseCore, t: np.ndarray) -> Any:
    from enclose_env.io.plan_file import PlanTrack

    ref = plan.references(core.target_motion(0), t)
    f = plan.formation(t)
    shape = (t.size, core.N)
    return PlanTrack(strategy, {"t": np.asarray(t, float), "ref_pose": np.asarray(ref.pose),
                                "d": np.broadcast_to(np.asarray(f.d, float), shape),
                                "theta": np.broadcast_to(np.asarray(f.theta, float), shape),
                                "bearing": np.asarray(ref.bearing)}, {"strategy": strategy})


def _write_pages(result: EvalResult, out: Path) -> list[tuple[str, str, str]]:
    return write_episode_pages(result.pages, out, result.paper_plan)


def write_episode_pages(pages: Mapping[str, Mapping[str, Any]], out: Path,
                        paper_plan: Mapping[str, Any] | None = None) -> list[tuple[str, str, str]]:
    """One HTML player per policy for the paper scenario and for its worst episode, under
    ``out/episodes/``: (policy, what, file relative to ``out``). ``pages``: policy -> {"paper":
    Episode, "worst": Episode, "worst_name": str, "worst_value": time in FOV %}; ``paper_plan``:
    policy -> PlanTrack drawn on its paper-scenario page."""
    import re

    from enclose_env.viz.html_view import write_episode_html

    paper_plan = paper_plan or {}
    links = []
    for pol, kept in pages.items():
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", pol)
        for what in ("paper", "worst"):
            if what not in kept:
                continue
            rel = f"episodes/{stem}-{what}.html"
            plans = [paper_plan[pol]] if pol in paper_plan and (what == "paper" or kept["worst_name"] == "paper") else []
            label = "paper scenario" if what == "paper" else f"worst episode ({kept['worst_name']}, {kept['worst_value']:.2f} % in FOV)"
            write_episode_html(out / rel, kept[what], plans, title=f"{pol}: {label}")
            links.append((pol, label, rel))
    return links


def episode_links_markdown(links: Sequence[tuple[str, str, str]]) -> list[str]:
    """The report's lines that link the HTML players of :func:`write_episode_pages`."""
    if not links:
        return []
    return ["Episodes to play in a browser (`enclose view` pages, offline):", "",
            *(f"- {pol}, {label}: [{rel}]({rel})" for pol, label, rel in links), ""]


# ---------------------------------------------------------------------------------------- report
def _atomic_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _csv_bytes(rows: list[dict[str, Any]], columns: list[str]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt_csv(r[c]) for c in columns])
    return buf.getvalue().encode()


def _fmt_csv(v: Any) -> Any:
    if isinstance(v, float):
        return repr(float(v)) if math.isfinite(v) else "0.0"
    return v


def write_report(result: EvalResult, out_dir: str | os.PathLike, plots: bool = True, html: bool = True) -> Path:
    """Write report.md, episodes.csv, summary.csv, summary.json, the PNGs and (``html``) one HTML
    player per policy for the paper scenario and for its worst episode (``episodes/``) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    N = len(result.episodes[0]["time_in_fov"])
    ep_cols = ["policy", "group", "episode", "seed", *METRIC_COLUMNS] + [f"time_in_fov_{i + 1}" for i in range(N)]
    ep_rows = []
    for r in result.episodes:
        row = dict(r)
        for i in range(N):
            row[f"time_in_fov_{i + 1}"] = float(r["time_in_fov"][i])
        ep_rows.append(row)
    _atomic_bytes(out / "episodes.csv", _csv_bytes(ep_rows, ep_cols))
    summ = result.summary()
    s_cols = ["policy", "scope", "episodes", *METRIC_COLUMNS, "worst_time_in_fov"] + [
        f"time_in_fov_{i + 1}" for i in range(N)
    ]
    s_rows = []
    for d in summ:
        row = dict(d)
        for i in range(N):
            row[f"time_in_fov_{i + 1}"] = d["time_in_fov"][i]
        s_rows.append(row)
    _atomic_bytes(out / "summary.csv", _csv_bytes(s_rows, s_cols))
    _atomic_bytes(
        out / "summary.json", json.dumps({"bank": result.bank.describe(), "summary": summ}, indent=2).encode()
    )
    files = draw_report_figures(result, out) if plots else []
    links = _write_pages(result, out) if html else []
    _atomic_bytes(out / "report.md", _markdown(result, summ, files, N, links).encode())
    return out / "report.md"


def _markdown(result: EvalResult, summ: list[dict[str, Any]], files: list[str], N: int,
              links: list[tuple[str, str, str]] = ()) -> str:
    b = result.bank.describe()
    lines = ["# Evaluation report", ""]
    seeds = b["random_seeds"]
    lines.append(
        f"Bank: the paper scenario{' and ' + str(b['n_random']) + ' held-out random targets (seeds ' + str(seeds[0]) + '..' + str(seeds[-1]) + ')' if seeds else ''}, "
        f"{b['horizon']} steps of {b['dt']} s each, identical initial conditions for every policy."
    )
    lines.append("")
    hdr = (
        "| policy | scope | episodes | time in FOV % | worst episode % | all robots in FOV % | min FOV margin (deg) | "
        "scale error / d_0 | angle error (deg) | effort | smoothness (1/s) | peak v (m/s) | peak omega (deg/s) | collision steps | return |"
    )
    lines += [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for d in summ:
        lines.append(
            f"| {d['policy']} | {d['scope']} | {d['episodes']} | {d['time_in_fov_mean']:.2f} | {d['worst_time_in_fov']:.2f} | "
            f"{d['time_all_in_fov']:.2f} | {d['min_fov_margin_deg_overall']:.2f} | {d['scale_error_rel_mean_overall']:.3f} | "
            f"{d['angle_error_mean_deg_overall']:.2f} | {d['control_effort_overall']:.3f} | {d['smoothness_overall']:.3f} | "
            f"{d['peak_v_overall']:.2f} | {d['peak_omega_deg_overall']:.1f} | {int(d['collision_steps_overall'])} | {d['return']:.1f} |"
        )
    lines += ["", "Time in FOV per robot (%, mean over the bank):", ""]
    lines.append("| policy | " + " | ".join(f"robot {i + 1}" for i in range(N)) + " |")
    lines.append("|---|" + "---|" * N)
    for d in summ:
        if d["scope"] == "bank":
            lines.append(f"| {d['policy']} | " + " | ".join(f"{x:.2f}" for x in d["time_in_fov"]) + " |")
    for pol, n in result.fallbacks.items():
        lines += [
            "",
            f"Note: {pol}'s own plan was infeasible in {n} episode(s); it followed the rigid formation there.",
        ]
    lines += [
        "",
        (
            "Definitions: `enclose_env/metrics.py`. Scale error is |d_i - d_0i| / d_0i against the desired "
            "formation (a variable-scale strategy departs from it on purpose); min FOV margin < 0 means the "
            "target left some image. Files: `episodes.csv` (one row per policy and episode), `summary.csv`."
        ),
        "",
    ]
    lines += episode_links_markdown(links)
    for f in files:
        lines += [f"![{f}]({f})", ""]
    return "\n".join(lines)
