"""`testbed drive`: drive the Husky yourself with the arrow keys, and record the trial.

The physics runs in the usual DIRECT simulation (so a keyboard trial replays bit-identically
like any other); a PyBullet GUI window mirrors it, shows the goal to drive to, and supplies
the keyboard. The keys go through the same joystick model as the synthetic operators.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_world
from testbed.commands.paths import PathOption
from testbed.errors import InputError

if TYPE_CHECKING:
    from testbed.driving import Recorder
    from testbed.maps import WorldMaps
    from testbed.world import World


QUIT_KEYS = (ord("q"), 27)


def display_problem() -> str | None:
    """Why PyBullet's GUI cannot open a window here, or None: it needs an X display on Linux
    (elsewhere the platform provides one)."""
    if not sys.platform.startswith("linux"):
        return None
    if not os.environ.get("DISPLAY"):
        return "no display ($DISPLAY is not set)"
    problem = x_display_problem(os.environ["DISPLAY"])
    return problem and f"cannot open the display $DISPLAY={os.environ['DISPLAY']!r}: {problem}"


def x_display_problem(display: str) -> str | None:
    """Why the X display `display` ("[host]:N[.screen]") cannot be reached, or None: PyBullet
    prints its own chatter and exits 1 when it cannot open one."""
    import socket

    host, colon, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not colon or not number.isdigit():
        return "not an X display name (expected [host]:N, e.g. :0)"
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(2.0)
                try:
                    s.connect(f"/tmp/.X11-unix/X{number}")
                except OSError:
                    s.connect(f"\0/tmp/.X11-unix/X{number}")  # Linux's abstract socket
        else:
            socket.create_connection((host, 6000 + int(number)), timeout=2.0).close()
    except OSError as exc:
        return f"no X server answers there ({exc.strerror or exc})"
    return None


def free_bag_path(out: Path, world: str, seed: int) -> Path:
    """The first unused `<world>-keyboard-s<seed>-NNN.bag` in `out`."""
    from testbed.runner import bag_name

    index = 0
    while (out / bag_name(world, "keyboard", seed, index)).exists():
        index += 1
    return out / bag_name(world, "keyboard", seed, index)


@click.command(cls=Command)
@click.option("--world", "world_name", required=True, help="World name or YAML file.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--out", "out_dir", default=None, type=PathOption(readable=False, file_okay=False),
              help="Record the trial as a bag in this folder.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the start pose, task and lidar noise.")
@click.option("--no-scan", is_flag=True, help="Do not simulate or record the lidar.")
def drive(world_name: str, out_dir: str | None, seed: int, no_scan: bool) -> None:
    """Drive the Husky with the arrow keys in the PyBullet GUI (q or Esc stops)."""
    from bridges.bag import write_trial_bag
    from testbed.driving import plan_trial
    from testbed.files import output_folders
    from testbed.world import load_world

    world = load_world(world_name)  # a bad world is named first: it fails with a display too
    problem = display_problem()
    if problem:
        raise InputError(f"drive: {problem}: the PyBullet GUI needs one (use 'testbed record' for synthetic "
                         "operators)")
    maps, start, sequence = plan_trial(world, seed)
    with output_folders(out_dir):  # checked before the drive, and removed again if it fails
        rec = _drive(world, maps, start, sequence, seed, lidar=not no_scan)
        trial = rec.trial("keyboard", seed, 0, {})
        click.echo(f"{trial.duration:.1f} s, goals {'->'.join(sequence)} ({rec.end})")
        if out_dir and not rec.cmds:  # a bag without commands cannot be re-driven: run and replay refuse it
            click.echo("testbed: stopped before the first command: no bag written", err=True)
            raise click.exceptions.Exit(0)  # out of the block, so that a folder made for the bag goes again
        if out_dir:
            path = write_trial_bag(trial, free_bag_path(Path(out_dir), world.name, seed), scan=not no_scan)
            click.echo(f"recorded {path}")


def _drive(world: World, maps: WorldMaps, start: tuple[float, float, float], sequence: tuple[str, ...], seed: int,
           lidar: bool) -> Recorder:
    """The keyboard drive itself, paced to real time, until the last goal, q or Esc: its Recorder."""
    from testbed import sim as simulation
    from testbed.driving import COMMAND_EVERY, Recorder
    from testbed.joystick import Joystick, key_axes

    dt = simulation.CONTROL_DT
    sim = simulation.Simulation(world, seed=seed, lidar=simulation.LidarConfig() if lidar else None)
    viewer = _Viewer(world, sim)
    try:
        sim.reset(start)
        rec = Recorder(world, maps, sim, start, sequence, lidar=lidar)
        stick = Joystick()
        viewer.show_goal(rec.intent.current)
        began = time.perf_counter()
        tick = 0
        while True:
            change = rec.observe(tick)
            if change == "done":
                break
            if change is not None:
                viewer.show_goal(rec.intent.current)
            if tick % COMMAND_EVERY == 0:
                keys = viewer.keys()
                if keys is None or any(k in keys for k in QUIT_KEYS):
                    rec.end = "stopped"
                    break
                rec.command(tick, *stick.move(*key_axes(keys), COMMAND_EVERY * dt))
            sim.step()
            tick += 1
            viewer.follow()
            lag = began + tick * dt - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
    finally:
        viewer.close()
        sim.close()
    return rec


class _Viewer:
    """A GUI client that mirrors the simulated robot, marks the goals and reads the keyboard."""

    def __init__(self, world, sim, gui: bool = True):
        import pybullet as p

        from testbed.robot import Husky
        from testbed.sim import build_world

        self.p, self.sim = p, sim
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        c = self.client
        p.configureDebugVisualizer(p.COV_ENABLE_KEYBOARD_SHORTCUTS, 0, physicsClientId=c)
        p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        build_world(c, world)
        self.robot = Husky(c)
        self.goals = list(world.goals.items())
        for name, (x, y) in self.goals:
            marker = p.createVisualShape(p.GEOM_CYLINDER, radius=0.3, length=0.02, rgbaColor=(0.9, 0.2, 0.2, 0.8),
                                         physicsClientId=c)
            p.createMultiBody(0.0, baseVisualShapeIndex=marker, basePosition=(x, y, 0.01), physicsClientId=c)
            p.addUserDebugText(name, (x, y, 0.6), textColorRGB=(0.8, 0.1, 0.1), textSize=2.0, physicsClientId=c)
        self.banner = -1
        self.follow()

    def show_goal(self, goal: int) -> None:
        name, (x, y) = self.goals[goal]
        self.banner = self.p.addUserDebugText(f"drive to {name}", (x, y, 1.2), textColorRGB=(0.1, 0.5, 0.1),
                                              textSize=2.5, replaceItemUniqueId=self.banner,
                                              physicsClientId=self.client)

    def keys(self) -> set[int] | None:
        """Keys held down now, or None once the window is closed."""
        if not self.p.isConnected(self.client):
            return None
        events = self.p.getKeyboardEvents(physicsClientId=self.client)
        return {k for k, state in events.items() if state & (self.p.KEY_IS_DOWN | self.p.KEY_WAS_TRIGGERED)}

    def follow(self) -> None:
        """Put the mirrored robot where the simulated one is and keep the camera behind it."""
        p, c = self.p, self.client
        if not p.isConnected(c):
            return
        position, orientation = p.getBasePositionAndOrientation(self.sim.robot.body, physicsClientId=self.sim.client)
        p.resetBasePositionAndOrientation(self.robot.body, position, orientation, physicsClientId=c)
        yaw = self.sim.pose[2]
        p.resetDebugVisualizerCamera(5.0, math.degrees(yaw) - 90.0, -35.0, (position[0], position[1], 0.0),
                                     physicsClientId=c)

    def close(self) -> None:
        if self.p.isConnected(self.client):
            self.p.disconnect(self.client)
