"""`testbed show`: draw a world top-down to a PNG."""

from __future__ import annotations

from pathlib import Path

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_world
from testbed.commands.paths import PathOption


@click.command(cls=Command)
@click.option("--world", "world_name", required=True, metavar="NAME_OR_PATH",
              help="A packaged world name or a path to a YAML world file.", shell_complete=complete_world)
@click.option("--out", required=True, type=PathOption(readable=False, dir_okay=False), help="PNG file to write.")
@click.option("--field", "field_goal", metavar="GOAL", default=None,
              help="Colour the map by the geodesic distance to this goal, with contours.")
@click.option("--routes/--no-routes", default=False, help="Draw the route from the start to every goal.")
def show(world_name: str, out: str, field_goal: str | None, routes: bool) -> None:
    """Draw a world from above: obstacles, inflated free-space boundary, goals and start pose.

    A world whose start or goals are blocked or unreachable is drawn too, with a warning."""
    from testbed.draw import draw_world, save_figure
    from testbed.errors import InputError
    from testbed.files import output_file, output_folders
    from testbed.maps import check_world, maps_for
    from testbed.world import load_world

    world = load_world(world_name)
    if field_goal is not None and field_goal not in world.goals:
        raise InputError(f"--field: unknown goal {field_goal!r} (goals of {world.name} are {', '.join(world.goals)})")
    if not out.lower().endswith(".png"):
        raise InputError(f"--out: expected a .png file name, got {out!r}")
    with output_folders(Path(out).parent):  # a folder made here goes again if the drawing fails or stops
        output_file(out)  # before the drawing: a folder in the way, an input
        maps = maps_for(world, check=False)
        try:
            check_world(world, maps)
        except InputError as exc:
            click.echo(f"testbed: warning: {exc}", err=True)
        fig = draw_world(world, maps, field=field_goal, routes=routes)
        try:
            save_figure(fig, out)
        except OSError as exc:
            raise InputError(f"--out: cannot write {out} ({exc.strerror or exc})") from None
    click.echo(out)
