"""The evaluation report's figures (``enclose eval``): trajectories against the plans, bearings,
achieved formation and time in FOV over the held-out bank."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.atomic import save_figure_atomic
from enclose_env.geometry import wrap_angle

def _save_fig(fig, path: Path) -> None:
    save_figure_atomic(fig, path, dpi=100)


def draw_report_figures(result: Any, out: Path) -> list[str]:
    """The report's PNGs of an :class:`agents.evaluate.EvalResult` in ``out`` (trajectories, bearings, formation, time in FOV); their names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result.paper)
    if not names:
        return []
    files = []
    n = len(names)
    beta_deg = math.degrees(result.bank.config.fov_half_angle)
    styles = ["--", ":", "-."]
    # 1. trajectories against the planned references
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 4.2 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax, name in zip(axes.ravel()[:n], names, strict=True):
        arr = result.paper[name]
        poses = arr["poses"]  # (T, N, 3)
        ax.plot(result.target_xy[:, 0], result.target_xy[:, 1], "k-", lw=1.2, label="target")
        own = result.policy_plan.get(name)
        show = [own] if own in result.plans else list(result.plans)[:3]
        for j, strat in enumerate(show):
            pl = result.plans[strat]
            for i in range(poses.shape[1]):
                ax.plot(
                    pl["x"][:, i],
                    pl["y"][:, i],
                    styles[j % 3],
                    color=f"C{i}",
                    lw=0.8,
                    label=f"plan {strat}" if i == 0 else None,
                )
        for i in range(poses.shape[1]):
            ax.plot(poses[:, i, 0], poses[:, i, 1], "-", color=f"C{i}", lw=1.0, alpha=0.7, label=f"robot {i + 1}")
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=6, loc="lower right")
    fig.suptitle("Paper scenario: executed trajectories (solid) vs planned references (dashed)")
    fig.tight_layout()
    _save_fig(fig, out / "trajectories.png")
    plt.close(fig)
    files.append("trajectories.png")
    # 2. beta_ti over time
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), squeeze=False, sharex=True)
    for ax, name in zip(axes[:, 0], names, strict=True):
        arr = result.paper[name]
        t = arr["times"]
        for i in range(arr["bearing"].shape[1]):
            ax.plot(t, np.degrees(arr["bearing"][:, i]), color=f"C{i}", lw=0.9, label=f"robot {i + 1}")
        for s in (-1, 1):
            ax.axhline(s * beta_deg, color="r", ls="--", lw=0.8)
        ax.set_ylabel("beta_ti (deg)")
        ax.set_title(name, fontsize=9)
    axes[0, 0].legend(fontsize=6, ncol=5)
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    _save_fig(fig, out / "beta.png")
    plt.close(fig)
    files.append("beta.png")
    # 3. d_i(t) and theta_i(t) against each strategy's plan
    fig, axes = plt.subplots(2, n, figsize=(4.5 * n, 6), squeeze=False, sharex=True)
    for j, name in enumerate(names):
        arr = result.paper[name]
        t = arr["times"]
        theta0 = result.bank.config.angles
        for i in range(arr["d"].shape[1]):
            axes[0, j].plot(t, arr["d"][:, i], color=f"C{i}", lw=1.0)
            # theta_0i + wrap(theta - theta_0i): continuous through +-pi for the robot at theta_0 = pi
            axes[1, j].plot(
                t, np.degrees(theta0[i] + wrap_angle(arr["theta"][:, i] - theta0[i])), color=f"C{i}", lw=1.0
            )
            for k, (strat, pl) in enumerate(result.plans.items()):
                axes[0, j].plot(
                    t, pl["d"][:, i], styles[k % 3], color=f"C{i}", lw=0.7, label=f"plan {strat}" if i == 0 else None
                )
                axes[1, j].plot(
                    t,
                    np.degrees(theta0[i] + wrap_angle(pl["theta"][:, i] - theta0[i])),
                    styles[k % 3],
                    color=f"C{i}",
                    lw=0.7,
                )
        axes[0, j].set_title(name, fontsize=9)
        axes[0, j].set_ylabel("d_i (m)")
        axes[1, j].set_ylabel("theta_i (deg)")
        axes[1, j].set_xlabel("t (s)")
        if result.plans:
            axes[0, j].legend(fontsize=6)
    fig.suptitle("Achieved formation (solid) vs each strategy's plan (dashed/dotted)")
    fig.tight_layout()
    _save_fig(fig, out / "formation.png")
    plt.close(fig)
    files.append("formation.png")
    # 4. time-in-FOV over the random bank
    rand = {
        p: [r["time_in_fov_mean"] for r in result.episodes if r["policy"] == p and r["group"] == "random"]
        for p in names
    }
    if any(rand.values()):
        fig, ax = plt.subplots(figsize=(max(4, 1.5 * n), 3.5))
        ax.boxplot([rand[p] for p in names], tick_labels=names, showmeans=True)
        ax.set_ylabel("time in FOV (%)")
        ax.set_title("Held-out random targets")
        ax.tick_params(axis="x", labelsize=7, rotation=15)
        fig.tight_layout()
        _save_fig(fig, out / "fov_bank.png")
        plt.close(fig)
        files.append("fov_bank.png")
    return files
