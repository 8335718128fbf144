"""``enclose simulate``: run one episode of a policy on a target and print the FOV and formation metrics.

With the defaults (the rigid formation, the paper's ellipse, N = 5, beta = 30 deg, d_0 = 5 m) it
reproduces the paper's Fig. 3-4: the robot at theta_0 = -108 deg keeps the target in view 100% of the
time, others lose it around t = 50 s and t = 150 s, where the ellipse's curvature peaks.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from typing import Any

import click

from enclose_env.config import (MAX_DT, MAX_LENGTH, MAX_ROBOTS, MAX_SPEED, MAX_STEPS, MAX_TURN_RATE, MIN_DT,
                                VELOCITY_SOURCES, EnvConfig)
from enclose_env.metrics import format_intervals
from enclose_env.target import TARGETS
from enclose_env.rollout import reset_perturbation, run_episode
from enclose_env.safety import DEFAULT_MARGIN, DEFAULT_RATE
from enclose_env.scenarios import SCENARIO_NAMES, scenario_fields

from enclose_cli.errors import GuardedCommand, check_writable
from enclose_cli.options import PerRobot, per_robot, resolve_target
from enclose_cli.output import json_line, round_floats

DEFAULT_DURATION = 200.0  #: s, the paper's scenario length (every built-in target)


def _default_horizon(target: str, target_csv: str | None, dt: float) -> int:
    """Steps that cover the target's whole motion: 200 s for the built-ins, the CSV's own length."""
    duration = DEFAULT_DURATION
    if target == "csv":
        from enclose_env.target import from_csv

        duration = from_csv(target_csv).duration
    return max(1, int(math.floor(duration / dt + 1e-9)))


def _build_config(opts: dict[str, Any]) -> EnvConfig:
    scene = scenario_fields(opts["scenario"]) if opts.get("scenario") else {}
    # a CSV means the csv target; else the one named, the scene's, or the paper's ellipse
    opts["target"] = resolve_target(opts["target"], opts["target_csv"], scene.get("target", "paper-ellipse"))
    scene.pop("target", None)
    horizon = opts["horizon"]
    if horizon is None:
        horizon = _default_horizon(opts["target"], opts["target_csv"], opts["dt"])
    sv, sw_deg = opts["velocity_noise"]
    n, rad = opts["n_robots"], math.pi / 180.0
    turn = opts["max_turn_rate_deg"]
    return EnvConfig(**scene).replace(
        n_robots=n,
        fov_half_angle=per_robot(opts["fov_deg"], n, "--fov-deg", rad),
        camera_offset=per_robot(opts["camera_offset_deg"], n, "--camera-offset-deg", rad),
        formation_radius=opts["d0"],
        target_radius=opts["target_radius"],
        dt=opts["dt"],
        horizon=horizon,
        max_speed=per_robot(opts["max_speed"], n, "--max-speed"),
        max_turn_rate=(EnvConfig.max_turn_rate if turn is None else per_robot(turn, n, "--max-turn-rate-deg", rad)),
        target=opts["target"],
        target_csv=opts["target_csv"],
        init_position_noise=opts["init_noise"],
        init_heading_noise=math.radians(opts["init_heading_noise_deg"]),
        bearing_noise_std=math.radians(opts["bearing_noise_deg"]),
        range_noise_std=opts["range_noise"],
        velocity_noise_std=(sv, math.radians(sw_deg)),
        latency_steps=opts["latency_steps"],
        velocity_source=opts["velocity_source"],
    )


def plan_start(core, policy):
    """The ``start`` hook of ``--start-on-plan``: a policy that follows a plan (it has ``plans`` after
    ``reset``, like the experts) starts its robots on that plan's reference poses at t = 0, the paper's
    assumption, keeping the seeded start perturbation of the reset; other policies keep the reset's
    rigid formation (the same thing for the rigid policy)."""
    from enclose_env.safety import SafetyFilteredPolicy

    if isinstance(policy, SafetyFilteredPolicy):  # the filter changes actions, not where the robots start
        policy = policy.inner
    if getattr(policy, "core", None) is core and getattr(policy, "plans", None):
        from baselines.expert import start_on_plan

        return start_on_plan(core, policy, reset_perturbation(core))
    return None


def format_report(summary: dict[str, Any], cfg: EnvConfig, policy: str, seed: int) -> str:
    """The human-readable table printed by ``enclose simulate``."""
    n = cfg.n_robots
    lines = [
        f"policy {policy} | target {cfg.target} | {summary['n_steps']} steps of dt = {cfg.dt:g} s "
        f"({summary['duration']:.1f} s) | N = {n} | beta = "
        f"{'/'.join(f'{math.degrees(b):.1f}' for b in cfg.per_robot_as_given('fov_half_angle'))} deg | "
        f"d0 = {cfg.formation_radius:g} m | seed {seed}" + (f" | {len(cfg.obstacles)} obstacles" if cfg.obstacles else ""),
        "",
        f"{'robot':>5} {'theta_0i':>9} {'in FOV':>7} {'min margin':>10} {'|d-d0| mean/max':>16} "
        f"{'|th err| mean/max':>18}  FOV violations",
        f"{'':>5} {'(deg)':>9} {'(%)':>7} {'(deg)':>10} {'(m)':>16} {'(deg)':>18}  (s)",
    ]
    for i in range(n):
        lines.append(
            f"{i + 1:>5} {summary['theta0_deg'][i]:>9.2f} {summary['time_in_fov'][i]:>7.2f} "
            f"{summary['min_fov_margin_deg'][i]:>10.2f} "
            f"{summary['scale_error_mean'][i]:>7.3f} / {summary['scale_error_max'][i]:<6.3f} "
            f"{summary['angle_error_mean_deg'][i]:>8.2f} / {summary['angle_error_max_deg'][i]:<7.2f}  "
            f"{format_intervals(summary['fov_violation_intervals'][i])}"
        )
    lines += [
        "",
        f"time in FOV: mean {summary['time_in_fov_mean']:.2f} %, all robots at once "
        f"{summary['time_all_in_fov']:.2f} %; min FOV margin {summary['min_fov_margin_deg_overall']:.2f} deg",
        f"formation error: |d - d0| mean {summary['scale_error_mean_overall']:.4f} m, max "
        f"{summary['scale_error_max_overall']:.4f} m ({100 * summary['scale_error_rel_max_overall']:.2f} % of d0); "
        f"|theta - theta0| mean {summary['angle_error_mean_deg_overall']:.3f} deg, max "
        f"{summary['angle_error_max_deg_overall']:.3f} deg",
        f"commands: peak v {summary['peak_v_overall']:.3f} m/s, peak |omega| {summary['peak_omega_deg_overall']:.2f} deg/s, "
        f"effort {summary['control_effort_overall']:.4f}, smoothness {summary['smoothness_overall']:.4f} /s; "
        f"collision steps {summary['collision_steps_overall']}",
        f"wall time {summary['wall_time_s']:.3f} s ({summary['steps_per_s']:.0f} steps/s)"
        + (f"; video {summary['video']} ({summary['video_frames']} frames)" if summary.get("video") else ""),
    ]
    if "filter_active_percent" in summary:
        lines.append(f"safety filter: changed {summary['filter_active_percent']:.2f} % of the actions; "
                     f"{summary['filter_infeasible_steps']} steps with a robot it could not keep")
    if summary.get("episode_file"):
        lines.append(f"episode file {summary['episode_file']}")
    return "\n".join(lines)


@click.command("simulate", cls=GuardedCommand, short_help="Run one episode and print time in FOV and formation errors.")
@click.option("--policy", default="rigid", show_default=True,
              help="'rigid', 'expert:<strategy>', 'zoo:<name>' (enclose zoo) or a trained model (RUNDIR/model.safetensors or RUNDIR).")
@click.option("--trust-pickle", is_flag=True,
              help="Allow an SB3 .zip model: loading one can run code from the file; only for files you trust.")
@click.option("--target", type=click.Choice(tuple(TARGETS)), default=None,
              help="Target motion  [default: paper-ellipse, or the scene's].")
@click.option("--scenario", type=click.Choice(SCENARIO_NAMES), default=None,
              help="Scene (enclose_env.scenarios): its target motion (unless --target is given), obstacles and "
                   "occlusion; expert:variable-scale plans around the obstacles, other policies meet them.")
@click.option("--target-csv", type=click.Path(dir_okay=False), default=None,
              help="Target velocity profile, CSV with header t,v,omega (the target 'csv'; --target may be omitted).")
@click.option("--target-policy", type=click.Path(dir_okay=False), default=None,
              help="With an evasive --target: a trained target policy (enclose evader's OUTDIR/learned/"
                   "evader.safetensors) steers it instead of its scripted law.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--n-robots", type=click.IntRange(1, MAX_ROBOTS), default=5, show_default=True)
@click.option("--fov-deg", type=PerRobot(0, 180, lo_open=True, hi_open=True), default=30.0, show_default=True,
              help="FOV half-angle beta (deg): one value, or one per robot (e.g. 20,30,45,30,30).")
@click.option("--camera-offset-deg", type=PerRobot(-180, 180), default=0.0, show_default=True,
              help="Camera mounting offset from the paper's axis (deg): one value or one per robot.")
@click.option("--d0", type=click.FloatRange(0, MAX_LENGTH, min_open=True), default=5.0, show_default=True, help="Formation radius d_0 (m).")
@click.option("--target-radius", type=click.FloatRange(0, MAX_LENGTH), default=0.0, show_default=True, help="Target size R (m), Sec. IV-F.")
@click.option("--dt", type=click.FloatRange(MIN_DT, MAX_DT), default=0.1, show_default=True, help="Control period (s).")
@click.option("--horizon", type=click.IntRange(1, MAX_STEPS), default=None, help="Steps [default: the target's 200 s, or the CSV's length].")
@click.option("--max-speed", type=PerRobot(0, MAX_SPEED, lo_open=True), default=1.5, show_default=True,
              help="Robot speed limit (m/s): one value or one per robot.")
@click.option("--max-turn-rate-deg", type=PerRobot(0, math.degrees(MAX_TURN_RATE), lo_open=True), default=None,
              help="Robot turn-rate limit (deg/s): one value or one per robot  [default: 57.3, i.e. the config's 1 rad/s].")
@click.option("--init-noise", type=click.FloatRange(0, MAX_LENGTH), default=0.0, show_default=True, help="Start position noise std (m).")
@click.option("--init-heading-noise-deg", type=click.FloatRange(0, 180), default=0.0, show_default=True,
              help="Start heading noise std (deg).")
@click.option("--velocity-source", type=click.Choice(VELOCITY_SOURCES), default="exact", show_default=True)
@click.option("--bearing-noise-deg", type=click.FloatRange(0, 180), default=0.0, show_default=True, help="Camera bearing noise std (deg).")
@click.option("--range-noise", type=click.FloatRange(0, MAX_LENGTH), default=0.0, show_default=True, help="Range noise std (m).")
@click.option("--velocity-noise", type=(float, float), default=(0.0, 0.0), show_default=True,
              metavar="SIGMA_V SIGMA_OMEGA_DEG", help="Noise std on the told target (v m/s, omega deg/s).")
@click.option("--latency-steps", type=click.IntRange(0, MAX_STEPS), default=0, show_default=True, help="Measurement delay (steps).")
@click.option("--fov-margin", "fov_margin", default=None, metavar="DEG|auto",
              help="Expert planning margin on the FOV (deg), or 'auto' to derive it from the noise options "
                   "(baselines.expert.auto_fov_margin)  [default: 0.25].")
@click.option("--delay-compensation/--no-delay-compensation", default=True, show_default=True,
              help="Experts: move each delayed measurement to the present before tracking (with --latency-steps).")
@click.option("--video", type=click.Path(dir_okay=False), default=None,
              help="Write the episode to a .mp4 (imageio-ffmpeg, the render extra) or .gif file.")
@click.option("--video-fps", type=click.FloatRange(0, 120, min_open=True), default=20.0, show_default=True)
@click.option("--video-speed", type=click.FloatRange(0, 1000, min_open=True), default=10.0, show_default=True,
              help="Simulated seconds per video second.")
@click.option("--start-on-plan/--start-on-rigid", default=True, show_default=True,
              help="Start a plan-following policy's robots on its plan at t = 0 (the paper's assumption) "
                   "or on the rigid formation.")
@click.option("--safety-filter", is_flag=True,
              help="Pass the policy's actions through the FOV safety filter (the smallest change that keeps the target in view).")
@click.option("--safety-filter-rate", type=click.FloatRange(0, 100, min_open=True), default=DEFAULT_RATE, show_default=True,
              help="The filter's class-K rate (1/s): the FOV margin may shrink at most this fast (rate * dt < 1).")
@click.option("--safety-filter-margin-deg", type=click.FloatRange(0, 180), default=math.degrees(DEFAULT_MARGIN),
              show_default=True, help="FOV kept free by the filter for one control period's error (deg).")
@click.option("--save", type=click.Path(dir_okay=False), default=None,
              help="Write the episode (poses, actions, bearings, in-FOV flags, config) to an .npz file "
                   "(format: docs/file-formats.md).")
@click.option("--json", "as_json", is_flag=True, help="Print one line of JSON instead of the table.")
@click.option("--progress/--no-progress", default=None, help="Progress bar [default: only on a terminal].")
def simulate(**opts: Any) -> None:
    """Run one episode of a policy on a target and print per-robot time-in-FOV and formation errors
    (robots numbered 1..N as in the paper); ``--save`` keeps every step in an episode file."""
    cfg = _build_config(opts)
    video = _video_path(opts["video"])
    save = opts["save"]
    if save is not None and Path(save).suffix.lower() != ".npz":
        raise click.BadParameter(f"{save!r} must end with .npz", param_hint="--save")
    check_writable(save, "--save")
    from baselines.policy_spec import parse_policy_spec

    from enclose_cli.policies import make_policy

    try:
        spec = parse_policy_spec(opts["policy"])
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--policy") from None
    kw: dict[str, Any] = {"trust_pickle": True} if opts["trust_pickle"] else {}
    if spec.kind == "expert":
        from baselines.expert import resolve_fov_margin

        kw["delay_compensation"] = opts["delay_compensation"]
        if opts["fov_margin"] is not None:
            try:
                kw["fov_margin"] = resolve_fov_margin(opts["fov_margin"], cfg, spec.strategy)
            except ValueError as exc:
                raise click.BadParameter(str(exc), param_hint="--fov-margin") from None
    target_policy = None
    if opts["target_policy"] is not None:
        if not TARGETS[cfg.target].reactive:
            evasive = [n for n, s in TARGETS.items() if s.reactive]
            raise click.BadParameter(f"needs an evasive --target (one of {evasive}), got {cfg.target!r}",
                                     param_hint="--target-policy")
        from agents.models.format import load_policy

        target_policy = load_policy(opts["target_policy"], agent="target")
    policy = make_policy(spec, **kw)
    if opts["safety_filter"]:
        from enclose_env.safety import FovSafetyFilter, SafetyFilteredPolicy

        try:
            sf = FovSafetyFilter(cfg, opts["safety_filter_rate"], math.radians(opts["safety_filter_margin_deg"]))
        except ValueError as exc:
            hint = "--safety-filter-rate" if "rate" in str(exc).split("=")[0] else "--safety-filter-margin-deg"
            raise click.BadParameter(str(exc), param_hint=hint) from None
        policy = SafetyFilteredPolicy(policy, sf)
    summary, res = run_episode(
        cfg, policy, opts["seed"], start=plan_start if opts["start_on_plan"] else None,
        video=video, video_fps=opts["video_fps"], video_speed=opts["video_speed"], progress=opts["progress"],
        target_policy=target_policy,
    )
    if save is not None:
        from enclose_env.io.episode import save_episode

        summary["episode_file"] = str(save_episode(save, res, policy=opts["policy"], seed=opts["seed"],
                                                       target_policy=opts["target_policy"]))
    if opts["as_json"]:
        # the config exactly (it must rebuild the run), the measured figures without float noise
        record = {"policy": opts["policy"], "seed": opts["seed"], "config": cfg.to_dict(), "metrics": round_floats(summary)}
        click.echo(json_line(record, digits=None))
    else:
        click.echo(format_report(summary, cfg, opts["policy"], opts["seed"]))


def _video_path(video: str | None) -> str | None:
    """The video file that will be written, checked before the episode runs. Without imageio-ffmpeg an
    .mp4 becomes a .gif beside it; that is said on stderr in one line."""
    if video is None:
        return None
    path = Path(video)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise click.BadParameter(f"{video!r} must end with .mp4 or .gif", param_hint="--video")
    if path.suffix.lower() == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        path = path.with_suffix(".gif")
        click.echo(f"note: imageio-ffmpeg is not installed, so the video is written as a GIF: {path} "
                   '(for MP4: pip install "enclose-env[render]")', err=True)
    check_writable(path, "--video")
    return str(path)
