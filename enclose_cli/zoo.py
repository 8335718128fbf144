"""``enclose zoo``: the trained policies shipped with the package and their cards' figures."""

from __future__ import annotations

import click

from enclose_cli.errors import GuardedCommand
from enclose_cli.output import json_line


@click.command("zoo", cls=GuardedCommand, short_help="List the shipped policies (zoo:NAME) and their figures.")
@click.argument("name", required=False)
@click.option("--json", "as_json", is_flag=True, help="Print each card as one line of JSON.")
def zoo(name: str | None, as_json: bool) -> None:
    """List the policy zoo: every entry usable as --policy zoo:NAME, with its card's summary, budget
    and paper-scenario figures. With NAME, that entry's whole card (training command, configuration,
    git revision, figures and the SHA-256 of its weights, checked here)."""
    from agents.zoo.registry import check_entry, entries

    names = [name] if name is not None else list(entries())
    cards = [check_entry(n) for n in names]
    if as_json or name is not None:
        for card in cards:
            click.echo(json_line(card, digits=None))
        return
    if not cards:
        click.echo("the zoo is empty")
        return
    for card in cards:
        fig = card["figures"].get("paper_scenario", {})
        click.echo(f"zoo:{card['name']}  {card['summary']}")
        click.echo(f"    budget: {card['budget']}")
        click.echo(f"    paper scenario (enclose simulate --policy zoo:{card['name']}): time in FOV per robot "
                   f"{fig.get('time_in_fov')} %, mean {fig.get('time_in_fov_mean')} %, all robots in view "
                   f"{fig.get('time_all_in_fov')} %, mean scale error {fig.get('scale_error_mean')} m")
