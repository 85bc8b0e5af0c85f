"""`testbed record`: synthetic-operator trials written as ROS 1 bags, one per trial."""

from __future__ import annotations

from pathlib import Path

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_operator, complete_world
from testbed.commands.paths import PathOption


@click.command(cls=Command)
@click.option("--world", "world_name", required=True, help="World name or YAML file.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--operator", default="p1", show_default=True, help="Synthetic operator profile (p1..p4).",
              shell_complete=complete_operator)
@click.option("--trials", type=int, default=1, show_default=True, help="Number of trials.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Base seed; trial i is seeded as `testbed run` seeds it, from (seed, operator, i).")
@click.option("--out", "out_dir", required=True, type=PathOption(readable=False, file_okay=False), help="Output folder.")
@click.option("--no-scan", is_flag=True, help="Do not simulate or record the lidar.")
@click.option("--quiet", is_flag=True, help="No progress bar (each bag's line is still printed).")
def record(world_name: str, operator: str, trials: int, seed: int, out_dir: str, no_scan: bool, quiet: bool) -> None:
    """Drive --trials trials with a synthetic operator and write one bag per trial."""
    from testbed.commands.options import check_count
    from testbed.driving import check_drivable
    from testbed.files import check_output_names, output_folders
    from testbed.maps import maps_for
    from testbed.operators import get_profile
    from testbed.runner import bag_name
    from testbed.world import load_world

    # everything that can be wrong with the options is reported before anything is simulated
    get_profile(operator)
    check_count("--trials", trials)
    world = load_world(world_name)
    maps_for(world)  # a world no trial can be driven in is refused before the folder is made
    check_drivable(world)
    names = [bag_name(world.name, operator, seed, i) for i in range(trials)]
    check_output_names(out_dir, names)  # a folder where a later bag goes is found before the first is driven

    from tqdm import tqdm

    from bridges.bag import write_trial_bag
    from testbed.runner import protocol_trial

    with output_folders(out_dir):  # made now, and removed again if it is still empty when the command fails
        for i in tqdm(range(trials), desc=f"{world.name} {operator}", unit="trial", disable=quiet, leave=False):
            trial = protocol_trial(world, operator, seed, i, lidar=not no_scan)
            path = write_trial_bag(trial, Path(out_dir) / names[i], scan=not no_scan)
            with tqdm.external_write_mode():  # the line above the bar, by click.echo like every command's output
                click.echo(f"{path}  {trial.duration:.1f} s  goals {'->'.join(trial.goal_sequence)}  "
                           f"({trial.meta['end']})")
