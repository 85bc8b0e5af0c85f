"""`testbed worlds`: list the known worlds."""

from __future__ import annotations

import click

from testbed.commands.command import Command


def _summary(name: str) -> dict:
    """A world's summary, or its name and the one-line error that keeps it from loading, with
    the distribution it comes from."""
    from testbed.errors import InputError
    from testbed.plugins import world_distribution
    from testbed.world import load_world

    try:
        summary = load_world(name).summary()
    except InputError as exc:
        summary = {"name": name, "error": str(exc)}
    return {**summary, "distribution": world_distribution(name)}


@click.command(cls=Command)
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
def worlds(as_json: bool) -> None:
    """List every known world: name, goals and description (or why a plugin's world does not
    load), then any plugin that failed to load."""
    from testbed.plugins import errors
    from testbed.report import to_json
    from testbed.world import world_files

    found = [_summary(name) for name in sorted(world_files())]
    failed = [{"entry_point": e.source.entry_point, "distribution": e.source.distribution,
               "version": e.source.version, "error": e.error} for e in errors()]
    if as_json:
        click.echo(to_json({"worlds": found, "failed_plugins": failed}).rstrip())
        return
    for w in found:
        origin = "" if w["distribution"] == "testbed" else f"  from plugin {w['distribution']}\n"
        if "error" in w:
            click.echo(f"{w['name']}\n{origin}  error: {w['error']}\n")
            continue
        goals = ", ".join(f"{k} ({x:g}, {y:g})" for k, (x, y) in w["goals"].items())
        description = "".join(f"  {line}\n" for line in w["description"].splitlines() if line.strip())
        click.echo(f"{w['name']}\n{origin}  goals: {goals}\n{description}")
    for f in failed:
        click.echo(f"plugin {f['distribution']} ({f['entry_point']}) did not load; any worlds it registers are missing:\n"
                   f"  error: {f['error']}\n")
