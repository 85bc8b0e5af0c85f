"""`testbed bridge`: the simulation as a ROS 1 node, or (--no-sim) the estimators as a node."""

from __future__ import annotations

import math
import os
from typing import Any, Callable

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator, complete_world
from testbed.commands.paths import PathOption
from testbed.commands.options import check_rate, param_option
from testbed.errors import InputError
from testbed.protocol import DEFAULT_RATE

MIN_SPEED, MAX_SPEED = 0.01, 1000.0
MAX_LIVE_RATE = 1000.0  # Hz: a real robot's odometry may come faster than the simulation's 50 Hz


def _positive(option: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{option}: expected a positive number, got {value:g}")
    return value


@click.command(cls=Command, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--world", "world_name", default=None, help="World name or YAML path.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--estimator", "-e", "estimators", multiple=True, help="Estimator to run (repeatable; default: boir).",
              shell_complete=complete_estimator)
@param_option
@click.option("--no-sim", is_flag=True, help="No simulation: estimate from odometry or a pose published by others.")
@click.option("--goals", "goals_file", type=PathOption(dir_okay=False), default=None,
              help="--no-sim: goals YAML file (goals: {a: [x, y], ...}) instead of --world.")
@click.option("--speed", type=float, default=None, help="Simulation speed relative to real time [default: 1.0].")
@click.option("--rate", type=float, default=DEFAULT_RATE, show_default=True, help="Estimator update rate, Hz.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Simulation seed (start-pose jitter, lidar noise) [default: 0].")
@click.option("--odom-topic", default=None, help="--no-sim: nav_msgs/Odometry topic [default: odom, /odom without __ns:=].")
@click.option("--pose-topic", default=None, help="--no-sim: geometry_msgs/PoseWithCovarianceStamped topic instead.")
@click.option("--goals-frame", default=None,
              help="--no-sim: frame of the /goals markers [default: odom, or map with --pose-topic].")
@click.option("--master-timeout", type=float, default=5.0, show_default=True, help="Seconds to wait for the ROS master.")
@click.option("--model", "model_path", type=PathOption(dir_okay=False), default=None,
              help="Model file for learned estimators (e.g. from 'testbed train'), instead of the world's cached one.")
@click.argument("ros_args", nargs=-1, metavar="[NAME:=VALUE]...")
def bridge(world_name: str | None, estimators: tuple[str, ...], param_values: tuple[str, ...], no_sim: bool,
           goals_file: str | None, speed: float | None, rate: float, seed: int | None, odom_topic: str | None,
           pose_topic: str | None, goals_frame: str | None, master_timeout: float, model_path: str | None,
           ros_args: tuple[str, ...]) -> None:
    """Run a ROS 1 node: the PyBullet simulation with live intent estimates, or with --no-sim
    the estimators alone, on a real robot's odometry. Extra NAME:=VALUE arguments are ROS
    remappings (e.g. cmd_vel:=/husky_velocity_controller/cmd_vel). See docs/ros.md.
    """
    from bridges.ros import RosMissing, require_ros
    from bridges.ros_names import check_namespace, check_remapping
    from testbed.estimator_params import parse_params

    for arg in ros_args:  # before rospy is imported, which reads them and complains on stderr
        if ":=" not in arg:
            raise InputError(f"{arg}: unexpected argument (ROS remappings look like NAME:=VALUE)")
        if arg.startswith("_") and not arg.startswith("__"):  # rospy would set it on the master, unread
            raise InputError(f"{arg}: the bridge reads no private parameters; use its options (testbed bridge --help)")
        check_remapping(arg)
    if not any(arg.startswith("__ns:=") for arg in ros_args):  # which overrides it
        check_namespace("ROS_NAMESPACE", os.environ.get("ROS_NAMESPACE", ""))
    try:
        require_ros()
    except RosMissing as exc:
        raise InputError(str(exc)) from None
    _positive("--master-timeout", master_timeout)
    if model_path is not None:  # now, not once the master answers
        from testbed.forest import require_model_file

        require_model_file(model_path)
    names = list(dict.fromkeys(estimators)) or ["boir"]
    params = parse_params(param_values, names)
    run = _run_live if no_sim else _run_sim  # each refuses the options of the other
    run(world_name=world_name, goals_file=goals_file, names=names, speed=speed, rate=rate, seed=seed,
        odom_topic=odom_topic, pose_topic=pose_topic, goals_frame=goals_frame, master_timeout=master_timeout,
        model_path=model_path, params=params, ros_args=ros_args)


def _estimator_errors(run: Callable[..., None], *args: Any) -> None:
    """`run(*args)`, with an estimator that cannot be built or prepared as bad input."""
    from testbed.plugins import EstimatorFailure

    try:
        run(*args)
    except EstimatorFailure as exc:
        raise InputError(f"--estimator: {exc}") from None


def _run_sim(*, world_name: str | None, goals_file: str | None, names: list[str], speed: float | None, rate: float,
             seed: int | None, odom_topic: str | None, pose_topic: str | None, goals_frame: str | None,
             master_timeout: float, model_path: str | None, params: dict[str, dict], ros_args: tuple[str, ...]) -> None:
    """The simulation as a node (`bridges.ros_sim`), once its options are checked."""
    for option, value, why in (("--goals", goals_file, "the simulation's goals are its world's"),
                               ("--odom-topic", odom_topic, "the simulation publishes odom itself"),
                               ("--pose-topic", pose_topic, "the simulation publishes odom itself"),
                               ("--goals-frame", goals_frame, "the simulation's goals are in its odom frame")):
        if value is not None:
            raise InputError(f"{option}: only with --no-sim ({why})")
    if world_name is None:
        raise InputError("--world: required (a world name or a YAML path; see 'testbed worlds')")
    from bridges.ros_sim import SimOptions, run_sim_bridge
    from testbed.world import load_world

    world = load_world(world_name)
    speed = 1.0 if speed is None else speed
    if not (math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):  # beyond, the loop's sleeps overflow
        raise InputError(f"--speed: expected {MIN_SPEED:g} to {MAX_SPEED:g} times real time, got {speed:g}")
    options = SimOptions(speed=speed, rate=check_rate(rate),
                         seed=0 if seed is None else seed, master_timeout=master_timeout, model_path=model_path,
                         params=params)
    _estimator_errors(run_sim_bridge, world, names, options, ros_args)


def _run_live(*, world_name: str | None, goals_file: str | None, names: list[str], speed: float | None, rate: float,
              seed: int | None, odom_topic: str | None, pose_topic: str | None, goals_frame: str | None,
              master_timeout: float, model_path: str | None, params: dict[str, dict], ros_args: tuple[str, ...]) -> None:
    """The estimators as a node on odometry or poses published by others (`bridges.ros_live`),
    once its options are checked."""
    for option, value in (("--speed", speed), ("--seed", seed)):
        if value is not None:
            raise InputError(f"{option}: only without --no-sim (there is no simulation)")
    if (world_name is None) == (goals_file is None):
        raise InputError("--no-sim: give either --world or --goals FILE.yaml")
    check_rate(rate, MAX_LIVE_RATE)
    if odom_topic is not None and pose_topic is not None:
        raise InputError("--odom-topic and --pose-topic: give one or the other")
    from bridges.ros_live import LiveOptions, run_live_bridge
    from bridges.ros_names import check_frame, check_topic

    for option, topic in (("--odom-topic", odom_topic), ("--pose-topic", pose_topic)):
        if topic is not None:
            check_topic(option, topic)
    if goals_frame is not None:
        check_frame("--goals-frame", goals_frame)

    world = maps = None
    if world_name is not None:
        from testbed.maps import maps_for
        from testbed.world import load_world

        world = load_world(world_name)
        goals, maps = dict(world.goals), maps_for(world)
    else:
        from bridges.goals_file import load_goals_file

        assert goals_file is not None  # --world or --goals, checked above
        goals = load_goals_file(goals_file)
    options = LiveOptions(odom_topic=None if pose_topic else (odom_topic or "odom"), pose_topic=pose_topic, rate=rate,
                          goals_frame=goals_frame or ("map" if pose_topic else "odom"), master_timeout=master_timeout,
                          model_path=model_path, params=params)
    _estimator_errors(run_live_bridge, goals, world, maps, names, options, ros_args)
