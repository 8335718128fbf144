"""Rewrite the tables in README.md and docs/ that mirror the code.

Four blocks are generated, each between a pair of HTML comment markers that stay in the page:

* ``<!-- cli-commands -->`` (README.md, docs/cli.md): every ``enclose`` subcommand registered in
  ``enclose_cli.main.SUBCOMMANDS`` (with a group's own subcommands) and its click help summary;
* ``<!-- obs-fields -->`` (docs/environment.md, docs/deploying.md): the per-robot observation layout,
  ``enclose_env.core.OBS_FIELDS`` in order, with the description of each field in
  ``enclose_env.core.OBS_DOCS`` (``enclose_env.core.observation_table``);
* ``<!-- target-obs-fields -->`` (docs/evader.md): the target agent's observation layout
  (``enclose_env.evader.target_observation_table``);
* ``<!-- simulate-sample -->`` (docs/environment.md): what ``enclose simulate`` prints with its
  defaults (less the wall-time line).

Run ``python docs/build_docs.py`` after changing either; ``tests/test_readme.py`` fails while a page
is stale and names this command. Adding an observation field means adding its line to ``OBS_DOCS``
(the core refuses to import without one, so the table can never silently lose a row).
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

#: page (relative to the repository root) -> the generated blocks it holds
PAGES: dict[str, tuple[str, ...]] = {
    "README.md": ("cli-commands",),
    "docs/cli.md": ("cli-commands",),
    "docs/environment.md": ("obs-fields", "simulate-sample"),
    "docs/evader.md": ("target-obs-fields",),
    "docs/deploying.md": ("obs-fields",),
}

COMMAND = "python docs/build_docs.py"


def cli_rows() -> list[tuple[str, str]]:
    """(command line, help summary) for every registered subcommand, a group's children included."""
    import click

    from enclose_cli.main import SUBCOMMANDS

    rows = []
    for name, target in SUBCOMMANDS.items():
        module, attr = target.split(":")
        cmd = getattr(importlib.import_module(module), attr)
        if isinstance(cmd, click.Group):
            rows.append((f"enclose {name}", cmd.get_short_help_str(limit=300)))
            for sub in cmd.list_commands(None):
                rows.append((f"enclose {name} {sub}", cmd.get_command(None, sub).get_short_help_str(limit=300)))
        else:
            rows.append((f"enclose {name}", cmd.get_short_help_str(limit=300)))
    return rows


def cli_table() -> str:
    lines = ["| command | what it does |", "| --- | --- |"]
    bar = "\\|"
    lines += [f"| `{c}` | {h.replace('|', bar)} |" for c, h in cli_rows()]
    return "\n".join(lines)


def obs_table() -> str:
    from enclose_env.core import OBS_CLIP, observation_table

    lines = [
        f"Every entry is clipped to [-{OBS_CLIP:g}, {OBS_CLIP:g}] (the Box bound); the third column is the "
        "range it takes in practice; *held*: with camera sensing the field keeps the robot's last "
        "measurement while its camera does not see the target (see below). Preview rows exist only with "
        "`preview_steps` = K > 0 (j = 1..K).",
        "",
        observation_table(),
    ]
    return "\n".join(lines)


def target_obs_table() -> str:
    from enclose_env.evader import target_observation_table

    return target_observation_table()


def simulate_sample() -> str:
    """What ``enclose simulate`` prints with its defaults (the paper's Fig. 3-4), less the wall-time
    line, which differs from run to run."""
    from click.testing import CliRunner

    from enclose_cli.main import main as cli

    result = CliRunner().invoke(cli, ["simulate"], catch_exceptions=False)
    if result.exit_code != 0:
        raise SystemExit(f"docs/build_docs.py: enclose simulate exited {result.exit_code}: {result.output}")
    lines = [line for line in result.output.splitlines() if not line.startswith("wall time ")]
    return "```\n" + "\n".join(lines).rstrip() + "\n```"


GENERATORS = {"cli-commands": cli_table, "obs-fields": obs_table, "target-obs-fields": target_obs_table,
              "simulate-sample": simulate_sample}


def render(text: str, blocks: tuple[str, ...], cache: dict[str, str]) -> str:
    """``text`` with each named block between its markers replaced by the generated table."""
    for block in blocks:
        pattern = re.compile(rf"(<!-- {block} -->\n)(?:.*?\n)?(<!-- /{block} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"docs/build_docs.py: markers <!-- {block} --> ... <!-- /{block} --> not found")
        if block not in cache:
            cache[block] = GENERATORS[block]()
        text = pattern.sub(lambda m: m.group(1) + cache[block] + "\n" + m.group(2), text)
    return text


def build() -> dict[str, tuple[str, str]]:
    """page -> (current text, generated text)."""
    cache: dict[str, str] = {}
    out = {}
    for page, blocks in PAGES.items():
        current = (ROOT / page).read_text()
        out[page] = (current, render(current, blocks, cache))
    return out


def main() -> None:
    for page, (current, new) in build().items():
        if new != current:
            path = ROOT / page
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(new)
            os.replace(tmp, path)
            print(f"rewrote {page}")


if __name__ == "__main__":
    main()
