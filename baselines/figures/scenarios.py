"""Figures of the scenarios beyond the paper's open plane (enclose_env.scenarios)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enclose_env import plotstyle as ps
from enclose_env.core import EncloseCore
from enclose_env.obstacles import Circle
from enclose_env.rollout import rollout
from enclose_env.scenarios import scenario_config

from ..policies import rigid_formation_policy
from .planner import motion_panel


def obstacle_patches(ax, obstacles) -> None:
    """Draw circles, convex polygons (grey) and walls (thick black) on ``ax``."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon as PolygonPatch

    for o in obstacles:
        if isinstance(o, Circle):
            ax.add_patch(CirclePatch(o.center, o.radius, facecolor="0.72", edgecolor="k", lw=0.5, zorder=2))
        elif len(o.vertices) == 2:
            (x0, y0), (x1, y1) = o.vertices
            ax.plot([x0, x1], [y0, y1], color="k", lw=2.0, solid_capstyle="butt", zorder=2)
        else:
            ax.add_patch(PolygonPatch(np.asarray(o.vertices), closed=True, facecolor="0.72", edgecolor="k", lw=0.5,
                                      zorder=2))


def draw_pillars(outdir: str | Path) -> Path:
    """The ``pillars`` scenario with the rigid formation (d_0 = 5 m, blind to obstacles): (a) the
    motion among the obstacles; (b) each robot's camera state over time (in view, outside the FOV,
    occluded) and its collisions."""
    cfg = scenario_config("pillars")
    core = EncloseCore(cfg, 1)
    rec = rollout(core, rigid_formation_policy(), 0)
    t = np.arange(rec["bearing"].shape[0]) * cfg.dt
    robots, target = rec["poses"][:, 0], rec["target"][:, 0]
    reason, collision = rec["unseen_reason"][:, 0], rec["collision"][:, 0]  # (T + 1, N)
    n = cfg.n_robots
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 6.4)
        gs = fig.add_gridspec(2, 1, height_ratios=(1.6, 1))
        a = fig.add_subplot(gs[0])
        motion_panel(a, target[:, :2], robots[:, :, :2], "rigid pentagon ($d_0$ = 5 m) among 8 pillars",
                     snapshot_every=250)
        obstacle_patches(a, cfg.obstacles)
        b = fig.add_subplot(gs[1])
        from matplotlib.colors import ListedColormap
        from matplotlib.patches import Patch

        cmap = ListedColormap(["#ffffff", "0.75", "#d62728", "#8c564b"])  # visible, outside FOV, occluded, range
        b.imshow(reason.T, aspect="auto", interpolation="nearest", cmap=cmap, vmin=-0.5, vmax=3.5,
                 extent=(t[0], t[-1], n + 0.5, 0.5))
        for i in range(n):
            hit = t[collision[:, i]]
            b.scatter(hit, np.full(hit.size, i + 1), marker="|", s=40, color="k", lw=0.8)
        b.set_yticks(range(1, n + 1), [f"robot {i}" for i in range(1, n + 1)])
        b.set_xlabel(ps.label("t"))
        occl = 100 * float(np.mean(reason == 2))
        out = 100 * float(np.mean(reason == 1))
        b.set_title(f"camera state: occluded {occl:.1f} %, outside FOV {out:.1f} % of robot-steps; "
                    f"{int(collision.any(axis=0).sum())} of {n} robots collide")
        from matplotlib.lines import Line2D

        handles = [Patch(facecolor="#ffffff", edgecolor="k", lw=0.5, label="target in view"),
                   Patch(facecolor="0.75", label="outside FOV"), Patch(facecolor="#d62728", label="occluded"),
                   Line2D([], [], marker="|", ls="", color="k", label="collision")]
        b.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=4, frameon=False)
        ps.robot_key(fig, n)
        return ps.save_figure(fig, Path(outdir) / "scenario_pillars.png")
