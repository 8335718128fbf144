"""Figures of the evasive-target study (:mod:`agents.evader.study`), in the project's style: the
robot colour key of :mod:`enclose_env.viz.plotstyle`, math labels, legends outside the data, 200 dpi."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.viz.plotstyle import PAGE_WIDTH, TARGET_COLOR, figure, panel_letters, robot_color, robot_key, style


def draw_paths(rollouts: dict[str, Any], path: Path, env: int = 0) -> Path:
    """One panel per target (titled by its name): the target's path (black), the robots' paths (robot
    colours) and a cross where a robot's camera loses the target, episode ``env`` of each rollout."""
    from matplotlib.lines import Line2D

    with style():
        n = len(rollouts)
        fig = figure(PAGE_WIDTH, 2.6)
        axes = fig.subplots(1, n)
        for ax, (name, r) in zip(axes, rollouts.items()):
            poses, tgt, f = r["poses"][:, env], r["target"][:, env], r["in_fov"][:, env]
            ax.plot(tgt[:, 0], tgt[:, 1], color=TARGET_COLOR, lw=1.8, zorder=3)
            for i in range(poses.shape[1]):
                c = robot_color(i + 1)
                ax.plot(poses[:, i, 0], poses[:, i, 1], color=c, lw=0.8, alpha=0.9)
                lost = np.flatnonzero(f[:-1, i] & ~f[1:, i]) + 1
                ax.plot(poses[lost, i, 0], poses[lost, i, 1], "x", color=c, ms=4, mew=1.0, zorder=4)
            ax.plot(*tgt[0, :2], "o", color=TARGET_COLOR, ms=3, zorder=5)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(r"$x$ (m)")
            ax.set_title(name, fontsize=8, loc="right")
        axes[0].set_ylabel(r"$y$ (m)")
        panel_letters(axes)
        cross = Line2D([], [], ls="none", marker="x", color="0.3", ms=4)
        start = Line2D([], [], ls="none", marker="o", color=TARGET_COLOR, ms=3)
        robot_key(fig, r["poses"].shape[2], extra=[(cross, "camera loses the target"), (start, "start")])
        return ps.save_figure(fig, path)


def draw_fov(results: dict[str, dict[str, Any]], path: Path) -> Path:
    """Per expert (panel) and target (group): each robot's time in FOV (bars in robot colours)."""
    with style():
        experts = list(results)
        fig = figure(PAGE_WIDTH, 2.5)
        axes = fig.subplots(1, len(experts), sharey=True)
        n = None
        for ax, label in zip(axes, experts):
            targets = list(results[label])
            n = len(results[label][targets[0]]["per_robot_pct"])
            width = 0.8 / n
            for g, t in enumerate(targets):
                vals = results[label][t]["per_robot_pct"]
                for i, v in enumerate(vals):
                    ax.bar(g - 0.4 + (i + 0.5) * width, v, width, color=robot_color(i + 1), edgecolor="none")
            ax.set_xticks(range(len(targets)))
            ax.set_xticklabels(targets, rotation=30, ha="right", rotation_mode="anchor")
            ax.set_xlabel("target")
            ax.set_title(label, fontsize=8, loc="right")
            lo = min(min(results[lab][t]["per_robot_pct"]) for lab in experts for t in results[lab])
            ax.set_ylim(max(0.0, 5 * np.floor(lo / 5) - 5), 100.5)
        axes[0].set_ylabel("time in FOV (%)")
        panel_letters(axes)
        robot_key(fig, n, target=False)
        return ps.save_figure(fig, path)


def draw_learning(record: dict[str, Any], path: Path) -> Path:
    """The learned target's training curve: cameras that detect it per step (minus its reward),
    mean over each PPO rollout."""
    with style():
        fig = figure(0.5 * PAGE_WIDTH + 0.6, 2.3)
        ax = fig.subplots()
        steps, rew = (np.array(x) for x in zip(*record["curve"])) if record["curve"] else (np.zeros(0), np.zeros(0))
        ax.plot(steps, -rew, color=TARGET_COLOR, lw=1.2, label="learned target")
        ax.set_xlabel("target steps of training")
        ax.set_ylabel("cameras on the target\n(mean per step)")
        ax.set_title(f"against {record['robots']}", fontsize=8, loc="right")
        ax.legend(loc="lower left")
        return ps.save_figure(fig, path)
