"""``enclose plan`` and ``enclose figures``: the paper's planner from the command line (Sections III-IV).

``enclose plan`` plans one strategy for a target motion (built in or a CSV file) or a scene with its
own target and obstacles, prints a summary (or one JSON line), writes the plan as NPZ and draws it. ``enclose figures OUTDIR`` draws the paper's Fig. 4-8.
Exit status: 0 success, 2 bad arguments, 3 infeasible plan (nothing is written then).
"""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np

from enclose_env.config import MAX_LENGTH, MAX_ROBOTS, MAX_SPEED, MAX_TURN_RATE, EnvConfig
from enclose_env.geometry import default_formation_angles
from enclose_env.scenarios import SCENARIO_NAMES, scenario_config
from enclose_env.target import FIXED_TARGETS, from_csv, make_target

from baselines.constraints import planning_fov_half_angle
from baselines.expert import resolve_fov_margin
from baselines.figures.planner import draw_plan, draw_planner_figures
from enclose_env.io.plan_file import save_plan_file

from baselines.plan_io import plan_arrays, plan_summary
from baselines.strategies import ONLINE, STRATEGIES, make_plan

from enclose_cli.errors import GuardedCommand, check_writable
from enclose_cli.options import PerRobot, per_robot, resolve_target
from enclose_cli.output import json_line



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


@click.command("plan", cls=GuardedCommand, short_help="Plan a formation with one of the paper's strategies.", help=(
    "Plan the formation with one of the paper's strategies (Section IV) and check it.\n\n"
    "Online strategies need only the curvature bound kappa_t_max; offline ones need the target's "
    f"whole future motion (Section IV-G): {_STRATEGY_HELP}.\n\n"
    "Exit status: 0 ok, 2 bad arguments, 3 infeasible (the error names robots, times and remedies; "
    "nothing is written)."))
@click.option("--strategy", type=click.Choice(STRATEGIES), default=None,
              help=_STRATEGY_HELP + "  [default: constant-scale; variable-scale in a scene with obstacles]")
@click.option("--target", type=click.Choice((*FIXED_TARGETS, "csv")), default=None,
              help="target motion: a built-in one, or csv with --target-csv [default: paper-ellipse, or the scene's]")
@click.option("--target-csv", type=click.Path(dir_okay=False), default=None,
              help="target velocity profile, CSV with header t,v,omega (the target 'csv'; --target may be omitted)")
@click.option("--scenario", type=click.Choice(SCENARIO_NAMES), default=None,
              help="scene (enclose_env.scenarios): its target motion (unless --target or --target-csv is "
                   "given), obstacles and safety radii; the strategies that plan around obstacles keep clear "
                   "of them, the others are refused")
@click.option("--n-robots", type=click.IntRange(1, MAX_ROBOTS), default=5, show_default=True)
@click.option("--fov-deg", type=PerRobot(0, 180, lo_open=True, hi_open=True), default=30.0, show_default=True,
              help="camera half-angle beta, degrees: one value, or one per robot (e.g. 20,30,45,30,30)")
@click.option("--camera-offset-deg", type=PerRobot(-180, 180), default=0.0, show_default=True,
              help="camera mounting offset from the paper's axis, degrees: one value or one per robot")
@click.option("--max-speed", type=PerRobot(0, MAX_SPEED, lo_open=True), default=None,
              help="robot speed limit, m/s, one value or one per robot (strategies that bound their references "
                   "by it)  [default: none]")
@click.option("--max-turn-rate-deg", type=PerRobot(0, math.degrees(MAX_TURN_RATE), lo_open=True), default=None,
              help="robot turn-rate limit, deg/s, one value or one per robot  [default: none]")
@click.option("--d0", type=click.FloatRange(0, MAX_LENGTH, min_open=True), default=5.0, show_default=True, callback=_positive,
              help="prescribed formation radius d_0, m")
@click.option("--alpha", type=click.FloatRange(0.0, 1.0), default=0.5, show_default=True,
              help="eq. 43 weight (combined): 0 gives variable-scale, 1 gives variable-angles")
@click.option("--target-radius", type=float, default=0.0, show_default=True, callback=_nonneg,
              help="target size R, m (eq. 44)")
@click.option("--robot-safety-radius", type=float, default=None, callback=_nonneg,
              help="R_r, m (eq. 45-46)  [default: 0, or the scene's]")
@click.option("--target-safety-radius", type=float, default=None, callback=_nonneg,
              help="R_t, m (eq. 45)  [default: 0, or the scene's]")
@click.option("--obstacle-margin", type=float, default=None, callback=_nonneg,
              help="clearance kept between each robot's safety disc and the scene's obstacles, m "
                   "(variable-scale)  [default: 0.05]")
@click.option("--fov-margin-deg", "--fov-margin", "fov_margin_deg", default="0", show_default=True, metavar="DEG|auto",
              help="plan with beta - margin (safety margin of Section IV-E), degrees; 'auto' derives it from "
                   "the noise options below (baselines.expert.auto_fov_margin)")
@click.option("--bearing-noise-deg", type=click.FloatRange(0, 180), default=0.0, show_default=True,
              help="camera bearing noise std, degrees (for --fov-margin auto)")
@click.option("--range-noise", type=click.FloatRange(0, MAX_LENGTH), default=0.0, show_default=True,
              help="range noise std, m (for --fov-margin auto)")
@click.option("--velocity-noise", type=(float, float), default=(0.0, 0.0), show_default=True,
              metavar="SIGMA_V SIGMA_OMEGA_DEG", help="noise std on the told target velocities (for --fov-margin auto)")
@click.option("--kappa-max", type=float, default=None, callback=_nonneg,
              help="curvature bound kappa_t_max, 1/m (online strategies; default: measured on the target)")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="write the plan as NPZ (t, target, target_vel, ref_pose, ref_vel, d, theta, beta, meta)")
@click.option("--json", "as_json", is_flag=True, help="print a one-line JSON summary")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False), default=None,
              help="draw the plan (motion, kappa/theta, beta, v, omega) as PNG into this folder")
def plan(strategy, target, target_csv, scenario, n_robots, fov_deg, camera_offset_deg, max_speed, max_turn_rate_deg,
         d0, alpha, target_radius, robot_safety_radius,
         target_safety_radius, obstacle_margin, fov_margin_deg, bearing_noise_deg, range_noise, velocity_noise,
         kappa_max, out, as_json, plot_dir):
    check_writable(out, "--out")
    check_writable(plot_dir, "--plot", folder=True)
    rad = math.pi / 180.0
    cfg = EnvConfig(n_robots=n_robots, fov_half_angle=per_robot(fov_deg, n_robots, "--fov-deg", rad),
                    camera_offset=per_robot(camera_offset_deg, n_robots, "--camera-offset-deg", rad), formation_radius=d0,
                    bearing_noise_std=math.radians(bearing_noise_deg), range_noise_std=range_noise,
                    velocity_noise_std=(velocity_noise[0], math.radians(velocity_noise[1])))
    obstacles: tuple = ()
    if scenario is not None:
        cfg = scenario_config(scenario, cfg)
        obstacles = cfg.obstacles
        if robot_safety_radius is None:
            robot_safety_radius = cfg.robot_safety_radius
        if target_safety_radius is None:
            target_safety_radius = cfg.target_safety_radius
    if strategy is None:
        strategy = "variable-scale" if obstacles else "constant-scale"
    # an infeasible plan raises InfeasiblePlanError: exit 3 through the error boundary, nothing written
    target = resolve_target(target, target_csv, cfg.target if scenario else "paper-ellipse")
    motion = from_csv(target_csv) if target == "csv" else make_target(target)
    angles = default_formation_angles(n_robots)
    margin = resolve_fov_margin(fov_margin_deg, cfg, strategy)
    extra = {"obstacles": obstacles} if obstacles else {}
    if obstacle_margin is not None:
        extra["obstacle_margin"] = obstacle_margin
    if max_speed is not None:
        extra["max_speed"] = np.asarray(per_robot(max_speed, n_robots, "--max-speed"), dtype=float)
    if max_turn_rate_deg is not None:
        extra["max_turn_rate"] = np.asarray(per_robot(max_turn_rate_deg, n_robots, "--max-turn-rate-deg", rad), dtype=float)
    p = make_plan(strategy, motion, formation_radii=d0, formation_angles=angles,
                  fov_half_angle=planning_fov_half_angle(cfg), kappa_max=kappa_max, target_radius=target_radius,
                  robot_safety_radius=robot_safety_radius or 0.0, target_safety_radius=target_safety_radius or 0.0,
                  alpha=alpha, fov_margin=margin, **extra)
    target = motion
    arrays = plan_arrays(p, target)
    info = plan_summary(p, arrays)
    if scenario is not None:
        info.update(scenario=scenario, n_obstacles=len(obstacles),
                    **{k: p.meta[k] for k in ("d_wall_min", "min_obstacle_clearance", "obstacle_margin") if k in p.meta})
    if out:
        save_plan_file(out, arrays)
    if plot_dir:
        draw_plan(p, target, Path(plot_dir) / f"plan_{strategy}.png", arrays)
    if as_json:
        click.echo(json_line(info))
    else:
        click.echo(f"strategy        {info['strategy']} ({'online' if info['online'] else 'offline'})")
        click.echo(f"target          {target.name}, T = {target.t.size}, N = {n_robots}")
        if info["kappa_L"] is not None:
            d_c = "inf (straight target)" if info["d_c"] is None else f"{info['d_c']:.4f} m"
            click.echo(f"kappa_L         {info['kappa_L']:.4f} 1/m   d_c = {d_c}")
        click.echo("theta_c (deg)   " + " ".join(f"{x:.2f}" for x in info["theta_c_deg"]))
        if scenario is not None:
            m = p.meta
            room = (f"d_max >= {m['d_wall_min']:.4f} m, scale {m['d_r_min']:.4f}-{m['d_r_max']:.4f} m, least clearance "
                    f"beyond the safety discs {m['obstacle_margin'] + m['min_obstacle_clearance']:.4f} m"
                    if "d_wall_min" in m else "none in this scene")
            click.echo(f"scene           {scenario}: {len(obstacles)} obstacles; {room}")
        click.echo(f"min FOV margin  {info['min_fov_margin_deg']:.4f} deg (planned with a margin of "
                   f"{math.degrees(margin):.4f} deg{', auto' if str(fov_margin_deg).lower() == 'auto' else ''})")
        click.echo(f"solve time      {info['solve_time_s'] * 1e3:.1f} ms")
        if out:
            click.echo(f"wrote           {out}")


@click.command("figures", cls=GuardedCommand, short_help="Draw the paper's Fig. 4-8 (the planner) as PNGs.", help="Draw the paper's Fig. 4-8 (ellipse scenario, N = 5, beta = 30 deg, d_0 = 5 m) as PNGs into OUTDIR.")
@click.argument("outdir", type=click.Path(file_okay=False))
@click.option("--no-progress", is_flag=True, help="hide the progress bar")
def figures(outdir, no_progress):
    check_writable(outdir, "OUTDIR", folder=True)
    for p in draw_planner_figures(outdir, progress=not no_progress):
        click.echo(str(p))
