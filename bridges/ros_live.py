"""``testbed bridge --no-sim``: the estimators as a ROS node for a real robot or a bag.

Subscribes odometry (nav_msgs/Odometry) or a pose (geometry_msgs/PoseWithCovarianceStamped,
velocity by finite differences between consecutive messages), runs the shared feature stage
and the estimators at `rate` Hz of message time, and publishes the intent topics. Message time
is the header stamp (the receive time when a publisher leaves it at zero).
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

from bridges.ros import IntentTopics, RateGate, check_first_reset, make_estimators, master_ready, publish, ros_node
from bridges.ros_watch import watch_master
from testbed.geometry import wrap
from testbed.protocol import DEFAULT_RATE


@dataclass
class LiveOptions:
    """What the live node listens to and how often the estimators update."""

    odom_topic: str | None = "odom"  # relative: under the node's namespace
    pose_topic: str | None = None
    rate: float = DEFAULT_RATE
    goals_frame: str = "odom"
    master_timeout: float = 5.0
    model_path: str | None = None  # for learned estimators, instead of the world's cached model
    params: dict[str, dict] = field(default_factory=dict)  # estimator -> parameters (--param)


class LiveBridge:
    """Pose (and velocity) in, feature steps at `rate` Hz of message time, intent topics out."""

    def __init__(self, goals: dict[str, tuple[float, float]], maps: Any, intents: IntentTopics, rate: float,
                 frame: str):
        import rospy
        from geometry_msgs.msg import PointStamped

        from testbed.features import FeatureStage

        self.frame = frame
        self.indication_pub = rospy.Publisher("intent/indication", PointStamped, queue_size=10)

        self.stage = FeatureStage(goals, maps)
        self.intents = intents
        self.gate = RateGate(int(round(1e9 / rate)))
        self.lock = threading.Lock()
        self.events: list[Any] = []
        self.previous: tuple[int, tuple[float, float, float]] | None = None
        self.updates = 0
        self.topic = ""  # the resolved names of the pose or odometry topic and of the goal topic, for warnings
        self.goal_topic = ""
        self.warned_frames: set[tuple[str, str]] = set()

    def _time_ns(self, header: Any) -> int:
        """The header's stamp, or for a message stamped 0 its receive time on the ROS clock
        (/clock under /use_sim_time, as when a bag plays with --clock; the wall clock before
        the first /clock)."""
        import rospy

        from bridges.ros_messages import stamp_ns

        ns = stamp_ns(header)
        return ns if ns > 0 else (rospy.get_rostime().to_nsec() or time.time_ns())

    def on_odometry(self, msg: Any) -> None:
        """The odometry subscriber: pose and velocity to the estimators; a message with a bad value is ignored."""
        import rospy

        from bridges.ros_messages import BadMessage, odometry_state

        try:
            state = odometry_state(msg)
        except BadMessage as bad:
            rospy.logwarn_throttle(5.0, "%s: odometry ignored: %s", self.topic, bad)
            return
        self._check_frame(self.topic, msg.header.frame_id)
        self._observe(self._time_ns(msg.header), *state)

    def on_pose(self, msg: Any) -> None:
        """The pose subscriber, as `on_odometry`; the velocity by finite differences from the previous pose."""
        import rospy

        from bridges.ros_messages import BadMessage, pose_state

        try:
            pose = pose_state(msg)
        except BadMessage as bad:
            rospy.logwarn_throttle(5.0, "%s: pose ignored: %s", self.topic, bad)
            return
        self._check_frame(self.topic, msg.header.frame_id)
        ns = self._time_ns(msg.header)
        velocity = (0.0, 0.0, 0.0)
        if self.previous is not None and ns > self.previous[0]:
            (_, (x0, y0, yaw0)), dt = self.previous, (ns - self.previous[0]) * 1e-9
            dyaw = wrap(pose[2] - yaw0)
            velocity = ((pose[0] - x0) / dt, (pose[1] - y0) / dt, dyaw / dt)
        self.previous = (ns, pose)
        self._observe(ns, pose, velocity)

    def _check_frame(self, topic: str, frame_id: str) -> None:
        """Warn (once per topic and frame) when a message is not in the goals' frame: nothing
        transforms it."""
        import rospy

        frame = frame_id.lstrip("/")
        if frame and frame != self.frame and (topic, frame) not in self.warned_frames:
            self.warned_frames.add((topic, frame))
            rospy.logwarn("%s: header.frame_id %r is not the goals' frame %r; used as if it were "
                          "(--goals-frame sets it)", topic, frame, self.frame)

    def on_indication(self, msg: Any) -> None:
        """The move_base_simple/goal subscriber: an explicit indication, echoed on intent/indication."""
        import rospy

        from bridges.ros_messages import BadMessage, indication, indication_point
        from testbed.features import Indication

        try:
            point = indication(msg)
        except BadMessage as bad:
            rospy.logwarn_throttle(5.0, "%s: goal ignored: %s", self.goal_topic, bad)
            return
        self._check_frame(self.goal_topic, msg.header.frame_id)
        publish(self.indication_pub, indication_point(self._time_ns(msg.header), *point, self.frame))
        with self.lock:
            self.events.append(Indication(*point))

    def _observe(self, ns: int, pose: tuple[float, float, float], velocity: tuple[float, float, float]) -> None:
        import rospy

        with self.lock:
            last_ns = self.gate.last_update_ns()
            due = self.gate.admit(ns)
            if due == "restart":
                assert last_ns is not None  # time went back from an earlier update
                rospy.logwarn_throttle(5.0, "%s: message time went backwards by %.3f s (from %.3f s to %.3f s): "
                                       "the estimators start afresh (said at most every 5 s: two sources on one "
                                       "topic restart them at every message)", self.topic, (last_ns - ns) * 1e-9,
                                       last_ns * 1e-9, ns * 1e-9)
                self.intents.reset()
            if not due:
                return
            events, self.events = tuple(self.events), []
            step = self.stage.step(ns * 1e-9, pose, velocity, events=events)
            self.intents.update(step)
            self.updates += 1


def run_live_bridge(
    goals: dict[str, tuple[float, float]],
    world: Any,
    maps: Any,
    estimator_names: Sequence[str],
    options: LiveOptions,
    ros_args: Sequence[str] = (),
) -> None:
    """Run until SIGINT/SIGTERM or a ROS shutdown."""
    import rospy
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from visualization_msgs.msg import MarkerArray

    from bridges.ros_messages import goal_markers
    from testbed.estimator import Context

    estimators = make_estimators(estimator_names, world, options.model_path, options.params,
                                 before_prepare=functools.partial(master_ready, options.master_timeout, sim_time=False))
    context = Context(positions=dict(goals), world=world, maps=maps)
    check_first_reset(estimators, list(goals), context)
    with ros_node(ros_args, master_timeout=options.master_timeout, sim_time=False) as stop:
        source = f"world {world.name}: path lengths from its map" if maps is not None else "goals file: straight-line path lengths (no map)"
        rospy.loginfo("testbed bridge --no-sim: %s; goals %s", source, ", ".join(goals))
        bridge = LiveBridge(goals, maps, IntentTopics(estimators, list(goals), context), options.rate,
                            options.goals_frame)
        markers = rospy.Publisher("goals", MarkerArray, queue_size=1, latch=True)
        markers.publish(goal_markers(goals, options.goals_frame))
        if options.pose_topic:
            sub = rospy.Subscriber(options.pose_topic, PoseWithCovarianceStamped, bridge.on_pose, queue_size=10)
            rospy.loginfo("listening to %s (PoseWithCovarianceStamped)", sub.resolved_name)
        else:
            sub = rospy.Subscriber(options.odom_topic, Odometry, bridge.on_odometry, queue_size=10)
            rospy.loginfo("listening to %s (Odometry)", sub.resolved_name)
        bridge.topic = sub.resolved_name
        goal_sub = rospy.Subscriber("move_base_simple/goal", PoseStamped, bridge.on_indication, queue_size=10)
        bridge.goal_topic = goal_sub.resolved_name
        watch_master([sub, goal_sub], stop)
        while not stop.wait(0.1):
            pass
        rospy.loginfo("testbed bridge stopping after %d estimator updates", bridge.updates)
