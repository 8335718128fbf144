"""``enclose export`` (a policy to ONNX) and ``enclose onnx-check`` (the ONNX policy against a saved
episode of the torch policy)."""

from __future__ import annotations

from pathlib import Path

import click

from enclose_cli.errors import CliError, GuardedCommand, check_writable
from enclose_cli.output import json_line


def _load_model(model: str):
    """MODEL (a policy file, a run directory or ``zoo:NAME``) -> the loaded policy; names become
    objects here only."""
    from baselines.policy_spec import parse_policy_spec

    try:
        spec = parse_policy_spec(model)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="MODEL") from None
    if spec.kind == "zoo":
        from agents.zoo.registry import load_zoo_policy

        return load_zoo_policy(spec.name)
    if spec.kind != "model":
        raise click.BadParameter(f"MODEL = {model!r} is an analytic policy; only trained models (a .safetensors file, "
                                 "a run directory or zoo:<name>) export", param_hint="MODEL")
    p = Path(model)
    if p.suffix == ".zip":
        raise click.BadParameter(f"MODEL = {model!r} is an SB3 zip; export the .safetensors file of the run "
                                 "(RUNDIR/model.safetensors)", param_hint="MODEL")
    if not (p.suffix == ".safetensors" or p.is_dir()):
        raise click.BadParameter(f"MODEL = {model!r} must be a .safetensors model file, a run directory or zoo:<name>",
                                 param_hint="MODEL")
    from agents.models.format import load_policy

    return load_policy(model)


def _require(module: str) -> None:
    from agents.models.onnx_export import require

    try:
        require(module)
    except ImportError as exc:
        raise CliError("missing dependency", f"enclose export needs {module}", str(exc).split("; ", 1)[1],
                       "install it and run the command again") from None


@click.command("export", cls=GuardedCommand, short_help="Export a trained policy to ONNX (deterministic action).")
@click.argument("model")
@click.option("-o", "--out", type=click.Path(dir_okay=False), required=True, help="ONNX file to write (.onnx).")
@click.option("--opset", type=click.IntRange(13, 21), default=17, show_default=True, help="ONNX opset of the graph.")
@click.option("--json", "as_json", is_flag=True, help="Print one line of JSON instead of the summary.")
def export(model: str, out: str, opset: int, as_json: bool) -> None:
    """Write MODEL (RUNDIR/model.safetensors, a run directory or zoo:NAME; PPO, SAC or an mlp actor)
    as one ONNX graph from a robot's observation (batch, D) float32 to its deterministic action
    (batch, 2) in [-1, 1], with the observation's clip and time mask inside the graph and the
    observation layout, action scaling and the model's description in its metadata. Needs the
    export extra (onnx, onnxruntime)."""
    if Path(out).suffix.lower() != ".onnx":
        raise click.BadParameter(f"{out!r} must end with .onnx", param_hint="-o/--out")
    _require("onnx")
    check_writable(out, "-o/--out")
    policy = _load_model(model)
    from agents.models.onnx_export import export_onnx

    path = export_onnx(policy, out, opset=opset)
    record = {"model": model, "algorithm": policy.algorithm, "out": str(path), "bytes": path.stat().st_size,
              "observation_width": len(policy.description["observation"]["fields"]), "opset": opset}
    if as_json:
        click.echo(json_line(record))
    else:
        click.echo(f"wrote {path} ({record['bytes'] / 1e3:.1f} kB): {policy.algorithm} policy, observation "
                   f"({record['observation_width']} floats) -> action (v, omega) in [-1, 1]")


@click.command("onnx-check", cls=GuardedCommand,
               short_help="Check an ONNX policy's actions against a saved episode.")
@click.argument("policy", type=click.Path(exists=True, dir_okay=False))
@click.argument("episode", type=click.Path(exists=True, dir_okay=False))
@click.option("--atol", type=click.FloatRange(0, 1, max_open=True), default=1e-5, show_default=True,
              help="Largest allowed difference of an action entry.")
@click.option("--json", "as_json", is_flag=True, help="Print one line of JSON instead of the summary.")
def onnx_check(policy: str, episode: str, atol: float, as_json: bool) -> None:
    """Replay EPISODE.npz (from `enclose simulate --policy MODEL --save`) with POLICY.onnx (from
    `enclose export MODEL`) through the torch-free runtime: the observations are rebuilt by
    driving the env with the recorded actions, and every action of the ONNX policy must match the
    recorded one within --atol. Exit status 1 when any does not, or the replay left the recorded
    poses."""
    if Path(policy).suffix.lower() != ".onnx":
        raise click.BadParameter(f"{policy!r} must end with .onnx", param_hint="POLICY")
    if Path(episode).suffix.lower() != ".npz":
        raise click.BadParameter(f"{episode!r} must end with .npz", param_hint="EPISODE")
    try:
        from agents.deploy.replay import replay_check
    except ImportError as exc:
        raise CliError("missing dependency", "enclose onnx-check", str(exc), "install it and run the command again") from None
    try:
        report = replay_check(policy, episode, atol=atol)
    except ImportError as exc:
        raise CliError("missing dependency", "enclose onnx-check", str(exc).split("; ", 1)[-1],
                       "install it and run the command again") from None
    if as_json:
        click.echo(json_line(report.as_dict()))
    else:
        verdict = "match" if report.ok else "MISMATCH"
        click.echo(f"{verdict}: {report.n_actions - report.mismatched} of {report.n_actions} actions within "
                   f"{atol:g} ({report.n_steps} steps x {report.n_robots} robots); largest difference "
                   f"{report.max_action_diff:.3g} (step {report.worst_step}, robot {report.worst_robot + 1}); "
                   f"replayed poses off by at most {report.max_pose_diff:.3g}")
    if not report.ok:
        raise SystemExit(1)
