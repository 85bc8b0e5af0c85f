"""``testbed bridge --world W``: the PyBullet simulation as a ROS node, in step with sim time.

One loop, one thread owns the simulation: each control tick it applies the latest valid
``cmd_vel`` (a NaN or inf Twist is ignored with a warning, so the last valid command holds
until the simulation's 0.25 s timeout), steps, and publishes ``/clock``, ``odom`` and ``/tf``
every tick (50 Hz), ``scan`` whenever the lidar scans (10 Hz), and the intent topics at `rate` Hz. Time
is the tick counter times CONTROL_DT; the wall clock only paces the loop (`speed` x real time).
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from bridges.ros import IntentTopics, RateGate, check_first_reset, make_estimators, master_ready, ros_node
from bridges.ros_watch import watch_master
from testbed.protocol import DEFAULT_RATE

REANCHOR_S = 0.25


@dataclass
class SimOptions:
    """Pacing and rates of the simulation node."""

    speed: float = 1.0
    rate: float = DEFAULT_RATE
    seed: int = 0
    master_timeout: float = 5.0
    model_path: str | None = None  # for learned estimators, instead of the world's cached model
    params: dict[str, dict] = field(default_factory=dict)  # estimator -> parameters (--param)


class Inbox:
    """What the subscriber threads hand to the simulation loop: the latest command, indications."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.command: tuple[float, float] | None = None
        self.events: list[Any] = []
        self.ignored = 0
        self.topic = "cmd_vel"  # the resolved names once subscribed, for warnings
        self.goal_topic = "move_base_simple/goal"

    def on_twist(self, msg: Any) -> None:
        """The cmd_vel subscriber: keeps the latest valid command; one with NaN or inf is counted and ignored."""
        import rospy

        from bridges.ros_messages import twist_command

        command = twist_command(msg)
        if command is None:
            with self.lock:
                self.ignored += 1
            rospy.logwarn_throttle(1.0, "%s: command with NaN or inf ignored (the last valid one holds until its timeout)",
                                   self.topic)
            return
        with self.lock:
            self.command = command

    def on_indication(self, msg: Any) -> None:
        """The move_base_simple/goal subscriber: an explicit indication (one with NaN or inf is
        ignored, with a warning)."""
        import rospy

        from bridges.ros_messages import BadMessage, indication
        from testbed.features import Indication

        try:
            point = indication(msg)
        except BadMessage as bad:
            rospy.logwarn_throttle(5.0, "%s: goal ignored: %s", self.goal_topic, bad)
            return
        with self.lock:
            self.events.append(Indication(*point))

    def take(self) -> tuple[tuple[float, float] | None, tuple[Any, ...]]:
        """The command (None: no new one) and the indications since the last take, which are cleared."""
        with self.lock:
            command, events = self.command, tuple(self.events)
            self.command, self.events = None, []
        return command, events


def update_gate(rate: float) -> RateGate:
    """When the estimators update: on multiples of the period from sim time 0, as the runner's,
    and never early (sim time is exact, where a robot's stamps jitter). The first is one period
    in, where the runner's is at 0: the bridge publishes no state before its first step."""
    period_ns = int(round(1e9 / rate))
    return RateGate(period_ns, next_ns=period_ns, early_ns=0)


def run_sim_bridge(world: Any, estimator_names: Sequence[str], options: SimOptions, ros_args: Sequence[str] = ()) -> None:
    """Run the simulation node until SIGINT/SIGTERM or a ROS shutdown."""
    import numpy as np
    import rospy
    from geometry_msgs.msg import PointStamped, PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    from bridges import ros_messages as m
    from testbed.estimator import Context
    from testbed.features import FeatureStage
    from testbed.maps import maps_for

    estimators = make_estimators(estimator_names, world, options.model_path, options.params,
                                 before_prepare=functools.partial(master_ready, options.master_timeout, sim_time=True))
    from testbed import sim as simulation  # PyBullet: only once the estimators are known good

    maps = maps_for(world)
    context = Context(positions=dict(world.goals), world=world, maps=maps)
    check_first_reset(estimators, list(world.goals), context)
    sim = simulation.Simulation(world, seed=options.seed)
    try:
        sim.reset(simulation.sample_start(world, np.random.default_rng(options.seed), maps))
        dt_ns = int(round(simulation.CONTROL_DT * 1e9))
        gate = update_gate(options.rate)
        lidar = sim.lidar
        assert lidar is not None  # Simulation's default LidarConfig
        with ros_node(ros_args, master_timeout=options.master_timeout, sim_time=True) as stop:
            rospy.loginfo("testbed bridge: world %s, goals %s, %.3g x real time, estimators at %.3g Hz",
                          world.name, ", ".join(world.goals), options.speed, options.rate)
            clock_pub = rospy.Publisher("/clock", Clock, queue_size=50)
            odom_pub = rospy.Publisher("odom", Odometry, queue_size=50)
            tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=50)
            scan_pub = rospy.Publisher("scan", LaserScan, queue_size=2)
            markers = rospy.Publisher("goals", MarkerArray, queue_size=1, latch=True)
            indication_pub = rospy.Publisher("intent/indication", PointStamped, queue_size=10)
            markers.publish(m.goal_markers(dict(world.goals), m.ODOM_FRAME))
            intents = IntentTopics(estimators, list(world.goals), context)
            stage = FeatureStage(dict(world.goals), maps)
            inbox = Inbox()
            cmd_sub = rospy.Subscriber("cmd_vel", Twist, inbox.on_twist, queue_size=10)
            inbox.topic = cmd_sub.resolved_name
            goal_sub = rospy.Subscriber("move_base_simple/goal", PoseStamped, inbox.on_indication, queue_size=10)
            inbox.goal_topic = goal_sub.resolved_name
            rospy.loginfo("driven by %s (Twist); indications from %s", cmd_sub.resolved_name, goal_sub.resolved_name)
            scan = _as_recorded(sim.scan())
            events: tuple[Any, ...] = ()
            anchor_wall, anchor_tick = time.monotonic(), sim.tick
            watch_master([cmd_sub, goal_sub], stop)
            while not stop.is_set():
                command, fresh = inbox.take()
                if command is not None:
                    sim.command(*command)
                sim.step()
                ns = sim.tick * dt_ns
                for event in fresh:
                    indication_pub.publish(m.indication_point(ns, event.x, event.y, m.ODOM_FRAME))
                events += fresh
                pose = sim.pose
                clock_pub.publish(m.clock(ns))
                odom_pub.publish(m.odometry(ns, pose, sim.body_twist))
                tf_pub.publish(m.transforms(ns, pose, lidar.offset))
                if sim.scan_due():
                    scan = _as_recorded(sim.scan())
                    scan_pub.publish(m.laser_scan(
                        ns, scan, angle_min=lidar.angle_min, angle_increment=lidar.angle_increment,
                        range_min=lidar.range_min, range_max=lidar.range_max,
                        scan_time=sim.scan_every * simulation.CONTROL_DT))
                if gate.admit(ns):
                    intents.update(stage.step(sim.time, pose, sim.velocity, scan=scan, events=events))
                    events = ()
                due = anchor_wall + (sim.tick - anchor_tick) * simulation.CONTROL_DT / options.speed
                lag = due - time.monotonic()
                if lag > 0:
                    stop.wait(lag)
                elif lag < -REANCHOR_S:
                    anchor_wall, anchor_tick = time.monotonic(), sim.tick
            rospy.loginfo("testbed bridge stopping at t=%.2f s (%d cmd_vel messages with NaN/inf ignored)",
                          sim.time, inbox.ignored)
    finally:
        sim.close()


def _as_recorded(scan: np.ndarray) -> np.ndarray:
    """A scan as a trial records it and `run` hands it to estimators: float32, read-only."""
    recorded = scan.astype(np.float32)
    recorded.flags.writeable = False
    return recorded
