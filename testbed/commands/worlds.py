"""`testbed worlds`: list the known worlds."""

from __future__ import annotations

import json

import click


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
def worlds(as_json: bool) -> None:
    """List every known world: name, goals and description."""
    from testbed.world import load_world_file, world_files

    found = [load_world_file(path).summary() for _, path in sorted(world_files().items())]
    if as_json:
        click.echo(json.dumps({"worlds": found}, indent=2))
        return
    for w in found:
        goals = ", ".join(f"{k} ({x:g}, {y:g})" for k, (x, y) in w["goals"].items())
        click.echo(f"{w['name']}\n  goals: {goals}\n  {w['description']}\n")
