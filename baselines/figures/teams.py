"""Figure of a heterogeneous team: robots with cameras of different widths and mountings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.rollout import rollout

from baselines.expert import make_expert, start_on_plan
from baselines.policies import rigid_formation_policy
from baselines.figures.planner import motion_panel

#: the team of docs/scenarios.md: half-angles 20, 30, 45, 30, 30 deg; robot 4's camera mounted 10 deg
#: off the paper's axis; robot 3 faster, robot 5 slower
MIXED_TEAM = {"fov_half_angle": tuple(math.radians(b) for b in (20.0, 30.0, 45.0, 30.0, 30.0)),
              "camera_offset": (0.0, 0.0, 0.0, math.radians(10.0), 0.0),
              "max_speed": (1.5, 1.5, 2.0, 1.5, 1.2), "max_turn_rate": (1.0, 0.8, 1.0, 1.2, 1.0)}


def mixed_team_config(**overrides) -> EnvConfig:
    """The paper's scenario with the mixed team :data:`MIXED_TEAM` (any EnvConfig field overrides it)."""
    return EnvConfig(**{**MIXED_TEAM, **overrides})


def _wedges(ax, poses: np.ndarray, core: EncloseCore, reach: float, inside: np.ndarray) -> None:
    """Each robot's camera wedge, its own half-angle about its own axis; filled while in view."""
    from matplotlib.patches import Polygon, Wedge

    beta = np.degrees(core.fov_half_angles)
    for i in range(core.N):
        x, y, phi = poses[i]
        axis = math.degrees(phi + core.camera[i])
        c = ps.robot_color(i + 1)
        ax.add_patch(Wedge((x, y), reach, axis - beta[i], axis + beta[i], facecolor=c if inside[i] else "none",
                           alpha=0.22 if inside[i] else 0.9, edgecolor=c, lw=0.8, ls="-" if inside[i] else "--",
                           zorder=2))
        tri = np.array([[0.55, 0.0], [-0.35, 0.3], [-0.35, -0.3]])
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        ax.add_patch(Polygon(tri @ rot.T + [x, y], closed=True, facecolor=c, edgecolor="k", lw=0.5, zorder=5))


def draw_mixed_team(outdir: str | Path, strategy: str = "constant-angles") -> Path:
    """(a) The mixed team on the paper's ellipse at the first curvature peak, each camera's wedge at
    its own width and mounting, with the expert of ``strategy`` planned for those cameras; (b) each
    robot's image angle over its own half-angle, beta_ti / beta_i, for that expert (solid) and for
    the rigid formation (thin), with the limits +-1."""
    cfg = mixed_team_config()
    runs = {}
    for name, policy, start in (("rigid", rigid_formation_policy(), None),
                                (strategy, make_expert(strategy), start_on_plan)):
        core = EncloseCore(cfg, 1)
        runs[name] = (core, rollout(core, policy, 0, start=start))
    core, rec = runs[strategy]
    t = rec.arrays["times"]
    poses, target = rec.arrays["poses"][:, 0], rec.arrays["target"][:, 0]
    k = int(np.argmax(np.abs(rec.arrays["target"][: len(t) // 2, 0, 4])))  # first turn-rate peak
    n = cfg.n_robots
    beta = core.fov_half_angles
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 3.6)
        gs = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.25))
        a = fig.add_subplot(gs[0])
        lo, hi = max(0, k - 250), min(len(t), k + 250)
        motion_panel(a, target[lo:hi, :2], poses[lo:hi, :, :2])
        _wedges(a, poses[k], core, 3.2, rec.arrays["in_fov"][k, 0])
        a.scatter(*target[k, :2], marker="*", s=60, color=ps.TARGET_COLOR, zorder=6)
        a.set_title(f"{strategy} expert, $t$ = {t[k]:.0f} s", loc="right")
        b = fig.add_subplot(gs[1])
        _, rigid = runs["rigid"]
        for i in range(n):
            c = ps.robot_color(i + 1)
            b.plot(t, rigid.arrays["bearing"][:, 0, i] / beta[i], color=c, lw=0.6, alpha=0.55)
            b.plot(t, rec.arrays["bearing"][:, 0, i] / beta[i], color=c, lw=1.2)
        for s in (-1, 1):
            b.axhline(s, color=ps.LIMIT_COLOR, ls="--", lw=0.8)
        b.set_xlabel(ps.label("t"))
        b.set_ylabel(r"$\beta_{ti} / \beta_i$")
        fov_rigid = 100 * rigid.arrays["in_fov"][:, 0].mean(axis=0)
        fov_exp = 100 * rec.arrays["in_fov"][:, 0].mean(axis=0)
        exp = f"{fov_exp.min():.0f}" if fov_exp.min() == fov_exp.max() else f"{fov_exp.min():.0f}-{fov_exp.max():.0f}"
        b.set_title(f"in own FOV: rigid {fov_rigid.min():.0f}-{fov_rigid.max():.0f} %, expert {exp} %", loc="right")
        lim = 1.05 * max(1.2, float(np.max(np.abs(rigid.arrays["bearing"][:, 0] / beta))))
        b.set_ylim(-lim, lim)
        ps.panel_letters([a, b])
        from matplotlib.lines import Line2D

        labels = [rf"$\beta_{i + 1}$ = {math.degrees(beta[i]):.0f}$^\circ$"
                  + (rf", mounted {math.degrees(cfg.camera_offsets[i]):+.0f}$^\circ$" if cfg.camera_offsets[i] else "")
                  for i in range(n)]
        handles = [Line2D([], [], color=ps.robot_color(i + 1), lw=1.6) for i in range(n)]
        handles += [Line2D([], [], color=ps.TARGET_COLOR, lw=2.2), Line2D([], [], color="0.3", lw=1.2),
                    Line2D([], [], color="0.3", lw=0.6, alpha=0.55)]
        labels = [f"robot {i + 1} ({lab})" for i, lab in enumerate(labels)] + ["target", "expert", "rigid"]
        fig.legend(handles, labels, loc="outside upper center", ncol=4, frameon=False, handlelength=1.8,
                   columnspacing=1.2)
        return ps.save_figure(fig, Path(outdir) / "scenario_mixed_team.png")
