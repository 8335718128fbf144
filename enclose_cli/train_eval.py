"""``enclose train`` and ``enclose evaluate`` (registered lazily by :mod:`enclose_cli.main`)."""

from __future__ import annotations

import sys
from pathlib import Path

import click


from enclose_cli.errors import GuardedCommand, check_writable

@click.command("train", cls=GuardedCommand, short_help="Train a parameter-sharing agent (SB3, BenchMARL or RLlib).")
@click.option(
    "--engine",
    type=click.Choice(["sb3", "benchmarl", "rllib"]),
    default="sb3",
    show_default=True,
    help="Training library: sb3 (ppo, sac), benchmarl (mappo, ippo; needs the marl extra) or rllib (ppo, mappo;"
    " needs the ray extra).",
)
@click.option("--algo", type=click.Choice(["ppo", "sac", "mappo", "ippo"]), required=True, help="RL algorithm.")
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Hyperparameter YAML (default: RUNDIR/config.yml with --resume, else agents/hyperparams/<algo>.yml;"
    " rllib: agents/hyperparams/rllib_ppo.yml).",
)
@click.option(
    "--timesteps",
    type=click.IntRange(min=1),
    required=True,
    help="Total time steps, counted per robot slot (one vector step = n_envs * N); PPO trains whole rollouts"
    " of n_steps * n_envs * N (at least one).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Run directory (model.zip, config.yml, command.json, checkpoints/, tb/). Defaults to the --resume directory.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Training seed.")
@click.option(
    "--warm-start",
    "warm",
    default=None,
    metavar="expert:<strategy>",
    help="Behaviour-clone this expert into the policy before RL (e.g. expert:constant-scale).",
)
@click.option("--dagger", is_flag=True, help="After BC, run DAgger iterations (settings in the YAML).")
@click.option(
    "--resume",
    type=click.Path(exists=True, file_okay=False),
    default=None,
    help="Continue the step count from the newest checkpoint (or final model) of this run directory.",
)
@click.option(
    "--trust-pickle",
    is_flag=True,
    help="Allow resuming from SB3 .zip files: loading one can run code from the file; only for files you trust.",
)
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, help="torch CPU threads.")
def train(engine, algo, config_path, timesteps, out_dir, seed, warm, dagger, resume, trust_pickle, no_progress, threads):
    """Train a parameter-sharing agent on randomised targets."""
    engines = {"sb3": ("ppo", "sac"), "benchmarl": ("mappo", "ippo"), "rllib": ("ppo", "mappo")}
    if algo not in engines[engine]:
        raise click.UsageError(f"--algo = {algo!r} is not one of {list(engines[engine])} for --engine {engine}")
    if engine == "benchmarl":
        return _train_benchmarl(algo, config_path, timesteps, out_dir, seed, warm, dagger, resume, threads)
    if engine == "rllib":
        return _train_rllib(algo, config_path, timesteps, out_dir, seed, warm, dagger, resume, threads, no_progress)
    if not no_progress:  # torch and SB3 take seconds to import on a busy machine
        click.echo("train: loading torch and Stable-Baselines3, building the envs and the model ...", err=True)
    import enclose_env.util.numerics  # noqa: F401  (before torch: its kernel paths, see there)
    import torch

    from agents.sb3.train import HYPERPARAMS_DIR
    from agents.sb3.train import train as run_train

    torch.set_num_threads(threads)
    if warm is not None:
        from baselines.policy_spec import parse_policy_spec

        try:
            warm_kind = parse_policy_spec(warm).kind
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--warm-start") from None
        if warm_kind != "expert":
            raise click.UsageError(f"--warm-start = {warm!r} must be expert:<strategy>")
    if dagger and warm is None:
        raise click.UsageError("--dagger needs --warm-start expert:<strategy>")
    if out_dir is None and resume is None:
        raise click.UsageError("give --out RUNDIR (or --resume RUNDIR)")
    if config_path is None and resume is not None and (Path(resume) / "config.yml").is_file():
        config_path = str(Path(resume) / "config.yml")  # a resumed run keeps its own settings
    config_path = config_path or str(HYPERPARAMS_DIR / f"{algo}.yml")
    check_writable(out_dir or resume, "--out", folder=True)
    path = run_train(
        algo,
        config_path,
        timesteps,
        out_dir or resume,
        seed=seed,
        warm_start_expert=warm,
        use_dagger=dagger,
        resume=resume,
        progress=not no_progress,
        argv=["enclose", *sys.argv[1:]],
        trust_pickle=trust_pickle,
    )
    click.echo(f"model: {path}")


def _train_benchmarl(algo, config_path, timesteps, out_dir, seed, warm, dagger, resume, threads):
    if warm is not None or dagger or resume is not None:
        raise click.UsageError("--warm-start, --dagger and --resume are for --engine sb3 only")
    if out_dir is None:
        raise click.UsageError("give --out RUNDIR")
    from agents.benchmarl.task import require_marl, train_run

    try:
        require_marl()
    except ImportError as exc:
        raise click.UsageError(str(exc)) from None
    import enclose_env.util.numerics  # noqa: F401  (before torch: its kernel paths, see there)
    import torch

    torch.set_num_threads(threads)
    check_writable(out_dir, "--out", folder=True)
    from enclose_env.config import EnvConfig

    # --timesteps counts robot slots as for sb3; BenchMARL counts env steps (all robots at once)
    n = int((load_yaml_task(config_path) or {}).get("n_robots", EnvConfig().n_robots))
    frames = max(1, -(-timesteps // n))
    path = train_run(algo, frames, out_dir, seed=seed, task_config=config_path, argv=["enclose", *sys.argv[1:]])
    click.echo(f"model: {path}")


def _train_rllib(algo, config_path, timesteps, out_dir, seed, warm, dagger, resume, threads, no_progress):
    if warm is not None or dagger or resume is not None:
        raise click.UsageError("--warm-start, --dagger and --resume are for --engine sb3 only")
    if out_dir is None:
        raise click.UsageError("give --out RUNDIR")
    from agents.rllib.train import load_settings, require_ray

    load_settings(config_path)  # a bad settings file fails the same with or without the extra
    try:
        require_ray()
    except ImportError as exc:
        raise click.UsageError(str(exc)) from None
    import enclose_env.util.numerics  # noqa: F401  (before torch: its kernel paths, see there)
    import torch

    from agents.rllib.train import train_rllib

    torch.set_num_threads(threads)
    check_writable(out_dir, "--out", folder=True)
    path = train_rllib(None, timesteps, out_dir, seed=seed, algo=algo, settings=config_path,
                       progress=not no_progress, argv=["enclose", *sys.argv[1:]])
    click.echo(f"model: {path}")


def load_yaml_task(config_path):
    from agents.benchmarl.task import load_task_config

    return load_task_config(config_path)


@click.command("evaluate", cls=GuardedCommand, short_help="Compare policies on one fixed bank of episodes.")
@click.option(
    "--policy",
    "policies",
    multiple=True,
    required=True,
    help="A policy: RUNDIR/model.safetensors (or RUNDIR), expert:<strategy>, zoo:<name> (enclose zoo) or rigid; repeat to compare."
    " NAME=SPEC names it in the report.",
)
@click.option(
    "--trust-pickle",
    is_flag=True,
    help="Allow SB3 .zip models: loading one can run code from the file; only for files you trust.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    required=True,
    help="Report directory (report.md, episodes.csv, summary.csv, PNGs).",
)
@click.option(
    "--n-random",
    type=click.IntRange(min=0),
    default=20,
    show_default=True,
    help="Held-out seeded random targets in the bank (besides the paper scenario).",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Bank seed: random target j gets seed EVAL_SEED_BASE + 10000 * seed + j.",
)
@click.option("--horizon", type=click.IntRange(min=1), default=None, help="Steps per episode (default 2000).")
@click.option("--no-progress", is_flag=True, help="No progress output.")
def evaluate(policies, out_dir, n_random, seed, horizon, trust_pickle, no_progress):
    """Roll every policy out on one fixed bank of episodes and write a comparison report."""
    from enclose_cli.policies import make_policy

    from agents.evaluation.evaluate import EvalBank, evaluate_policies, write_report

    named = {}
    for spec in policies:
        name, _, real = spec.partition("=") if "=" in spec and not spec.startswith("expert:") else (spec, "", spec)
        real = real or spec
        if name in named:
            raise click.UsageError(f"--policy {name!r} is given twice")
        # an expert's infeasible plans fall back to the rigid formation, reported
        named[name] = make_policy(real, trust_pickle=trust_pickle, default_fallback="rigid")
    check_writable(out_dir, "--out", folder=True)
    bank = EvalBank(n_random=n_random, seed=seed, horizon=horizon)
    result = evaluate_policies(named, bank, progress=not no_progress)
    path = write_report(result, out_dir)
    click.echo(f"report: {path}")
