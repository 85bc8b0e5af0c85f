"""Conversions between the testbed's plain values and ROS 1 messages.

Imported only by the bridge, after rospy was found (see ``bridges.ros.require_ros``). Stamps
are integer nanoseconds of simulation (or message) time, so a tick's stamp is exact.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import rospy
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped, Quaternion, Transform, TransformStamped, Twist, Vector3
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA, Float64MultiArray, Header, MultiArrayDimension, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from bridges.ros_names import goals_label
from testbed.frames import BASE_FRAME, LASER_FRAME, ODOM_FRAME
from testbed.trial import unit_quaternions
from testbed.values import MAX_MAGNITUDE, in_range


def ros_time(ns: int) -> rospy.Time:
    """A rospy.Time from integer nanoseconds."""
    return rospy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw_quaternion(yaw: float) -> Quaternion:
    """The quaternion of a rotation by ``yaw`` about +z."""
    return Quaternion(0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def _unit(q: Quaternion) -> bool:
    """Finite and of norm 1 (see testbed.trial.unit_quaternions)."""
    return bool(unit_quaternions(np.array([q.x, q.y, q.z, q.w]))[0])


def quaternion_yaw(q: Quaternion) -> float:
    """The yaw (rotation about +z) of a quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry(ns: int, pose: Sequence[float], body_twist: Sequence[float]) -> Odometry:
    """/odom: pose (x, y, yaw) in odom, twist (v, omega) in base_link."""
    msg = Odometry()
    msg.header.stamp = ros_time(ns)
    msg.header.frame_id = ODOM_FRAME
    msg.child_frame_id = BASE_FRAME
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    msg.pose.pose.orientation = yaw_quaternion(float(pose[2]))
    msg.twist.twist.linear.x = float(body_twist[0])
    msg.twist.twist.angular.z = float(body_twist[1])
    return msg


def laser_scan(
    ns: int, ranges: np.ndarray, *, angle_min: float, angle_increment: float, range_min: float, range_max: float, scan_time: float
) -> LaserScan:
    """/scan in base_laser; ranges are +inf where nothing was hit (REP 117)."""
    msg = LaserScan()
    msg.header.stamp = ros_time(ns)
    msg.header.frame_id = LASER_FRAME
    msg.angle_min = float(angle_min)
    msg.angle_increment = float(angle_increment)
    msg.angle_max = float(angle_min + angle_increment * (len(ranges) - 1))
    msg.scan_time = float(scan_time)
    msg.range_min, msg.range_max = float(range_min), float(range_max)
    msg.ranges = [float(r) for r in ranges]
    return msg


def transforms(ns: int, pose: Sequence[float], laser_offset: Sequence[float]) -> TFMessage:
    """/tf: odom -> base_link (the pose) and base_link -> base_laser (the mount offset x, y, z)."""
    stamp = ros_time(ns)
    base = TransformStamped()
    base.header.stamp = stamp
    base.header.frame_id = ODOM_FRAME
    base.child_frame_id = BASE_FRAME
    base.transform = Transform(Vector3(float(pose[0]), float(pose[1]), 0.0), yaw_quaternion(float(pose[2])))
    laser = TransformStamped()
    laser.header.stamp = stamp
    laser.header.frame_id = BASE_FRAME
    laser.child_frame_id = LASER_FRAME
    x, y, z = (float(v) for v in laser_offset)
    laser.transform = Transform(Vector3(x, y, z), yaw_quaternion(0.0))
    return TFMessage([base, laser])


def clock(ns: int) -> Clock:
    """/clock at simulation time."""
    return Clock(ros_time(ns))


def goal_markers(goals: dict[str, tuple[float, float]], frame: str) -> MarkerArray:
    """/goals for RViz: a cylinder and a text label per goal, ids in goal order."""
    markers = []
    for i, (name, (x, y)) in enumerate(goals.items()):
        disc = Marker()
        disc.header.frame_id = frame
        disc.ns, disc.id, disc.type, disc.action = "goals", i, Marker.CYLINDER, Marker.ADD
        disc.pose.position.x, disc.pose.position.y, disc.pose.position.z = x, y, 0.05
        disc.pose.orientation.w = 1.0
        disc.scale = Vector3(0.6, 0.6, 0.1)
        disc.color = ColorRGBA(0.1, 0.6, 1.0, 0.8)
        label = Marker()
        label.header.frame_id = frame
        label.ns, label.id, label.type, label.action = "goal_labels", i, Marker.TEXT_VIEW_FACING, Marker.ADD
        label.pose.position.x, label.pose.position.y, label.pose.position.z = x, y, 0.6
        label.pose.orientation.w = 1.0
        label.scale.z = 0.4
        label.color = ColorRGBA(1.0, 1.0, 1.0, 1.0)
        label.text = name
        markers += [disc, label]
    return MarkerArray(markers)


def probabilities(goal_names: list[str], probs: np.ndarray) -> Float64MultiArray:
    """/intent/<estimator>/probabilities: one entry per goal; dim[0].label lists the goals."""
    msg = Float64MultiArray()
    n = len(goal_names)
    msg.layout.dim = [MultiArrayDimension(label=goals_label(goal_names), size=n, stride=n)]
    msg.data = [float(p) for p in probs]
    return msg


def most_probable(goal_names: list[str], probs: np.ndarray) -> String:
    """/intent/<estimator>/most_probable: the name of the goal with the highest probability."""
    return String(goal_names[int(np.argmax(probs))])


def twist_command(msg: Twist) -> tuple[float, float] | None:
    """(v, omega) from a Twist, or None when either is NaN or infinite."""
    v, omega = msg.linear.x, msg.angular.z
    if not (math.isfinite(v) and math.isfinite(omega)):
        return None
    return float(v), float(omega)


def indication_point(ns: int, x: float, y: float, frame: str) -> PointStamped:
    """/intent/indication: an explicit indication as the bag reader expects it (header stamp = its time)."""
    msg = PointStamped()
    msg.header.stamp = ros_time(ns)
    msg.header.frame_id = frame
    msg.point.x, msg.point.y = float(x), float(y)
    return msg


def stamp_ns(header: Header) -> int:
    """A header's stamp in integer nanoseconds (0 when unset)."""
    return int(header.stamp.secs) * 1_000_000_000 + int(header.stamp.nsecs)


MAX_SHOWN = f"{MAX_MAGNITUDE:.0e}".replace("e+0", "e")  # 1e9


class BadMessage(ValueError):
    """A message with a value the bridge cannot use; the text names the field and the value."""


def _checked(values: dict[str, float], orientation: Quaternion | None = None) -> None:
    """BadMessage naming the first of `values` that is not finite or beyond
    testbed.values.MAX_MAGNITUDE, or `orientation` (pose.pose.orientation) if it is no unit quaternion."""
    for name, value in values.items():
        if not in_range(value):
            raise BadMessage(f"{name} is {value:g} (expected a finite number within ±{MAX_SHOWN})")
    if orientation is not None and not _unit(orientation):
        q = orientation
        raise BadMessage(f"pose.pose.orientation (x {q.x:g}, y {q.y:g}, z {q.z:g}, w {q.w:g}) is no unit quaternion")


def odometry_state(msg: Odometry) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Pose (x, y, yaw) and world-frame velocity (vx, vy, omega) from Odometry; BadMessage if a
    value is not finite or beyond MAX_MAGNITUDE, or the orientation is no unit quaternion.

    The Odometry twist is in the child frame (base_link); it is rotated by the yaw into the
    pose's frame.
    """
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    _checked({"pose.pose.position.x": p.x, "pose.pose.position.y": p.y, "twist.twist.linear.x": tw.linear.x,
              "twist.twist.linear.y": tw.linear.y, "twist.twist.angular.z": tw.angular.z}, q)
    yaw = quaternion_yaw(q)
    c, s = math.cos(yaw), math.sin(yaw)
    velocity = (c * tw.linear.x - s * tw.linear.y, s * tw.linear.x + c * tw.linear.y, tw.angular.z)
    return (p.x, p.y, yaw), velocity


def pose_state(msg: PoseWithCovarianceStamped) -> tuple[float, float, float]:
    """Pose (x, y, yaw) from a PoseWithCovarianceStamped; BadMessage if x or y is not finite or
    beyond MAX_MAGNITUDE, or the orientation is no unit quaternion (the covariance is not read)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    _checked({"pose.pose.position.x": p.x, "pose.pose.position.y": p.y}, q)
    return p.x, p.y, quaternion_yaw(q)


def indication(msg: PoseStamped) -> tuple[float, float]:
    """The (x, y) an operator pointed at with RViz's goal tool; BadMessage if not finite or
    beyond MAX_MAGNITUDE (the orientation is not read)."""
    x, y = msg.pose.position.x, msg.pose.position.y
    _checked({"pose.position.x": x, "pose.position.y": y})
    return x, y
