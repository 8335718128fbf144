"""The robustness figures (paper Fig. 9-10) and the runs that make them end to end (CSV, PNG, report).

The sweeps themselves are :mod:`baselines.robustness`; this module draws and writes their outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.viz import plotstyle as ps

from baselines.expert import DEFAULT_FOV_MARGIN
from baselines.robustness import (
    DELAY_FIELDS,
    DELAY_MODES,
    MARGIN_FIELDS,
    MARGIN_GRID_DEG,
    NOISE_FIELDS,
    PAPER_STRATEGIES,
    SCALE_STRATEGIES,
    SIGMAS,
    TAUS,
    delay_rows,
    delay_sweep,
    margin_report,
    margin_search,
    noise_sweep,
    noise_values,
    paper_config,
    write_csv,
    write_text,
)

#: Fig. 10 runs the experts closed loop, so it plans with their default margin (0.25 deg): with 0 the
#: angle strategies graze the edge by a hair even without delay (see baselines.expert)
DELAY_MARGIN_DEG = round(math.degrees(DEFAULT_FOV_MARGIN), 6)


#: one colour per strategy (not robot colours: these figures compare strategies), shared by every figure
STRATEGY_COLORS = ps.STRATEGY_COLORS
_LETTERS = "abcdefghijklmnop"
#: Fig. 10 puts a row on a symmetric log axis when some |beta_ri(0) - beta_ri(tau)| exceeds this many beta
SYMLOG_ABOVE_BETAS = 3.0


def _strategy_color(s: str, k: int) -> str:
    return ps.strategy_color(s, k)


def _boxes(ax, data: list, positions, color: str, width: float) -> None:
    """Box plots that stay readable with thousands of samples: whiskers at the 1st and 99th
    percentiles, no individual fliers, and the extreme values as two small light crosses."""
    keep = [k for k, d in enumerate(data) if np.size(d)]
    if not keep:
        return
    pos = [positions[k] for k in keep]
    vals = [np.asarray(data[k], dtype=float) for k in keep]
    ax.boxplot(vals, positions=pos, widths=width, whis=(1, 99), showfliers=False, patch_artist=True,
               manage_ticks=False,
               boxprops={"facecolor": color, "edgecolor": "0.2", "lw": 0.7},
               medianprops={"color": "0.1", "lw": 1.0}, whiskerprops={"color": "0.3", "lw": 0.7},
               capprops={"color": "0.3", "lw": 0.7})
    ext = np.array([[p, v.min(), v.max()] for p, v in zip(pos, vals, strict=True)])
    ax.plot(ext[:, 0], ext[:, 1], "x", color="0.45", ms=3, mew=0.7, ls="none")
    ax.plot(ext[:, 0], ext[:, 2], "x", color="0.45", ms=3, mew=0.7, ls="none")


def _strategy_handles(strategies):
    from matplotlib.patches import Patch

    return [(Patch(facecolor=_strategy_color(s, k), edgecolor="0.2", lw=0.7), s.replace("-", " "))
            for k, s in enumerate(strategies)]


def plot_noise(rows: list[dict[str, Any]], path: str | Path, fov_margin_deg: float = 0.0) -> Path:
    """Fig. 9 as in the paper: columns scale strategies | angle strategies, rows (a)/(c) FOV margin
    planned with noisy data, (b)/(d) change of the planned parameter, (e)/(f) margin of the ideal plan
    with the noisy target; one box per strategy and sigma (:func:`noise_figure`), saved to ``path``."""
    with ps.style():
        return ps.save_figure(noise_figure(rows, fov_margin_deg), Path(path))


def noise_figure(rows: list[dict[str, Any]], fov_margin_deg: float = 0.0):
    """The matplotlib figure of :func:`plot_noise`, unsaved."""
    from matplotlib.lines import Line2D

    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma"] for r in rows})
    groups = [g for g in ([s for s in strategies if s in SCALE_STRATEGIES],
                          [s for s in strategies if s not in SCALE_STRATEGIES]) if g]
    margin = r"$\min_{t,i}\,(\beta - |\beta_{ri}(\sigma)|)$ (deg)"
    spec = [("noisy-plan", "min_margin_deg", margin + "\nplanned with noisy data"),
            ("noisy-plan", "change", None),
            ("ideal-plan", "min_margin_deg", margin + "\nideal plan, noisy target")]
    # the paper's letters: (a) (c) first row, (b) (d) second, (e) (f) third
    letters = [["a", "c"], ["b", "d"], ["e", "f"]] if len(groups) == 2 else [["a"], ["b"], ["c"]]
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 2.3 * 3 + 0.6)
        axes = fig.subplots(3, len(groups), squeeze=False)
        step = float(np.min(np.diff(sigmas))) if len(sigmas) > 1 else 1.0
        for j, group in enumerate(groups):
            width = 0.8 * step / len(group)
            for i, (row, key, lab) in enumerate(spec):
                ax = axes[i, j]
                for k, s in enumerate(group):
                    off = (k - (len(group) - 1) / 2) * width
                    data = [noise_values(rows, s, row, sig, key) for sig in sigmas]
                    _boxes(ax, data, [sig + off for sig in sigmas], _strategy_color(s, strategies.index(s)),
                           0.9 * width)
                ax.axhline(0.0, color=ps.LIMIT_COLOR, lw=0.7, ls="--")
                ax.set_xticks(sigmas, [f"{x:g}" for x in sigmas])
                ax.set_xlim(sigmas[0] - 0.6 * step, sigmas[-1] + 0.6 * step)
                if key == "change":
                    lab = (r"$\max\,(d_c(0) - d_c(\sigma))$ (m)" if group[0] in SCALE_STRATEGIES
                           else r"$\max\,|\theta_{ci}(0) - \theta_{ci}(\sigma)|$ (deg)")
                ax.set_ylabel(lab)
                ax.set_xlabel(ps.label("sigma"))
                ax.set_title(f"({letters[i][j]})", loc="left", fontweight="bold")
        extra = _strategy_handles(strategies) + [
            (Line2D([], [], color="0.45", marker="x", ls="none", ms=4), "min / max of the repetitions")]
        fig.legend(*zip(*extra, strict=True), loc="outside lower center", ncol=min(len(extra), 5), frameon=False)
        fig.suptitle(r"Fig. 9: noise on $v_t$, $\omega_t$ ($\sigma_v = \sigma/10^3$ m/s, "
                     r"$\sigma_\omega = \sigma/10^4$ rad/s); planning margin " f"{fov_margin_deg:g}" r"$^\circ$",
                     fontsize=9)
        return fig


def plot_delay(results: list[dict[str, Any]], path: str | Path, fov_half_angle_deg: float = 30.0) -> Path:
    """Fig. 10: per strategy (columns (a)-(d)) and mode (rows), box plots of beta_ri(0) - beta_ri(tau)
    and the max |beta_ri(tau)| line (:func:`delay_figure`), saved to ``path``."""
    with ps.style():
        return ps.save_figure(delay_figure(results, fov_half_angle_deg), Path(path))


def delay_figure(results: list[dict[str, Any]], fov_half_angle_deg: float = 30.0):
    """The matplotlib figure of :func:`plot_delay`, unsaved. One y scale per row (mode): a row in
    which the target is lost (some difference beyond :data:`SYMLOG_ABOVE_BETAS` beta) is drawn on a
    symmetric log axis, linear within +-5 deg, so the boxes near 0 and the 180 deg extremes are both
    visible; the other rows are linear. Each row's y label names its scale."""
    from matplotlib.lines import Line2D

    modes = list(dict.fromkeys(r["mode"] for r in results))
    strategies = list(dict.fromkeys(r["strategy"] for r in results))
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH * 1.3, 2.5 * len(modes) + 0.7)
        axes = fig.subplots(len(modes), len(strategies), squeeze=False, sharex=True)

        def biggest(res):
            return max(float(np.max(np.abs(d))) if np.size(d) else 0.0 for d in res["diffs"])

        symlog = {m: any(biggest(r) > SYMLOG_ABOVE_BETAS * fov_half_angle_deg for r in results if r["mode"] == m)
                  for m in modes}
        for res in results:
            i, j = modes.index(res["mode"]), strategies.index(res["strategy"])
            ax = axes[i, j]
            taus = list(res["taus"])
            step = float(np.min(np.diff(taus))) if len(taus) > 1 else 1.0
            _boxes(ax, list(res["diffs"]), taus, _strategy_color(res["strategy"], j), 0.6 * step)
            ax.plot(taus, res["max_abs_beta_deg"], "o-", color="#D55E00", ms=3, lw=1.1)
            ax.axhline(fov_half_angle_deg, color=ps.LIMIT_COLOR, lw=0.8, ls="--")
            if symlog[res["mode"]]:  # the target is lost: a linear axis would hide the boxes
                ax.set_yscale("symlog", linthresh=5.0, linscale=0.8)
                ax.set_ylim(-200, 260)
                ax.set_yticks([-180, -50, -10, 0, 10, 50, 180], ["-180", "-50", "-10", "0", "10", "50", "180"])
            ax.set_xticks(taus, [f"{x:g}" for x in taus])
            if i == 0:
                ax.set_title(f"({_LETTERS[j]}) {res['strategy'].replace('-', ' ')}", loc="left", fontweight="bold",
                             fontsize=8.5)
            ax.set_xlabel(ps.label("tau"))
            if j == 0:
                scale = "symmetric log axis" if symlog[res["mode"]] else "linear axis"
                ax.set_ylabel(f"{res['mode']} ({scale})\n" + r"$\beta_{ri}(0) - \beta_{ri}(\tau)$ (deg)")
        extra = [(Line2D([], [], color="#D55E00", marker="o", ms=3, lw=1.1), r"$\max |\beta_{ri}(\tau)|$"),
                 (Line2D([], [], color=ps.LIMIT_COLOR, ls="--", lw=0.8), r"$\beta$ = " f"{fov_half_angle_deg:g}" r"$^\circ$"),
                 (Line2D([], [], color="0.45", marker="x", ls="none", ms=4), "min / max over (t, i)")]
        from matplotlib.patches import Patch

        extra.insert(0, (Patch(facecolor="0.85", edgecolor="0.2", lw=0.7), "quartiles, whiskers 1-99 %"))
        fig.legend(*zip(*extra, strict=True), loc="outside lower center", ncol=len(extra), frameon=False)
        fig.suptitle(r"Fig. 10: latency $\tau$ of the target velocity estimates (200 s, $dt$ = 0.1 s)", fontsize=9)
        return fig


@dataclass(frozen=True)
class NoiseOutputs:
    csv: Path
    png: Path
    report: Path
    margins_csv: Path | None = None


def run_noise(outdir: str | Path, *, reps: int = 100, seed: int = 0, fov_margin_deg: float = 0.0,
              workers: int | None = None, strategies: Sequence[str] = PAPER_STRATEGIES,
              sigmas: Sequence[float] = SIGMAS, progress: Callable[[int], None] | None = None,
              margin_grid_deg: Sequence[float] | None = MARGIN_GRID_DEG) -> NoiseOutputs:
    """Fig. 9 end to end: CSV (every repetition), PNG, markdown margin report in ``outdir``; with
    ``margin_grid_deg`` (None: skip) also the margin search (``fig9_margin_search.csv``)."""
    if not (math.isfinite(fov_margin_deg) and fov_margin_deg >= 0):
        raise ValueError(f"fov_margin_deg = {fov_margin_deg!r} is outside the allowed range [0, 30)")
    rows = noise_sweep(strategies, sigmas, reps, seed, math.radians(fov_margin_deg), workers, progress)
    search = None
    if margin_grid_deg:
        search = margin_search(strategies, sigmas, reps, seed, margin_grid_deg, workers, progress)
    out = Path(outdir)
    return NoiseOutputs(
        write_csv(out / "fig9_noise.csv", rows, NOISE_FIELDS),
        plot_noise(rows, out / "fig9_noise.png", fov_margin_deg),
        write_text(out / "fig9_margins.md", margin_report(rows, fov_margin_deg, search)),
        write_csv(out / "fig9_margin_search.csv", search, MARGIN_FIELDS) if search else None,
    )


def run_delay(outdir: str | Path, *, fov_margin_deg: float = 0.0, workers: int | None = None,
              strategies: Sequence[str] = PAPER_STRATEGIES, taus: Sequence[float] = TAUS,
              progress: Callable[[int], None] | None = None,
              modes: Sequence[str] = DELAY_MODES) -> tuple[Path, Path]:
    """Fig. 10 end to end: summary CSV and PNG in ``outdir``."""
    if not (math.isfinite(fov_margin_deg) and fov_margin_deg >= 0):
        raise ValueError(f"fov_margin_deg = {fov_margin_deg!r} is outside the allowed range [0, 30)")
    res = delay_sweep(strategies, taus, math.radians(fov_margin_deg), workers, progress, modes=modes)
    out = Path(outdir)
    return (write_csv(out / "fig10_delay.csv", delay_rows(res), DELAY_FIELDS),
            plot_delay(res, out / "fig10_delay.png", math.degrees(paper_config().fov_half_angle)))
