"""Rewrite the tables in README.md and docs/ that mirror the code.

Two tables are generated, each between a pair of HTML comment markers that stay in the page:

* ``<!-- cli-commands -->`` (README.md, docs/cli.md): every ``enclose`` subcommand registered in
  ``enclose_cli.main.SUBCOMMANDS`` (with a group's own subcommands) and its click help summary;
* ``<!-- obs-fields -->`` (docs/environment.md): the per-robot observation layout,
  ``enclose_env.core.OBS_FIELDS`` in order, with the description of each field in ``OBS_DOCS`` below.

Run ``python docs/build_docs.py`` after changing either; ``tests/test_readme.py`` fails while a page
is stale and names this command. Adding an observation field means adding its line to ``OBS_DOCS``
(the build refuses a field without one, so the table can never silently lose a row).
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

#: observation field -> (range it takes in practice, meaning). Every entry is clipped to the Box bound.
OBS_DOCS: dict[str, tuple[str, str]] = {
    "bearing": ("[-1, 1)", "target's angle in the image beta_ti / pi (eq. 14)"),
    "fov_margin": ("[-1 - pi/beta, 1]", "(beta_usable - \\|beta_ti\\|) / beta; < 0 outside the FOV"),
    "range": ("[0, 10]", "distance to the target / observation_scale (20 m)"),
    "target_fx": ("[-10, 10]", "target position in the robot frame, forward / observation_scale"),
    "target_fy": ("[-10, 10]", "target position in the robot frame, left / observation_scale"),
    "target_cos_heading": ("[-1, 1]", "cos(phi_t - phi_i)"),
    "target_sin_heading": ("[-1, 1]", "sin(phi_t - phi_i)"),
    "target_v": ("[-10, 10]", "target's v_t / max_speed (told or estimated, see `velocity_source`)"),
    "target_omega": ("[-10, 10]", "target's omega_t / max_turn_rate (told or estimated)"),
    "target_vdot": ("[-10, 10]", "dv_t/dt / max_speed (per s)"),
    "target_omegadot": ("[-10, 10]", "d omega_t/dt / max_turn_rate (per s)"),
    "last_v": ("[-1, 1]", "own last normalised speed command"),
    "last_omega": ("[-1, 1]", "own last normalised turn-rate command"),
    "slot_fx": ("[-10, 10]", "own formation slot relative to itself, robot frame, forward / observation_scale"),
    "slot_fy": ("[-10, 10]", "own formation slot relative to itself, robot frame, left / observation_scale"),
    "slot_cos_angle": ("[-1, 1]", "cos(theta_0i) of its slot"),
    "slot_sin_angle": ("[-1, 1]", "sin(theta_0i) of its slot"),
    "slot_radius": ("(0, 10]", "d_0i / observation_scale"),
    "time_fraction": ("[0, 1]", "step k / horizon"),
}

#: page (relative to the repository root) -> the generated blocks it holds
PAGES: dict[str, tuple[str, ...]] = {
    "README.md": ("cli-commands",),
    "docs/cli.md": ("cli-commands",),
    "docs/environment.md": ("obs-fields",),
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
    from enclose_env.core import OBS_CLIP, OBS_FIELDS

    missing = [f for f in OBS_FIELDS if f not in OBS_DOCS]
    if missing:
        raise SystemExit(f"docs/build_docs.py: add a line to OBS_DOCS for the observation field(s) {missing}")
    lines = [
        f"Every entry is clipped to [-{OBS_CLIP:g}, {OBS_CLIP:g}] (the Box bound); the third column is the "
        "range it takes in practice.",
        "",
        "| # | name | typical range | meaning |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| {i} | `{f}` | {OBS_DOCS[f][0]} | {OBS_DOCS[f][1]} |" for i, f in enumerate(OBS_FIELDS)]
    return "\n".join(lines)


GENERATORS = {"cli-commands": cli_table, "obs-fields": obs_table}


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
