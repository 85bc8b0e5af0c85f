"""`testbed replay`: re-drive a recorded trial from its /cmd_vel and compare with its /odom and /scan."""

from __future__ import annotations

import sys

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_world
from testbed.commands.paths import PathOption
from testbed.errors import InputError


@click.command(cls=Command)
@click.argument("bag", type=PathOption(dir_okay=False))
@click.option("--world", "world_name", default=None, help="World name or file (default: the one the bag names).",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--check", is_flag=True, help="Exit 1 unless the replay is bit-identical to the recording.")
def replay(bag: str, world_name: str | None, check: bool) -> None:
    """Re-drive the robot with BAG's /cmd_vel and report the largest deviation from its /odom and /scan."""
    from bridges.bag import TRIAL, ns, read_trial_bag, recorded_world
    from testbed.driving import check_start_pose, replay_trial
    from testbed.maps import maps_for
    from testbed.sim import CONTROL_DT

    trial = read_trial_bag(bag)
    if trial.start_pose is None:
        raise InputError(f"{bag}: {TRIAL}: no start_pose recorded: cannot re-drive it")
    if ns(trial.control_dt) != ns(CONTROL_DT):  # the simulation steps CONTROL_DT, whatever the bag says
        raise InputError(f"{bag}: {TRIAL}: control_dt: {trial.control_dt:g} s is not the simulator's control tick "
                         f"({CONTROL_DT:g} s): cannot re-drive it")
    world = recorded_world(trial.world, trial.world_digest, bag, world_name)
    try:  # a start simulate_trial refuses (the robot cannot be reset there), or unusable lidar metadata
        check_start_pose(world, maps_for(world), trial.start_pose)
        result = replay_trial(world, trial)
    except InputError as exc:
        raise InputError(f"{bag}: {TRIAL}: {exc}") from None
    verdict = "bit-identical" if result.identical else "NOT bit-identical"
    scans = f", max range deviation {result.scan_error:.3g} m over {result.scans} scans" if result.scans else ""
    click.echo(f"{bag}: replayed {result.ticks} ticks with {result.commands} commands: "
               f"max position deviation {result.position_error:.3g} m, "
               f"max yaw deviation {result.yaw_error:.3g} rad, "
               f"max speed deviation {result.speed_error:.3g} m/s, "
               f"max yaw-rate deviation {result.yaw_rate_error:.3g} rad/s{scans} ({verdict})")
    if check and not result.identical:
        sys.exit(1)
