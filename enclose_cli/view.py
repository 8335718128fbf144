"""``enclose view``: a saved episode (and plans) as one self-contained HTML player."""

from __future__ import annotations

from pathlib import Path

import click

from enclose_cli.errors import GuardedCommand, check_writable


@click.command("view", cls=GuardedCommand, short_help="Write a saved episode as one HTML page that plays it offline.")
@click.argument("episode", type=click.Path(exists=True, dir_okay=False))
@click.argument("plans", nargs=-1, type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="HTML file to write [default: the episode's name with .html].")
@click.option("--title", default=None, help="Page title [default: policy, target and seed].")
def view(episode: str, plans: tuple[str, ...], out: str | None, title: str | None) -> None:
    """Write EPISODE.npz (from `enclose simulate --save`) and optional PLAN.npz files (from
    `enclose plan --out`) as one HTML page that plays the episode in any browser, offline: the robots
    and their FOV wedges (green: target in view, red: not), trails and planned slots, a time slider,
    and beta_ti, d_i and theta_i over time, linked to the view."""
    from enclose_env.io.plan_file import load_plan
    from enclose_env.viz.html_view import write_episode_html

    if out is None:
        out = str(Path(episode).with_suffix(".html"))
    if Path(out).suffix.lower() not in (".html", ".htm"):
        raise click.BadParameter(f"{out!r} must end with .html", param_hint="-o/--out")
    check_writable(out, "-o/--out")
    path = write_episode_html(out, episode, [load_plan(p) for p in plans], title=title)
    click.echo(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
