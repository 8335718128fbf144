"""The latency study's figure and its end-to-end run (CSV, PNG, markdown table): how long the target
stays in view when every measurement arrives tau seconds late, with and without the experts' delay
compensation. The sweep itself is :func:`baselines.closed_loop.latency_sweep`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enclose_env.viz import plotstyle as ps

from baselines.closed_loop import COMPENSATION, LATENCIES_S, LATENCY_FIELDS, latency_sweep, latency_table
from baselines.robustness import write_csv, write_text

#: the goals the compensated experts are held to (time in FOV at 1 s and 2 s of latency)
GOALS = ((1.0, 0.999), (2.0, 0.99))


def plot_latency(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Time in FOV against latency, one panel per compensation arm, one colour per strategy (solid:
    mean over the robots, dashed: the worst robot), the goals as grey marks (:func:`latency_figure`),
    saved to ``path``. Each strategy has its colour of Fig. 9-10 (``plotstyle.STRATEGY_COLORS``)."""
    with ps.style():
        return ps.save_figure(latency_figure(rows), Path(path))


def latency_figure(rows: list[dict[str, Any]]):
    """The matplotlib figure of :func:`plot_latency`, unsaved."""
    from matplotlib.lines import Line2D

    arms = list(dict.fromkeys(r["compensation"] for r in rows))
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 3.1)
        axes = fig.subplots(1, len(arms), squeeze=False)[0]
        for a, arm in enumerate(arms):
            ax = axes[a]
            lo = 100.0
            for j, s in enumerate(strategies):
                pts = sorted((r for r in rows if r["compensation"] == arm and r["strategy"] == s),
                             key=lambda r: r["latency_s"])
                tau = [r["latency_s"] for r in pts]
                worst = [100 * r["worst_robot_time_in_fov"] for r in pts]
                lo = min(lo, *worst)
                colour = ps.strategy_color(s, j)
                ax.plot(tau, [100 * r["time_in_fov"] for r in pts], "o-", color=colour, ms=3, label=s)
                ax.plot(tau, worst, "--", color=colour, lw=0.8, alpha=0.85)
            for tau_goal, frac in GOALS:
                ax.plot([tau_goal], [100 * frac], marker="_", ms=12, mew=2, color=ps.LIMIT_COLOR, ls="none")
            ax.set_ylim(max(0.0, lo - 0.05 * (100.2 - lo) - 0.05), 100.2)
            ax.set_xlabel(ps.label("tau") + " on positions and velocities")
            ax.set_ylabel(ps.label("fov_time"))
            ax.set_title(f"delay compensation {arm}")
        ps.panel_letters(axes)
        handles, labels = axes[0].get_legend_handles_labels()
        handles += [Line2D([], [], color="0.3", ls="-"), Line2D([], [], color="0.3", ls="--", lw=0.8),
                    Line2D([], [], color=ps.LIMIT_COLOR, marker="_", ms=12, mew=2, ls="none")]
        labels += ["mean over robots", "worst robot", "goal: 99.9 % at 1 s, 99 % at 2 s"]
        fig.legend(handles, labels, loc="outside lower center", ncol=4, frameon=False)
        return fig


@dataclass(frozen=True)
class LatencyOutputs:
    csv: Path
    png: Path
    report: Path


def run_latency(outdir: str | Path, *, strategies: Sequence[str] | None = None,
                latencies: Sequence[float] = LATENCIES_S, compensation: Sequence[str] = COMPENSATION,
                workers: int | None = None, progress: Callable[[int], None] | None = None) -> LatencyOutputs:
    """The latency study end to end: ``latency.csv``, ``latency.png`` and ``latency.md`` in ``outdir``."""
    rows = latency_sweep(strategies, latencies, compensation, workers, progress)
    out = Path(outdir)
    report = "# Closed loop under measurement latency\n\n" + latency_table(rows)
    return LatencyOutputs(write_csv(out / "latency.csv", rows, LATENCY_FIELDS), plot_latency(rows, out / "latency.png"),
                          write_text(out / "latency.md", report))
