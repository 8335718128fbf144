"""``enclose plan`` and ``enclose figures``: the paper's planner from the command line (Sections III-IV).

``enclose plan`` plans one strategy on a scenario (or a CSV target), prints a summary (or one JSON
line), writes the plan as NPZ and draws it. ``enclose figures OUTDIR`` draws the paper's Fig. 4-8.
Exit status: 0 success, 2 bad arguments, 3 infeasible plan (nothing is written then).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import click
import numpy as np

from enclose_env.atomic import atomic_path, save_figure_atomic
from enclose_env.geometry import camera_angles, default_formation_angles, wrap_angle
from enclose_env.references import FormationState, compute_references
from enclose_env.target import GENERATORS, TargetMotion, from_csv, paper_ellipse

from baselines import constraints as C
from baselines.plan import FormationPlan
from baselines.strategies import ONLINE, STRATEGIES, InfeasiblePlanError, make_plan

SCENARIOS = tuple(GENERATORS)
NPZ_KEYS = ("t", "target", "target_vel", "ref_pose", "ref_vel", "d", "theta", "bearing", "meta")


# ---------------------------------------------------------------------- plan -> arrays
def plan_arrays(plan: FormationPlan, target: TargetMotion, t=None) -> dict[str, np.ndarray]:
    """The NPZ content of a plan on the target's knots (or ``t``): the arrays listed in NPZ_KEYS."""
    t = target.t if t is None else np.asarray(t, dtype=float)
    st = target.evaluate(t)
    f = plan.formation(t)
    r = compute_references(st, f, plan.formation_angles)
    meta = dict(plan.meta)
    meta.setdefault("strategy", plan.strategy)
    meta["feasible"] = bool(plan.feasible)
    meta["fov_half_angle"] = float(plan.fov_half_angle)
    meta["n_robots"] = int(plan.n_robots)
    meta["theta0"] = [float(x) for x in plan.formation_angles]
    meta["camera_angle"] = [float(x) for x in camera_angles(plan.formation_angles)]
    meta.setdefault("d0", float(np.max(f.d[0])))
    meta["target"] = target.name
    usable = C.effective_fov(plan.fov_half_angle, meta.get("target_radius", 0.0), f.d, meta.get("fov_margin", 0.0))
    meta["min_fov_margin"] = float(np.min(usable - np.abs(r.bearing)))
    return {
        "t": t,  # (T,)
        "target": np.stack([st.x, st.y, st.phi], axis=-1),  # (T, 3)
        "target_vel": np.stack([st.v, st.omega], axis=-1),  # (T, 2)
        "ref_pose": r.pose,  # (T, N, 3)
        "ref_vel": r.velocity,  # (T, N, 2)
        "d": f.d,  # (T, N)
        "theta": wrap_angle(f.theta),  # (T, N)
        "bearing": r.bearing,  # (T, N)
        "meta": np.array(json.dumps(_jsonable(meta))),
    }


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def save_npz_atomic(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` through a temporary file in the same folder and os.replace."""
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    return Path(path)


def _save_fig_atomic(fig, path: Path) -> Path:
    return save_figure_atomic(fig, path, dpi=110)


def summary(plan: FormationPlan, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The one-line JSON summary of ``enclose plan --json``."""
    meta = json.loads(str(arrays["meta"]))
    return _jsonable({
        "strategy": plan.strategy,
        "online": ONLINE.get(plan.strategy),
        "feasible": bool(plan.feasible),
        "n_robots": plan.n_robots,
        "kappa_L": meta.get("kappa_L"),
        "d_c": meta.get("d_c"),
        "theta_c_deg": [math.degrees(x) for x in wrap_angle(np.asarray(meta.get("theta_c", plan.formation_angles)))],
        "min_fov_margin_deg": math.degrees(meta["min_fov_margin"]),
        "solve_time_s": meta.get("solve_time_s"),
    })


# ---------------------------------------------------------------------- plotting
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


# ---------------------------------------------------------------------- click commands
_STRATEGY_HELP = "; ".join(f"{s} ({'online' if ONLINE[s] else 'offline'})" for s in STRATEGIES)


def _positive(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be finite and > 0, got {value!r}")
    return value


def _nonneg(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be finite and >= 0, got {value!r}")
    return value


@click.command("plan", help=(
    "Plan the formation with one of the paper's strategies (Section IV) and check it.\n\n"
    "Online strategies need only the curvature bound kappa_t_max; offline ones need the target's "
    f"whole future motion (Section IV-G): {_STRATEGY_HELP}.\n\n"
    "Exit status: 0 ok, 2 bad arguments, 3 infeasible (the error names robots, times and remedies; "
    "nothing is written)."))
@click.option("--strategy", type=click.Choice(STRATEGIES), default="constant-scale", show_default=True,
              help=_STRATEGY_HELP)
@click.option("--scenario", type=click.Choice(SCENARIOS), default=None,
              help="built-in target motion [default: paper-ellipse]")
@click.option("--target-csv", type=click.Path(dir_okay=False), default=None,
              help="target velocity profile, CSV with header t,v,omega (instead of --scenario)")
@click.option("--n-robots", type=click.IntRange(min=1), default=5, show_default=True)
@click.option("--fov-deg", type=click.FloatRange(min=0, max=180, min_open=True, max_open=True), default=30.0,
              show_default=True, help="camera half-angle beta, degrees")
@click.option("--d0", type=float, default=5.0, show_default=True, callback=_positive,
              help="prescribed formation radius d_0, m")
@click.option("--alpha", type=click.FloatRange(0.0, 1.0), default=0.5, show_default=True,
              help="eq. 43 weight (combined): 0 gives variable-scale, 1 gives variable-angles")
@click.option("--target-radius", type=float, default=0.0, show_default=True, callback=_nonneg,
              help="target size R, m (eq. 44)")
@click.option("--robot-safety-radius", type=float, default=0.0, show_default=True, callback=_nonneg,
              help="R_r, m (eq. 45-46)")
@click.option("--target-safety-radius", type=float, default=0.0, show_default=True, callback=_nonneg,
              help="R_t, m (eq. 45)")
@click.option("--fov-margin-deg", type=float, default=0.0, show_default=True, callback=_nonneg,
              help="plan with beta - margin (safety margin of Section IV-E), degrees")
@click.option("--kappa-max", type=float, default=None, callback=_nonneg,
              help="curvature bound kappa_t_max, 1/m (online strategies; default: measured on the target)")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="write the plan as NPZ (t, target, target_vel, ref_pose, ref_vel, d, theta, beta, meta)")
@click.option("--json", "as_json", is_flag=True, help="print a one-line JSON summary")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False), default=None,
              help="draw the plan (motion, kappa/theta, beta, v, omega) as PNG into this folder")
def plan(strategy, scenario, target_csv, n_robots, fov_deg, d0, alpha, target_radius, robot_safety_radius,
         target_safety_radius, fov_margin_deg, kappa_max, out, as_json, plot_dir):
    if scenario is not None and target_csv is not None:
        raise click.UsageError("give either --scenario or --target-csv, not both")
    try:
        target = from_csv(target_csv) if target_csv else GENERATORS[scenario or "paper-ellipse"]()
        angles = default_formation_angles(n_robots)
        p = make_plan(strategy, target, formation_radii=d0, formation_angles=angles,
                      fov_half_angle=math.radians(fov_deg), kappa_max=kappa_max, target_radius=target_radius,
                      robot_safety_radius=robot_safety_radius, target_safety_radius=target_safety_radius,
                      alpha=alpha, fov_margin=math.radians(fov_margin_deg))
    except InfeasiblePlanError as exc:
        click.echo(f"infeasible: {exc}", err=True)
        sys.exit(3)
    except ValueError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    arrays = plan_arrays(p, target)
    info = summary(p, arrays)
    if out:
        save_npz_atomic(out, arrays)
    if plot_dir:
        draw_plan(p, target, Path(plot_dir) / f"plan_{strategy}.png", arrays)
    if as_json:
        click.echo(json.dumps(info, separators=(",", ":")))
    else:
        click.echo(f"strategy        {info['strategy']} ({'online' if info['online'] else 'offline'})")
        click.echo(f"target          {target.name}, T = {target.t.size}, N = {n_robots}")
        if info["kappa_L"] is not None:
            d_c = "inf (straight target)" if info["d_c"] is None else f"{info['d_c']:.4f} m"
            click.echo(f"kappa_L         {info['kappa_L']:.4f} 1/m   d_c = {d_c}")
        click.echo("theta_c (deg)   " + " ".join(f"{x:.2f}" for x in info["theta_c_deg"]))
        click.echo(f"min FOV margin  {info['min_fov_margin_deg']:.4f} deg")
        click.echo(f"solve time      {info['solve_time_s'] * 1e3:.1f} ms")
        if out:
            click.echo(f"wrote           {out}")


@click.command("figures", help="Draw the paper's Fig. 4-8 (ellipse scenario, N = 5, beta = 30 deg, d_0 = 5 m) as PNGs into OUTDIR.")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--no-progress", is_flag=True, help="hide the progress bar")
def figures(outdir, no_progress):
    for p in draw_planner_figures(outdir, progress=not no_progress):
        click.echo(str(p))
