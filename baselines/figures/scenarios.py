"""Figures of the scenarios beyond the paper's open plane (enclose_env.scenarios)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.core import EncloseCore
from enclose_env.obstacles import Circle
from enclose_env.rollout import rollout
from enclose_env.scenarios import scenario_config

from baselines.policies import rigid_formation_policy
from baselines.figures.planner import motion_panel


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


def wall_distance(points: np.ndarray, obstacles) -> np.ndarray:
    """(..., 2) points -> (...) distance to the nearest wall segment (two-vertex polygon) of
    ``obstacles``, m; inf when there are none."""
    p = np.asarray(points, dtype=float)
    best = np.full(p.shape[:-1], np.inf)
    for o in obstacles:
        if isinstance(o, Circle) or len(o.vertices) != 2:
            continue
        a, b = (np.asarray(v, dtype=float) for v in o.vertices)
        ab = b - a
        s = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + s[..., None] * ab), axis=-1))
    return best


def corridor_runs(seed: int = 0) -> dict:
    """The corridor scene run twice: the variable-scale expert (planned around the walls, started on
    its plan) and the rigid formation; the records, the expert's plan and the walls' bound d_max(t)."""
    from baselines.expert import make_expert, start_on_plan
    from baselines.strategies import SampledTarget
    from baselines.strategies.scale import wall_bound
    from enclose_env.rollout import reset_perturbation

    cfg = scenario_config("corridor")
    core = EncloseCore(cfg, 1)
    expert = make_expert("variable-scale")
    rec = rollout(core, expert, seed, start=lambda c, p: start_on_plan(c, p, reset_perturbation(c)))
    plan = expert.plans[0]
    rigid = rollout(EncloseCore(cfg, 1), rigid_formation_policy(), seed)
    tm = core.target_motion(0)
    shape = np.asarray(plan.shape, dtype=float)
    bound = wall_bound(SampledTarget.sample(tm), shape, plan.formation_angles, cfg.obstacles,
                       cfg.robot_safety_radius + plan.meta["obstacle_margin"], 1.01 * float(np.max(core.radii)) + 0.01)
    return {"cfg": cfg, "core": core, "expert": rec, "rigid": rigid, "plan": plan, "motion": tm, "d_max": bound.d_max}


def draw_corridor(outdir: str | Path, runs: dict | None = None) -> Path:
    """The ``corridor`` scene: (a) the variable-scale expert's motion between the walls; (b) its
    scale d_i(t) against the walls' bound d_max(t) and the plan; (c) each camera's bearing, recomputed
    from the poses, inside +-beta; (d) each robot's distance to the nearest wall (from the poses),
    with the times the rigid formation collides shaded."""
    r = corridor_runs() if runs is None else runs
    cfg, core, rec, rigid, plan = r["cfg"], r["core"], r["expert"], r["rigid"], r["plan"]
    n, rr, beta = cfg.n_robots, cfg.robot_safety_radius, float(np.degrees(cfg.fov_half_angle))
    t = np.arange(rec["bearing"].shape[0]) * cfg.dt
    pos, tgt = rec["poses"][:, 0], rec["target"][:, 0, :3]
    d = np.hypot(pos[..., 0] - tgt[:, None, 0], pos[..., 1] - tgt[:, None, 1])
    look = np.arctan2(tgt[:, None, 1] - pos[..., 1], tgt[:, None, 0] - pos[..., 0])
    bearing = np.degrees(np.angle(np.exp(1j * (look - pos[..., 2] - core.camera[None, :]))))
    clear = wall_distance(pos[..., :2], cfg.obstacles)
    in_fov = 100.0 * float(np.mean(np.abs(bearing) <= beta))
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH, 7.6)
        gs = fig.add_gridspec(4, 1, height_ratios=(1.25, 1, 1, 1))
        a = fig.add_subplot(gs[0])
        motion_panel(a, tgt[:, :2], pos[..., :2], None, snapshot_every=200)
        obstacle_patches(a, cfg.obstacles)
        n_exp, n_rig = (int(x["collision"][:, 0].any(axis=1).sum()) for x in (rec, rigid))
        a.set_title(f"variable-scale expert: {in_fov:.1f} % in view, {n_exp} collision steps ({n_exp * cfg.dt:g} s)\n"
                    f"rigid formation: {n_rig} collision steps ({n_rig * cfg.dt:g} s)")
        b = fig.add_subplot(gs[1])
        for i in range(n):
            b.plot(t, d[:, i], color=ps.robot_color(i + 1), lw=1.0)
        tp = r["motion"].t
        b.plot(tp, plan.formation(tp).d.max(axis=1), color="k", lw=0.8, ls=":", label="plan $d(t)$")
        b.plot(tp, np.minimum(r["d_max"], 1e3), color=ps.LIMIT_COLOR, lw=1.0, ls="--",
               label=r"walls' bound $d_{\max}(t)$")
        b.set_ylim(0.9 * float(d.min()), 1.08 * float(np.max(core.radii)))
        b.set_ylabel(ps.label("d"))
        b.set_xlabel(ps.label("t"))
        c = fig.add_subplot(gs[2], sharex=b)
        for i in range(n):
            c.plot(t, bearing[:, i], color=ps.robot_color(i + 1), lw=0.9)
        for s in (-1, 1):
            c.axhline(s * beta, color=ps.LIMIT_COLOR, ls="--", lw=0.8)
        c.set_ylim(-1.2 * beta, 1.2 * beta)
        c.set_ylabel(r"$\beta_{ti}$ (deg), from poses")
        c.set_xlabel(ps.label("t"))
        e = fig.add_subplot(gs[3], sharex=b)
        for i in range(n):
            e.plot(t, clear[:, i], color=ps.robot_color(i + 1), lw=1.0)
        hit = rigid["collision"][:, 0].any(axis=1)
        e.fill_between(t, 0, 6, where=hit, color="0.85", lw=0, label="rigid formation collides")
        e.axhline(rr, color="#d62728", lw=0.9, ls="--", label=r"safety radius $R_r$ (closer: collision)")
        e.set_ylim(0.0, 6.0)
        e.set_ylabel("distance to wall (m)")
        e.set_xlabel(ps.label("t"))
        b.set_xlim(t[0], t[-1])
        ps.panel_letters([a, b, c, e])
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        extra = [(Line2D([], [], color="k", lw=0.8, ls=":"), "plan $d(t)$"),
                 (Line2D([], [], color=ps.LIMIT_COLOR, lw=1.0, ls="--"), r"walls' bound $d_{\max}(t)$, $\pm\beta$"),
                 (Line2D([], [], color="#d62728", lw=0.9, ls="--"), r"safety radius $R_r$"),
                 (Patch(facecolor="0.85"), "rigid formation collides")]
        ps.robot_key(fig, n, extra=extra, ncol=5)
        return ps.save_figure(fig, Path(outdir) / "scenario_corridor.png")
