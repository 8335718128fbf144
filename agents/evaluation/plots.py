"""The evaluation report's figures (``enclose eval``): trajectories against the plans, bearings,
achieved formation and time in FOV over the held-out bank.

Every figure uses :mod:`enclose_env.viz.plotstyle`: robot i in its colour of the shared key (one key per
figure, outside the axes, so it covers no data), math labels, 200 dpi.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.geometry import wrap_angle

#: line styles of the plans of the strategies (executed trajectories are solid)
PLAN_STYLES = ("--", ":", "-.")


def _line(**kw):
    from matplotlib.lines import Line2D

    return Line2D([], [], **kw)


def _plan_entries(strategies) -> list:
    out = [(_line(color="0.3", lw=1.2), "executed")]
    out += [(_line(color="0.3", ls=PLAN_STYLES[k % 3], lw=0.9), f"plan {s}") for k, s in enumerate(strategies)]
    return out


def _continuous(theta: np.ndarray, theta0: float) -> np.ndarray:
    """theta_0i + wrap(theta - theta_0i): continuous through +-pi for the robot at theta_0 = pi."""
    return theta0 + wrap_angle(theta - theta0)


def draw_report_figures(result: Any, out: Path) -> list[str]:
    """The PNGs of an :class:`agents.evaluation.evaluate.EvalResult` in ``out`` (trajectories.png, beta.png,
    formation.png, fov_bank.png); returns their names."""
    names = list(result.paper)
    if not names:
        return []
    out = Path(out)
    with ps.style():
        files = [_trajectories(result, names, out), _bearings(result, names, out), _formation(result, names, out)]
        bank = _fov_bank(result, names, out)
    return files + ([bank] if bank else [])


def _trajectories(result, names, out: Path) -> str:
    n = len(names)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig = ps.figure(ps.PAGE_WIDTH * max(1.0, cols / 2), 3.2 * rows + 0.8)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    shown: list[str] = []
    N = 0
    for ax, name in zip(axes.ravel()[:n], names, strict=True):
        poses = result.paper[name]["poses"]  # (T, N, 3)
        N = poses.shape[1]
        ax.plot(result.target_xy[:, 0], result.target_xy[:, 1], color=ps.TARGET_COLOR, lw=1.6)
        own = result.policy_plan.get(name)
        show = [own] if own in result.plans else list(result.plans)[:3]
        for strat in show:
            if strat not in shown:
                shown.append(strat)
            pl = result.plans[strat]
            for i in range(N):
                ax.plot(pl["x"][:, i], pl["y"][:, i], PLAN_STYLES[shown.index(strat) % 3], color=ps.robot_color(i + 1),
                        lw=0.8)
        for i in range(N):
            ax.plot(poses[:, i, 0], poses[:, i, 1], "-", color=ps.robot_color(i + 1), lw=1.0, alpha=0.8)
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(ps.label("x"))
        ax.set_ylabel(ps.label("y"))
    ps.robot_key(fig, N, extra=_plan_entries(shown), loc="outside lower center", ncol=min(N + 1 + len(shown) + 1, 6))
    fig.suptitle("Paper scenario: executed trajectories (solid) and planned references")
    ps.save_figure(fig, out / "trajectories.png")
    return "trajectories.png"


def _bearings(result, names, out: Path) -> str:
    n = len(names)
    beta_all = np.degrees(np.atleast_1d(result.bank.config.fov_half_angle))  # a team may mix cameras
    fig = ps.figure(ps.PAGE_WIDTH, 1.7 * n + 0.9)
    axes = fig.subplots(n, 1, squeeze=False, sharex=True)
    N = 0
    for ax, name in zip(axes[:, 0], names, strict=True):
        arr = result.paper[name]
        N = arr["bearing"].shape[1]
        for i in range(N):
            ax.plot(arr["times"], np.degrees(arr["bearing"][:, i]), color=ps.robot_color(i + 1), lw=0.9)
        for beta_deg in np.unique(beta_all):
            for s in (-1, 1):
                ax.axhline(s * beta_deg, color=ps.LIMIT_COLOR, ls="--", lw=0.8)
        ax.set_ylabel(ps.label("bearing"))
        ax.set_title(name, loc="left")
    axes[-1, 0].set_xlabel(ps.label("t"))
    ps.robot_key(fig, N, target=False, loc="outside lower center",
                 extra=[(_line(color=ps.LIMIT_COLOR, ls="--", lw=0.8), r"$\pm\beta$")])
    ps.save_figure(fig, out / "beta.png")
    return "beta.png"


def _formation(result, names, out: Path) -> str:
    n = len(names)
    fig = ps.figure(max(ps.PAGE_WIDTH, 2.6 * n), 5.2)
    axes = fig.subplots(2, n, squeeze=False, sharex=True)
    theta0 = result.bank.config.angles
    N = 0
    for j, name in enumerate(names):
        arr = result.paper[name]
        t = arr["times"]
        N = arr["d"].shape[1]
        for i in range(N):
            col = ps.robot_color(i + 1)
            axes[0, j].plot(t, arr["d"][:, i], color=col, lw=1.0)
            axes[1, j].plot(t, np.degrees(_continuous(arr["theta"][:, i], theta0[i])), color=col, lw=1.0)
            for k, pl in enumerate(result.plans.values()):
                axes[0, j].plot(t, pl["d"][:, i], PLAN_STYLES[k % 3], color=col, lw=0.7)
                axes[1, j].plot(t, np.degrees(_continuous(pl["theta"][:, i], theta0[i])), PLAN_STYLES[k % 3],
                                color=col, lw=0.7)
        axes[0, j].set_title(name)
        axes[0, j].set_ylabel(ps.label("d"))
        axes[1, j].set_ylabel(ps.label("theta"))
        axes[1, j].set_xlabel(ps.label("t"))
    ps.robot_key(fig, N, target=False, extra=_plan_entries(list(result.plans)), loc="outside lower center",
                 ncol=min(N + 1 + len(result.plans), 6))
    fig.suptitle("Achieved formation (solid) against each strategy's plan")
    ps.save_figure(fig, out / "formation.png")
    return "formation.png"


def _fov_bank(result, names, out: Path) -> str | None:
    rand = {p: [r["time_in_fov_mean"] for r in result.episodes if r["policy"] == p and r["group"] == "random"]
            for p in names}
    if not any(rand.values()):
        return None
    fig = ps.figure(max(ps.COLUMN_WIDTH, 1.1 * len(names)), 3.0)
    ax = fig.add_subplot()
    ax.boxplot([rand[p] for p in names], tick_labels=names, showmeans=True, whis=(1, 99), patch_artist=True,
               boxprops={"facecolor": "#88CCEE", "edgecolor": "0.2", "lw": 0.7}, medianprops={"color": "0.1"},
               meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "0.2", "markersize": 4},
               flierprops={"marker": "x", "markeredgecolor": "0.5", "markersize": 3})
    ax.set_ylabel(ps.label("fov_time"))
    ax.set_title("Held-out random targets")
    ax.tick_params(axis="x", rotation=15)
    ps.save_figure(fig, out / "fov_bank.png")
    return "fov_bank.png"
