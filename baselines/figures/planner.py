"""The planner's figures (paper Fig. 4-8 and one plan as in Fig. 7/8), drawn from the library."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from enclose_env.atomic import save_figure_atomic
from enclose_env.geometry import default_formation_angles
from enclose_env.references import FormationState, compute_references
from enclose_env.target import TargetMotion, paper_ellipse

from .. import constraints as C
from ..plan import FormationPlan
from ..plan_io import plan_arrays
from ..strategies import make_plan


def _save_fig_atomic(fig, path: Path) -> Path:
    return save_figure_atomic(fig, path, dpi=110)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _motion_panel(ax, arrays, title):
    tgt, pose = arrays["target"], arrays["ref_pose"]
    ax.plot(tgt[:, 0], tgt[:, 1], "k", lw=2, label="target")
    for i in range(pose.shape[1]):
        ax.plot(pose[:, i, 0], pose[:, i, 1], lw=0.8, label=f"robot {i + 1}")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)


def _strategy_row(axes, plan, arrays, beta_deg, bounds=None):
    t = arrays["t"]
    n = arrays["d"].shape[1]
    ax = axes[0]
    meta = json.loads(str(arrays["meta"]))
    if plan.strategy in ("constant-scale", "variable-scale", "combined") and bounds is None:
        kap = 1.0 / np.max(arrays["d"], axis=1)
        ax.plot(t, kap, "b", label="kappa (plan)")
        st = arrays["target_vel"]
        kwc = C.kappa_wc(st[:, 0], st[:, 1], plan.formation_angles, plan.fov_half_angle,
                         shape=arrays["d"][0] / np.max(arrays["d"][0]))
        ax.plot(t, kwc, "r--", lw=0.8, label="kappa_wc (eq. 21)")
        if meta.get("kappa_L") is not None:
            ax.axhline(meta["kappa_L"], color="g", ls=":", lw=0.8, label="kappa_L (eq. 22)")
        ax.set_ylabel("kappa (1/m)")
    else:
        for i in range(n):
            line, = ax.plot(t, np.degrees(np.unwrap(arrays["theta"][:, i])), lw=1)
            if bounds is not None:
                ax.plot(t, np.degrees(bounds[0][:, i]), ":", color=line.get_color(), lw=0.8)
                ax.plot(t, np.degrees(bounds[1][:, i]), "--", color=line.get_color(), lw=0.8)
        ax.set_ylabel("theta_i (deg)")
    if plan.strategy in ("constant-scale", "variable-scale", "combined") and bounds is None:
        ax.legend(fontsize=6)
    ax = axes[1]
    ax.plot(t, np.degrees(arrays["bearing"]), lw=0.8)
    ax.axhline(beta_deg, color="k", ls="--", lw=0.8)
    ax.axhline(-beta_deg, color="k", ls="--", lw=0.8)
    ax.set_ylabel("beta_ti (deg)")
    ax = axes[2]
    ax.plot(t, arrays["ref_vel"][:, :, 0], lw=0.8)
    ax.plot(t, arrays["target_vel"][:, 0], "k", lw=2)
    ax.set_ylabel("v (m/s)")
    ax = axes[3]
    ax.plot(t, np.degrees(arrays["ref_vel"][:, :, 1]), lw=0.8)
    ax.plot(t, np.degrees(arrays["target_vel"][:, 1]), "k", lw=2)
    ax.set_ylabel("omega (deg/s)")
    for a in axes:
        a.set_xlabel("t (s)")
        a.tick_params(labelsize=7)
    axes[0].set_title(plan.strategy, fontsize=9)


def _case4_bounds(plan, target, arrays):
    meta = json.loads(str(arrays["meta"]))
    st = target.evaluate(arrays["t"])
    k = C.signed_curvature(st.v, st.omega)
    radii = np.asarray(meta.get("formation_radii", arrays["d"][0]))
    usable = C.effective_fov(plan.fov_half_angle, meta.get("target_radius", 0.0), radii, meta.get("fov_margin", 0.0))
    low, up, _ = C.theta_bounds(k[:, None] * radii, plan.formation_angles, usable)
    return low, up


def draw_plan(plan: FormationPlan, target: TargetMotion, path: Path, arrays=None) -> Path:
    """One strategy as in the paper's Fig. 7/8: motion, kappa or theta, beta_ti, v_ri, omega_ri."""
    plt = _plt()
    arrays = plan_arrays(plan, target) if arrays is None else arrays
    fig = plt.figure(figsize=(13, 6))
    gs = fig.add_gridspec(2, 4)
    _motion_panel(fig.add_subplot(gs[0, 1:3]), arrays, f"{plan.strategy}: motion")
    bounds = _case4_bounds(plan, target, arrays) if plan.strategy in ("constant-angles", "variable-angles") else None
    _strategy_row([fig.add_subplot(gs[1, j]) for j in range(4)], plan, arrays,
                  math.degrees(plan.fov_half_angle), bounds)
    fig.tight_layout()
    out = _save_fig_atomic(fig, Path(path))
    plt.close(fig)
    return out


def _pair_figure(plans, target, beta, path, title):
    plt = _plt()
    fig = plt.figure(figsize=(14, 9))
    gs = fig.add_gridspec(3, 4)
    for j, plan in enumerate(plans):
        arrays = plan_arrays(plan, target)
        _motion_panel(fig.add_subplot(gs[0, 2 * j:2 * j + 2]), arrays, f"{plan.strategy}: motion")
        bounds = _case4_bounds(plan, target, arrays) if plan.strategy in ("constant-angles", "variable-angles") else None
        _strategy_row([fig.add_subplot(gs[1 + j, k]) for k in range(4)], plan, arrays, math.degrees(beta), bounds)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = _save_fig_atomic(fig, Path(path))
    plt.close(fig)
    return out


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
    from tqdm import tqdm

    plt = _plt()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    target = paper_ellipse()
    th0 = default_formation_angles(5)
    beta, d0 = math.radians(30.0), 5.0
    paths: list[Path] = []
    bar = tqdm(total=5, desc="planner figures", disable=not progress)

    # Fig. 4
    d0s = np.linspace(0.5, 80.0, 160)
    frac = fov_time_fraction(target, d0s, th0, beta)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(th0.size):
        ax.plot(d0s, frac[:, i], label=f"robot {i + 1} (theta_0 = {math.degrees(th0[i]):.0f} deg)")
    ax.set_xlabel("d_0 (m)")
    ax.set_ylabel("time with target in FOV (%)")
    ax.set_title("Fig. 4: rigid formation, time in FOV vs formation scale")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(_save_fig_atomic(fig, outdir / "fig4_fov_time_vs_d0.png"))
    plt.close(fig)
    bar.update()

    # Fig. 5
    st = target.knots_state()
    kwc = C.kappa_wc(st.v, st.omega, th0, beta)
    kwc_worst = C.kappa_worst_case(st.v, st.omega, beta)
    kL = C.kappa_limit(target.max_curvature, beta)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(target.t, kwc, "r--", label="kappa_wc (eq. 21, pentagon)")
    ax.plot(target.t, kwc_worst, "m:", label="kappa_wc worst case (eq. 23)")
    ax.axhline(kL, color="g", label=f"kappa_L = {kL:.3f} 1/m (d_c = {1 / kL:.2f} m)")
    ax.axhline(1 / d0, color="b", ls="--", label=f"kappa_0 = {1 / d0:.2f} 1/m (d_0 = {d0:g} m)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("kappa = 1/d (1/m)")
    ax.set_title("Fig. 5: scale constraints (below kappa_wc the FOV is violated)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(_save_fig_atomic(fig, outdir / "fig5_kappa.png"))
    plt.close(fig)
    bar.update()

    # Fig. 6
    k = C.signed_curvature(st.v, st.omega)
    low, up, _ = C.theta_bounds(k[:, None] * d0, th0, beta)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(th0.size):
        line, = ax.plot(target.t, np.full_like(target.t, math.degrees(th0[i])), lw=1.2, label=f"robot {i + 1}")
        ax.plot(target.t, np.degrees(low[:, i]), ":", color=line.get_color())
        ax.plot(target.t, np.degrees(up[:, i]), "--", color=line.get_color())
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (deg)")
    ax.set_title("Fig. 6: Case 4 bounds (dotted lower, dashed upper) and theta_0i")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(_save_fig_atomic(fig, outdir / "fig6_theta_bounds.png"))
    plt.close(fig)
    bar.update()

    kw = dict(formation_radii=d0, formation_angles=th0, fov_half_angle=beta)
    A = make_plan("constant-scale", target, **kw)
    B = make_plan("variable-scale", target, **kw)
    paths.append(_pair_figure([A, B], target, beta, outdir / "fig7_scale_strategies.png",
                              "Fig. 7: constant scale (IV-A) and variable scale (IV-B)"))
    bar.update()
    Cp = make_plan("constant-angles", target, **kw)
    D = make_plan("variable-angles", target, **kw)
    paths.append(_pair_figure([Cp, D], target, beta, outdir / "fig8_angle_strategies.png",
                              "Fig. 8: constant angles (IV-C) and variable angles (IV-D)"))
    bar.update()
    bar.close()
    return paths
