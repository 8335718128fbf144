"""The planner's figures (paper Fig. 4-8 and one plan as in Fig. 7/8), drawn from the library.

Every figure uses :mod:`enclose_env.viz.plotstyle`: robot i in its colour of the shared key, math
labels, legends outside the axes (they cover no data), saved at 200 dpi.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from enclose_env.viz import plotstyle as ps
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import TargetMotion, paper_ellipse

from baselines import constraints as C
from baselines.plan import FormationPlan
from baselines.plan_io import plan_arrays
from baselines.strategies import make_plan

SCALE_FAMILY = ("constant-scale", "variable-scale", "combined")
ANGLE_FAMILY = ("constant-angles", "variable-angles")
#: the paper's section of each strategy, for panel titles
SECTION = {"constant-scale": "IV-A", "variable-scale": "IV-B", "constant-angles": "IV-C",
           "variable-angles": "IV-D", "combined": "IV-G"}


def _title(strategy: str) -> str:
    sec = SECTION.get(strategy)
    return strategy.replace("-", " ") + (f" ({sec})" if sec else "")


def _line(**kw):
    from matplotlib.lines import Line2D

    return Line2D([], [], **kw)


def motion_panel(ax, target_xy: np.ndarray, robots_xy: np.ndarray, title: str | None = None,
                 snapshot_every: int | None = None) -> None:
    """Target (black, thick) and robot paths (robot colours); with ``snapshot_every`` the formation
    polygon every that many samples (grey), as the paper's motion panels."""
    n = robots_xy.shape[1]
    ax.plot(target_xy[:, 0], target_xy[:, 1], color=ps.TARGET_COLOR, lw=1.8, zorder=3)
    for i in range(n):
        ax.plot(robots_xy[:, i, 0], robots_xy[:, i, 1], color=ps.robot_color(i + 1), lw=0.9)
    if snapshot_every:
        for k in range(0, robots_xy.shape[0], snapshot_every):
            p = robots_xy[k]
            ax.plot(np.r_[p[:, 0], p[0, 0]], np.r_[p[:, 1], p[0, 1]], color="0.55", lw=0.5, zorder=1)
            ax.scatter(p[:, 0], p[:, 1], c=ps.robot_colors(n), s=7, zorder=4, linewidths=0)
            ax.scatter(target_xy[k, 0], target_xy[k, 1], c=ps.TARGET_COLOR, s=9, marker="^", zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(ps.label("x"))
    ax.set_ylabel(ps.label("y"))
    if title:
        ax.set_title(title)


def _bearing_panel(ax, t, bearing, beta_deg):
    for i in range(bearing.shape[1]):
        ax.plot(t, np.degrees(bearing[:, i]), color=ps.robot_color(i + 1), lw=0.9)
    for s in (-1, 1):
        ax.axhline(s * beta_deg, color=ps.LIMIT_COLOR, ls="--", lw=0.8)
    ax.set_ylabel(ps.label("bearing"))
    lim = max(1.15 * beta_deg, 1.05 * float(np.max(np.abs(np.degrees(bearing)))))
    ax.set_ylim(-lim, lim)


def _velocity_panels(ax_v, ax_w, t_robot, vel, t_target, target_vel):
    """v_ri and omega_ri (robot colours) with the target's (thick black), as Fig. 3/7/8."""
    for i in range(vel.shape[1]):
        ax_v.plot(t_robot, vel[:, i, 0], color=ps.robot_color(i + 1), lw=0.8)
        ax_w.plot(t_robot, np.degrees(vel[:, i, 1]), color=ps.robot_color(i + 1), lw=0.8)
    ax_v.plot(t_target, target_vel[:, 0], color=ps.TARGET_COLOR, lw=1.8)
    ax_w.plot(t_target, np.degrees(target_vel[:, 1]), color=ps.TARGET_COLOR, lw=1.8)
    ax_v.set_ylabel(r"$v_{ri}$, $v_t$ (m/s)")
    ax_w.set_ylabel(r"$\omega_{ri}$, $\omega_t$ (deg/s)")


def _theta_panel(ax, t, theta, bounds):
    """theta_i (solid) with the Case 4 bounds (dotted lower, dashed upper), in robot colours."""
    for i in range(theta.shape[1]):
        col = ps.robot_color(i + 1)
        ax.plot(t, np.degrees(theta[:, i]), color=col, lw=1.1)
        if bounds is not None:
            ax.plot(t, np.degrees(bounds[0][:, i]), ":", color=col, lw=0.9)
            ax.plot(t, np.degrees(bounds[1][:, i]), "--", color=col, lw=0.9)
    ax.set_ylabel(ps.label("theta"))


def _continuous_theta(theta: np.ndarray, theta0: np.ndarray) -> np.ndarray:
    """theta_0i + wrap(theta - theta_0i): continuous through +-pi for the robot at theta_0 = pi."""
    d = np.angle(np.exp(1j * (theta - theta0)))
    return theta0 + d


def _strategy_row(axes, plan, arrays, beta_deg, bounds=None):
    t = arrays["t"]
    ax = axes[0]
    meta = json.loads(str(arrays["meta"]))
    if plan.strategy in SCALE_FAMILY and bounds is None:
        kap = 1.0 / np.max(arrays["d"], axis=1)
        st = arrays["target_vel"]
        kwc = C.kappa_wc(st[:, 0], st[:, 1], plan.formation_angles, plan.fov_half_angle,
                         shape=arrays["d"][0] / np.max(arrays["d"][0]))
        ax.plot(t, kwc, "--", color=ps.LIMIT_COLOR, lw=1.0)
        ax.plot(t, kap, "-", color=ps.TARGET_COLOR, lw=1.3)
        top = max(float(np.max(kap)), float(np.max(kwc)))
        ax.set_ylim(0.0, 1.15 * top)
        ax.set_ylabel(ps.label("kappa"))
    else:
        th = _continuous_theta(arrays["theta"], np.asarray(plan.formation_angles)[None, :])
        _theta_panel(ax, t, th, bounds)
    _bearing_panel(axes[1], t, arrays["bearing"], beta_deg)
    _velocity_panels(axes[2], axes[3], t, arrays["ref_vel"], t, arrays["target_vel"])
    for a in axes:
        a.set_xlabel(ps.label("t"))
    name = _title(plan.strategy)
    if meta.get("kappa_L") is not None and plan.strategy == "constant-scale":
        name += rf", $\kappa_L$ = {meta['kappa_L']:.2f} m$^{{-1}}$"
    axes[0].set_title(name, loc="left", fontsize=8.5, fontweight="bold")


def _case4_bounds(plan, target, arrays):
    meta = json.loads(str(arrays["meta"]))
    st = target.evaluate(arrays["t"])
    k = C.signed_curvature(st.v, st.omega)
    radii = np.asarray(meta.get("formation_radii", arrays["d"][0]))
    usable = C.effective_fov(plan.fov_half_angle, meta.get("target_radius", 0.0), radii, meta.get("fov_margin", 0.0))
    low, up, _ = C.theta_bounds(k[:, None] * radii, plan.formation_angles, usable)
    return low, up


def _style_entries(strategies) -> list:
    """Extra key entries explaining line styles of the strategy rows."""
    out = []
    if any(s in SCALE_FAMILY for s in strategies):
        out += [(_line(color=ps.TARGET_COLOR, lw=1.3), r"$\kappa$ of the plan ($\kappa_L$, $\kappa_r$)"),
                (_line(color=ps.LIMIT_COLOR, ls="--", lw=1.0), r"$\kappa_{wc}$ (21): FOV limit")]
    if any(s in ANGLE_FAMILY for s in strategies):
        out += [(_line(color="0.3", ls=":", lw=1.0), r"lower bound $\underline{\theta}_i$"),
                (_line(color="0.3", ls="--", lw=1.0), r"upper bound $\overline{\theta}_i$")]
    out.append((_line(color=ps.LIMIT_COLOR, ls="--", lw=0.8), r"$\pm\beta$ (in the $\beta_{ti}$ panels)"))
    return out


def draw_plan(plan: FormationPlan, target: TargetMotion, path: Path, arrays=None) -> Path:
    """One strategy as in the paper's Fig. 7/8: motion, kappa or theta, beta_ti, v_ri, omega_ri."""
    arrays = plan_arrays(plan, target) if arrays is None else arrays
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH * 1.25, 6.2)
        gs = fig.add_gridspec(2, 4, height_ratios=(1.5, 1))
        motion_panel(fig.add_subplot(gs[0, 1:3]), arrays["target"], arrays["ref_pose"],
                     f"{_title(plan.strategy)}: motion", snapshot_every=250)
        bounds = _case4_bounds(plan, target, arrays) if plan.strategy in ANGLE_FAMILY else None
        _strategy_row([fig.add_subplot(gs[1, j]) for j in range(4)], plan, arrays,
                      math.degrees(plan.fov_half_angle), bounds)
        ps.robot_key(fig, plan.n_robots, extra=_style_entries([plan.strategy]), ncol=5, loc="outside lower center")
        return ps.save_figure(fig, Path(path))


def same_ranges(axes, pad: float = 0.04) -> tuple[tuple[float, float], tuple[float, float]]:
    """Give the equal-aspect motion panels ``axes`` one x range and one y range (the union of their
    data, padded by ``pad`` of its span), their boxes shrinking to the aspect instead of the limits
    growing, so the panels compare at a glance. Returns (xlim, ylim)."""
    import matplotlib.transforms as mtransforms

    box = mtransforms.Bbox.union([ax.dataLim for ax in axes])
    (x0, y0), (x1, y1) = box.get_points()
    dx, dy = pad * (x1 - x0), pad * (y1 - y0)
    xlim, ylim = (float(x0 - dx), float(x1 + dx)), (float(y0 - dy), float(y1 + dy))
    for ax in axes:
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
    return xlim, ylim


def _pair_figure(plans, target, beta, path, title):
    with ps.style():
        fig = ps.figure(ps.PAGE_WIDTH * 1.4, 8.6)
        gs = fig.add_gridspec(3, 4, height_ratios=(1.35, 1, 1))
        motion_axes = []
        for j, plan in enumerate(plans):
            arrays = plan_arrays(plan, target)
            motion_axes.append(fig.add_subplot(gs[0, 2 * j:2 * j + 2]))
            motion_panel(motion_axes[-1], arrays["target"], arrays["ref_pose"],
                         f"{_title(plan.strategy)}: motion", snapshot_every=250)
            bounds = _case4_bounds(plan, target, arrays) if plan.strategy in ANGLE_FAMILY else None
            row = [fig.add_subplot(gs[1 + j, k]) for k in range(4)]
            _strategy_row(row, plan, arrays, math.degrees(beta), bounds)
        same_ranges(motion_axes)
        ps.robot_key(fig, plans[0].n_robots, extra=_style_entries([p.strategy for p in plans]), ncol=5,
                     loc="outside lower center")
        fig.suptitle(title)
        return ps.save_figure(fig, Path(path))


def fov_time_fraction(target: TargetMotion, d0_values, formation_angles, fov_half_angle: float) -> np.ndarray:
    """Fig. 4: percentage of samples each robot of the RIGID formation (d_i = d0, theta_i = theta_0i)
    keeps the target within +-beta, from the references' beta_ri; (len(d0_values), N)."""
    st = target.knots_state()
    th0 = np.asarray(formation_angles, dtype=float)
    out = np.empty((len(d0_values), th0.size))
    for k, d0 in enumerate(d0_values):
        f = FormationState.constant(float(d0), th0, st.x.size)
        r = compute_references(st, f, th0)
        out[k] = 100.0 * np.mean(np.abs(r.bearing) <= fov_half_angle + 1e-12, axis=0)
    return out


def draw_planner_figures(outdir: str | os.PathLike, progress: bool = True) -> list[Path]:
    """Draw the paper's Fig. 4-8 on its ellipse scenario (N = 5, beta = 30 deg, d_0 = 5 m) as PNGs
    in ``outdir``; returns their paths."""
    from enclose_env.util.progress import progress_bar

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    target = paper_ellipse()
    th0 = default_formation_angles(5)
    beta, d0 = math.radians(30.0), 5.0
    paths: list[Path] = []
    bar = progress_bar(5, "planner figures", "figure", enabled=progress)
    with ps.style():
        paths.append(draw_fig4(target, th0, beta, outdir / "fig4_fov_time_vs_d0.png"))
        bar.update()
        paths.append(draw_fig5(target, th0, beta, d0, outdir / "fig5_kappa.png"))
        bar.update()
        paths.append(draw_fig6(target, th0, beta, d0, outdir / "fig6_theta_bounds.png"))
        bar.update()
    kw = dict(formation_radii=d0, formation_angles=th0, fov_half_angle=beta)
    A = make_plan("constant-scale", target, **kw)
    B = make_plan("variable-scale", target, **kw)
    paths.append(_pair_figure([A, B], target, beta, outdir / "fig7_scale_strategies.png",
                              "Fig. 7: constant scale (IV-A, left and second row) and variable scale "
                              "(IV-B, right and third row)"))
    bar.update()
    Cp = make_plan("constant-angles", target, **kw)
    D = make_plan("variable-angles", target, **kw)
    paths.append(_pair_figure([Cp, D], target, beta, outdir / "fig8_angle_strategies.png",
                              "Fig. 8: constant angles (IV-C, left and second row) and variable angles "
                              "(IV-D, right and third row)"))
    bar.update()
    bar.close()
    return paths


def draw_fig4(target: TargetMotion, th0: np.ndarray, beta: float, path: Path) -> Path:
    """Fig. 4: per robot, the percentage of time the rigid formation keeps the target in view, vs d_0."""
    d0s = np.linspace(0.5, 80.0, 160)
    frac = fov_time_fraction(target, d0s, th0, beta)
    fig = ps.figure(ps.PAGE_WIDTH, 3.4)
    ax = fig.add_subplot()
    for i in range(th0.size):
        ax.plot(d0s, frac[:, i], color=ps.robot_color(i + 1), lw=1.4)
    ax.set_xlabel(ps.label("d0"))
    ax.set_ylabel(ps.label("fov_time"))
    ax.set_xlim(0, 80)
    ax.set_ylim(-3, 103)
    ax.set_title(r"Fig. 4: rigid formation ($\theta_i = \theta_{0i}$, $d_i = d_0$), $\beta$ = 30$^\circ$")
    ps.robot_key(fig, th0.size, target=False, loc="outside right upper", ncol=1,
                 angles_deg=np.degrees(th0))
    return ps.save_figure(fig, path)


def draw_fig5(target: TargetMotion, th0: np.ndarray, beta: float, d0: float, path: Path) -> Path:
    """Fig. 5: kappa_wc (pentagon, eq. 21, and worst case, eq. 23), kappa_L (eq. 22) and kappa_0."""
    st = target.knots_state()
    kwc = C.kappa_wc(st.v, st.omega, th0, beta)
    kwc_worst = C.kappa_worst_case(st.v, st.omega, beta)
    kL = C.kappa_limit(target.max_curvature, beta)
    t = target.t
    fig = ps.figure(ps.PAGE_WIDTH, 3.4)
    ax = fig.add_subplot()
    k0 = 1.0 / d0
    ax.fill_between(t, 0, 1, where=kwc > k0, transform=ax.get_xaxis_transform(), color="#D55E00", alpha=0.12,
                    lw=0, label=r"$\kappa_0 < \kappa_{wc}$: FOV violated")
    # the pentagon's kappa_wc is the worst case times max_i |cos(+-beta - theta_0i)| (eq. 20-23): a
    # constant factor close to 1 on the paper's scenario, so the curves are told apart by style and
    # the key gives the factor
    ratio = kwc / np.where(kwc_worst > 0, kwc_worst, np.nan)
    gap = 100.0 * (1.0 - float(np.nanmin(ratio)))
    ax.plot(t, kwc_worst, "-", color="#CC79A7", lw=2.6, alpha=0.55,
            label=r"$\kappa_{wc}$ (21), worst-case $\theta_{0i}$ (23)")
    ax.plot(t, kwc, "--", color="#0072B2", lw=1.1,
            label=r"$\kappa_{wc}$ (21), pentagon: " f"at most {gap:.1f} % lower")
    ax.axhline(kL, color=ps.TARGET_COLOR, lw=1.4, label=rf"$\kappa_L$ = {kL:.2f} m$^{{-1}}$ ($d_c$ = {1 / kL:.1f} m), (22)")
    ax.axhline(k0, color="#009E73", ls="--", lw=1.3, label=rf"$\kappa_0$ = {k0:.2f} m$^{{-1}}$ ($d_0$ = {d0:g} m)")
    ax.set_xlabel(ps.label("t"))
    ax.set_ylabel(ps.label("kappa"))
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(0, 1.12 * max(kL, float(np.max(kwc_worst)), float(np.max(kwc))))
    ax.set_title("Fig. 5: scale constraints (below $\\kappa_{wc}$ the FOV constraint is violated)")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", frameon=False)
    return ps.save_figure(fig, path)


def draw_fig6(target: TargetMotion, th0: np.ndarray, beta: float, d0: float, path: Path) -> Path:
    """Fig. 6: Case 4 bounds on theta_i (dotted lower, dashed upper) and theta_0i (solid) per robot."""
    st = target.knots_state()
    k = C.signed_curvature(st.v, st.omega)
    low, up, _ = C.theta_bounds(k[:, None] * d0, th0, beta)
    t = target.t
    fig = ps.figure(ps.PAGE_WIDTH, 3.8)
    ax = fig.add_subplot()
    _theta_panel(ax, t, np.broadcast_to(th0, (t.size, th0.size)), (low, up))
    ax.set_xlabel(ps.label("t"))
    ax.set_xlim(t[0], t[-1])
    ax.set_title(r"Fig. 6: Case 4 FOV constraints on $\theta_i$ (rigid formation, $d_0$ = 5 m)")
    extra = [(_line(color="0.3", lw=1.1), r"$\theta_{0i}$ (used)"),
             (_line(color="0.3", ls=":", lw=1.0), r"lower bound $\underline{\theta}_i$"),
             (_line(color="0.3", ls="--", lw=1.0), r"upper bound $\overline{\theta}_i$")]
    ps.robot_key(fig, th0.size, target=False, extra=extra, loc="outside right upper", ncol=1)
    return ps.save_figure(fig, path)
