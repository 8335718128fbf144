"""The ``enclose`` command: one click group whose subcommands live in their own modules and load lazily
(so ``enclose plan`` never imports torch).

Exit status: 0 success, 2 bad arguments (click's usage errors and our ValueErrors), 3 an infeasible
plan (``baselines.strategies.InfeasiblePlanError``).
"""

from __future__ import annotations

import importlib

import click

#: subcommand name -> "module:attribute" of a click.Command
SUBCOMMANDS = {
    "simulate": "enclose_cli.simulate:simulate",
    "plan": "enclose_cli.plan:plan",
    "figures": "enclose_cli.plan:figures",
    "robustness": "enclose_cli.robustness:robustness",
    "reproduce": "enclose_cli.robustness:reproduce",
    "train": "enclose_cli.train_eval:train",
    "evaluate": "enclose_cli.train_eval:evaluate",
    "bench": "enclose_cli.bench:bench",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx, name):
        target = SUBCOMMANDS.get(name)
        if target is None:
            return None
        module, attr = target.split(":")
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:  # a subcommand whose module is not written yet
            if exc.name and exc.name.startswith(module.split(".")[0]):
                return None
            raise
        return getattr(mod, attr)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ValueError as exc:  # our validation errors: name, value, allowed range
            if _is_infeasible(exc):
                click.echo(f"infeasible: {exc}", err=True)
                ctx.exit(3)
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(2)


def _is_infeasible(exc: BaseException) -> bool:
    try:
        from baselines.constraints import InfeasiblePlanError
    except ImportError:  # pragma: no cover - the planner is part of the distribution
        return False
    return isinstance(exc, InfeasiblePlanError)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="enclose-env")
def main():
    """Multi-robot target enclosing under camera field-of-view limits (López-Nicolás et al.)."""


if __name__ == "__main__":  # pragma: no cover
    main()
