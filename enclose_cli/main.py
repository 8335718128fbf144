"""The ``enclose`` command: one click group whose subcommands live in their own modules and load lazily
(so ``enclose plan`` never imports torch).

Exit status: 0 success, 2 bad arguments or an expected failure (one line on stderr, see
:mod:`enclose_cli.errors`), 3 an infeasible plan. ``enclose --debug`` or ``ENCLOSE_DEBUG=1`` shows the
traceback of an expected failure.
"""

from __future__ import annotations

import importlib
import sys

import click

from enclose_cli.errors import error_boundary, usage_error_line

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
    "view": "enclose_cli.view:view",
    "study": "enclose_cli.study:study",
    "sweep": "enclose_cli.sweep:sweep",
    "evader": "enclose_cli.evader:evader",
    "export": "enclose_cli.deploy:export",
    "onnx-check": "enclose_cli.deploy:onnx_check",
    "zoo": "enclose_cli.zoo:zoo",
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

    def _command_path(self, args: list[str]) -> str:
        """``enclose SUB [SUBSUB]`` as far as ``args`` name registered commands (options skipped)."""
        words = [a for a in args if not a.startswith("-")]
        path, cmd = ["enclose"], None
        if words and words[0] in SUBCOMMANDS:
            path.append(words[0])
            try:
                cmd = self.get_command(None, words[0])
            except Exception:  # an import failure is reported by the command's own run
                cmd = None
            if isinstance(cmd, click.Group) and len(words) > 1 and words[1] in cmd.list_commands(None):
                path.append(words[1])
        return " ".join(path)

    def invoke(self, ctx):
        with error_boundary(ctx):
            return super().invoke(ctx)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """click's standalone main, except that a usage error is one line (``error: ...``), exit 2."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:  # bare `enclose`: the help, as click shows it
            exc.show()
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(usage_error_line(exc, self._command_path(sys.argv[1:] if args is None else list(args))), err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("Aborted!", err=True)
            sys.exit(1)
        except BrokenPipeError:  # output piped into `head`: not an error of ours
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(name="enclose", cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="enclose-env")
@click.option("--debug", is_flag=True, help="Show the traceback of a failure (also: ENCLOSE_DEBUG=1).")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Multi-robot target enclosing under camera field-of-view limits (López-Nicolás et al.)."""
    ctx.meta["enclose.debug"] = debug


if __name__ == "__main__":  # pragma: no cover
    main()
