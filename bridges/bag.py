"""Trials as ROS 1 bags (rosbags, ROS1_NOETIC typestore; see docs/bags.md).

`write_trial_bag` writes one trial atomically; `read_trial_bag` reads it back bit-identically;
`read_any_bag` also reads bags recorded elsewhere (stock `rosbag record` on a real robot):
odometry from a chosen topic, the true goal from `/intent/true_goal` when present, the goals
from the world it is given. Every problem with a file is an InputError naming the file.
"""

from __future__ import annotations

import json
import math
import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

import numpy as np

from bridges.bag_header import stock_bag_header
from testbed.files import atomic_path, note_input, output_folder, remove_temporaries
from testbed.errors import InputError
from testbed.frames import BASE_FRAME, LASER_FRAME, ODOM_FRAME
from testbed.trial import UNKNOWN_GOAL, Trial, states_from_odometry, unit_quaternions
from testbed.values import MAX_MAGNITUDE, finite_number, in_range, show_value
from testbed.world import REACH_RADIUS, World, as_world

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

CMD_VEL = "/cmd_vel"
ODOM = "/odom"
SCAN = "/scan"
TF = "/tf"
TRUE_GOAL = "/intent/true_goal"
INDICATION = "/intent/indication"
TRIAL = "/testbed/trial"

TYPES = {
    CMD_VEL: "geometry_msgs/msg/Twist",
    ODOM: "nav_msgs/msg/Odometry",
    SCAN: "sensor_msgs/msg/LaserScan",
    TF: "tf2_msgs/msg/TFMessage",
    TRUE_GOAL: "std_msgs/msg/String",
    INDICATION: "geometry_msgs/msg/PointStamped",
    TRIAL: "std_msgs/msg/String",
}
TRUE_GOAL_PERIOD = 1.0  # s: /intent/true_goal is repeated at 1 Hz besides every change
FORMAT = 1  # version of the /testbed/trial JSON layout
# Bag times start here, not at 0: stock `rosbag play` refuses a time of 0 (ros::TIME_MIN is
# 1 ns), so a bag starting at 0 lost its first instant, /testbed/trial included. The readers
# subtract the origin the metadata gives (bags without it start at 0).
TIME_ORIGIN_NS = 1_000_000_000
# A control tick the readers accept (the simulator's is 0.02 s, and replay needs exactly that):
# 10 kHz to 1 Hz. 1 ns passed once, and replay then simulated 2e10 ticks for a 20 s trial.
MIN_CONTROL_DT, MAX_CONTROL_DT = 1e-4, 1.0
# The longest odometry a bag may span (header stamps, first to last): `run --bag` builds its update
# grid over the whole span (at up to 50 Hz: 4.3 million steps for 24 h), and one stamp 63 years on
# asked for 149 GiB. A gap within the span costs nothing more (its grid steps repeat one message).
MAX_ODOMETRY_SPAN_NS = 24 * 3600 * 1_000_000_000
# Odometry a little out of stamp order is sorted; a stamp further behind an earlier one is time
# going back (a bag played with --loop, a robot restarted: two runs that sorting would interleave)
# or a stamp out of place (which sorting would move seconds away, a jump in the pose).
MAX_STAMP_BACK_NS = 1_000_000_000
# How far a testbed bag's record times may lie from its odometry stamps and still be its own
# clock: a bag played with --clock and recorded under /use_sim_time lags by a few ticks.
RECORD_CLOCK_TOLERANCE_NS = 1_000_000_000
REACH_TOLERANCE = 1e-6  # m: the pose read back from /odom may differ from the simulated one in its last bits
INT64_MAX = 2**63 - 1  # bag times are int64 ns in the readers
PARTIAL = ".partial"  # suffix of a bag being written (.<name>.<pid>.<token>.partial)

TF_MESSAGE_DEFINITION = "geometry_msgs/TransformStamped[] transforms\n"


def typestore() -> Typestore:
    """The ROS 1 Noetic typestore with tf2_msgs/TFMessage registered."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
        store.register(get_types_from_msg(TF_MESSAGE_DEFINITION, "tf2_msgs/msg/TFMessage"))
    return store


def ns(t: float) -> int:
    """Seconds -> integer nanoseconds."""
    return int(round(t * 1e9))


# --------------------------------------------------------------------------- writing


def metadata_json(meta: dict[str, Any]) -> str:
    """The metadata as JSON with every object's keys sorted (the same bytes on every run), but
    the goals in goal order: it is the order of the estimators' probability vectors."""
    ordered = json.loads(json.dumps(meta, sort_keys=True))
    ordered["goals"] = meta["goals"]
    return json.dumps(ordered)


def trial_metadata(trial: Trial, scans: bool = True) -> dict[str, Any]:
    """The latched /testbed/trial JSON: what the trial is and what a replay needs. `scans`:
    the bag holds the trial's scans; without them `lidar` is null."""
    meta = {
        "format": FORMAT,
        "world": trial.world,
        "world_digest": trial.world_digest,
        "goals": {k: [float(v[0]), float(v[1])] for k, v in trial.goals.items()},
        "operator": trial.operator,
        "seed": int(trial.seed or 0),  # (one without a seed is refused before: _check_writable)
        "trial_index": int(trial.trial_index),
        "version": trial.version,
        "control_dt": float(trial.control_dt),
        "start_pose": None if trial.start_pose is None else [float(v) for v in trial.start_pose],
        "goal_sequence": list(trial.goal_sequence),
        "time_origin_ns": TIME_ORIGIN_NS,
        **trial.meta,
    }
    if not scans:
        meta["lidar"] = None
    meta["last_ns"] = _last_times(trial, scans and trial.scans is not None)
    if len(trial.t):
        meta["first_ns"] = {ODOM: _tick_ns(trial, trial.t[0])}
    return meta


def _tick_ns(trial: Trial, t: float) -> int:
    """Trial time `t` (s) on its control tick, in ns, as `_write` stamps the odometry."""
    return int(round(t / trial.control_dt)) * ns(trial.control_dt)


def _last_times(trial: Trial, scans: bool) -> dict[str, int]:
    """Each topic's last record time (ns from the time origin) as `_write` writes it: what a
    reader checks that a bag still reaches (`_check_whole`)."""
    last = {ODOM: _tick_ns(trial, trial.t[-1])} if len(trial.t) else {}
    if len(trial.cmd_t):
        last[CMD_VEL] = ns(trial.cmd_t[-1])
    if scans and trial.scan_t is not None and len(trial.scan_t):
        last[SCAN] = ns(trial.scan_t[-1])
    if trial.events:
        last[INDICATION] = ns(trial.events[-1][0])
    return last


def write_trial_bag(trial: Trial, path: str | Path, scan: bool = True) -> Path:
    """Write `trial` as a ROS 1 bag at `path`, atomically: the bag is written under a hidden
    temporary name in the same folder and renamed when complete, so an interruption never
    leaves a partial bag under the final name. Without `scan` the bag has no /scan and its
    metadata's `lidar` is null. Returns the path."""
    path = Path(path)
    _check_writable(trial, path)
    output_folder(path.parent)
    try:
        with atomic_path(path, suffix=PARTIAL) as tmp:
            _write(trial, tmp, scan)
            stock_bag_header(tmp)
    except OSError as exc:
        raise InputError(f"{path}: cannot write the bag ({exc.strerror or exc})") from None
    return path


def _check_writable(trial: Trial, path: Path) -> None:
    """InputError unless the trial is one a testbed bag can hold, as a simulated trial is: its
    times ticks of its control_dt (the bag's stamps are written as ticks, so other times would
    move) and commands to re-drive it (every reader of testbed bags asks for them). A trial read
    from a bag recorded elsewhere is neither."""
    dt = trial.control_dt
    t = np.asarray(trial.t, dtype=float)
    why = ""
    if not MIN_CONTROL_DT <= dt <= MAX_CONTROL_DT:
        why = f"its control_dt ({dt:g} s) is not from {MIN_CONTROL_DT:g} to {MAX_CONTROL_DT:g} s"
    elif len(t) and np.abs(np.round(t / dt) * dt - t).max() > 1e-6:
        why = f"its times are not ticks of its control_dt ({dt:g} s)"
    elif len(trial.cmd_t) == 0:
        why = "it has no commands (nothing to re-drive it by)"
    elif trial.seed is None:
        why = "it has no seed (nothing to re-drive it with)"
    if why:
        raise InputError(f"{path}: cannot write this trial as a testbed bag: {why}; a simulated trial's are (a bag "
                         "recorded elsewhere is scored as it is, with testbed run --bag)")


def remove_partial_bags(path: str | Path) -> None:
    """Remove the temporary files of bags being written to `path` whose writers were killed
    (joblib terminates its worker processes on an error or Ctrl-C without their cleanup)."""
    remove_temporaries(path, PARTIAL)


def _write(trial: Trial, path: Path, scan: bool) -> None:
    from rosbags.rosbag1 import Writer

    store = typestore()
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    String = T["std_msgs/msg/String"]
    Vector3, Quaternion = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Point, Pose, Twist = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Twist"]
    PoseCov, TwistCov = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"]
    Odometry, Transform = T["nav_msgs/msg/Odometry"], T["geometry_msgs/msg/Transform"]
    TransformStamped, TFMessage = T["geometry_msgs/msg/TransformStamped"], T["tf2_msgs/msg/TFMessage"]

    def stamp(t_ns: int):
        t_ns += TIME_ORIGIN_NS
        return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)

    dt_ns = ns(trial.control_dt)
    ticks = np.round(np.asarray(trial.t) / trial.control_dt).astype(np.int64)
    quat, twist = trial.odometry()
    zeros36 = np.zeros(36)
    with Writer(path) as bag:
        conns = {}

        def conn(topic: str, latching: int | None = None) -> Connection:
            """The connection of `topic`, added on first use."""
            if topic not in conns:
                conns[topic] = bag.add_connection(topic, TYPES[topic], typestore=store, latching=latching,
                                                  callerid="/testbed")
            return conns[topic]

        def put(topic: str, t_ns: int, msg: object) -> None:
            """Write `msg` on `topic` at trial time `t_ns`."""
            bag.write(conn(topic), t_ns + TIME_ORIGIN_NS, store.serialize_ros1(msg, TYPES[topic]))

        t0 = int(ticks[0]) * dt_ns if len(ticks) else 0
        with_scans = scan and trial.scans is not None
        # With scans, /tf places the lidar too (base_link -> base_laser), as the bridge's does,
        # so that RViz or a SLAM node can use a played bag's /scan.
        offset = (trial.meta.get("lidar") or {}).get("offset") if with_scans else None
        mount = None if offset is None else [float(v) for v in offset]
        meta = metadata_json(trial_metadata(trial, with_scans))
        bag.write(conn(TRIAL, latching=1), t0 + TIME_ORIGIN_NS,
                  store.serialize_ros1(String(data=meta), TYPES[TRIAL]))
        for k, t_cmd in enumerate(trial.cmd_t):
            v, w = trial.cmd[k]
            put(CMD_VEL, ns(t_cmd), Twist(linear=Vector3(x=float(v), y=0.0, z=0.0),
                                          angular=Vector3(x=0.0, y=0.0, z=float(w))))
        last_goal, last_sent = None, -np.inf
        period = int(round(TRUE_GOAL_PERIOD / trial.control_dt))
        names = list(trial.goals)
        for i, tick in enumerate(ticks):
            t_ns = int(tick) * dt_ns
            t_stamp = stamp(t_ns)
            h = Header(seq=i, stamp=t_stamp, frame_id=ODOM_FRAME)
            q = Quaternion(x=float(quat[i, 0]), y=float(quat[i, 1]), z=float(quat[i, 2]), w=float(quat[i, 3]))
            x, y = float(trial.pose[i, 0]), float(trial.pose[i, 1])
            put(ODOM, t_ns, Odometry(
                header=h, child_frame_id=BASE_FRAME,
                pose=PoseCov(pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=q), covariance=zeros36),
                twist=TwistCov(twist=Twist(linear=Vector3(x=float(twist[i, 0]), y=float(twist[i, 1]), z=0.0),
                                           angular=Vector3(x=0.0, y=0.0, z=float(twist[i, 2]))),
                               covariance=zeros36),
            ))
            frames = [TransformStamped(header=h, child_frame_id=BASE_FRAME,
                                       transform=Transform(translation=Vector3(x=x, y=y, z=0.0), rotation=q))]
            if mount is not None:
                frames.append(TransformStamped(
                    header=Header(seq=i, stamp=t_stamp, frame_id=BASE_FRAME), child_frame_id=LASER_FRAME,
                    transform=Transform(translation=Vector3(x=mount[0], y=mount[1], z=mount[2]),
                                        rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))))
            put(TF, t_ns, TFMessage(transforms=frames))
            goal = int(trial.true_goal[i])
            if goal >= 0 and (goal != last_goal or tick - last_sent >= period):
                put(TRUE_GOAL, t_ns, String(data=names[goal]))
                last_goal, last_sent = goal, tick
        if with_scans:
            _write_scans(trial, put, Header, stamp, T["sensor_msgs/msg/LaserScan"])
        for k, (t_ev, ex, ey) in enumerate(trial.events):
            t_ns = ns(t_ev)
            put(INDICATION, t_ns, T["geometry_msgs/msg/PointStamped"](
                header=Header(seq=k, stamp=stamp(t_ns), frame_id=ODOM_FRAME),
                point=Point(x=float(ex), y=float(ey), z=0.0)))


def _write_scans(trial: Trial, put, Header, stamp, LaserScan) -> None:
    lidar = trial.meta.get("lidar")
    if not lidar:
        raise ValueError("the trial has scans but no LaserScan geometry in meta['lidar']")
    assert trial.scans is not None and trial.scan_t is not None  # written only for a trial with scans
    for k, t_scan in enumerate(trial.scan_t):
        t_ns = ns(t_scan)
        put(SCAN, t_ns, LaserScan(
            header=Header(seq=k, stamp=stamp(t_ns), frame_id=LASER_FRAME),
            angle_min=float(lidar["angle_min"]), angle_max=float(lidar["angle_max"]),
            angle_increment=float(lidar["angle_increment"]), time_increment=0.0,
            scan_time=float(lidar["scan_time"]), range_min=float(lidar["range_min"]),
            range_max=float(lidar["range_max"]),
            ranges=np.asarray(trial.scans[k], dtype=np.float32), intensities=np.zeros(0, dtype=np.float32),
        ))


# --------------------------------------------------------------------------- reading


class _Bag:
    """An open rosbags Reader whose errors name the file and become InputError."""

    def __init__(self, path: str | Path):
        from rosbags.rosbag1 import Reader, ReaderError

        self.path = Path(path)
        self._error = ReaderError
        if not self.path.exists():
            raise InputError(f"{self.path}: no such bag file")
        if not self.path.is_file():  # a bag is read by seeking in it: a pipe will not do
            kind = "a folder" if self.path.is_dir() else "a device, pipe or socket"
            raise InputError(f"{self.path}: is {kind}, not a bag file")
        self.reader = Reader(self.path)
        try:
            self.reader.open()
        except ReaderError as exc:
            raise InputError(f"{self.path}: not a readable ROS 1 bag ({_reason(exc)})") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot read ({exc.strerror})") from None
        # what rosbags raises on damage it does not check itself: a field name that is not UTF-8,
        # an unknown record type, an offset out of range, an index record of the wrong size
        except (ValueError, AssertionError, struct.error, LookupError) as exc:
            raise InputError(f"{self.path}: not a readable ROS 1 bag (damaged: {_reason(exc)})") from None
        self.store = typestore()
        self.topics = {c.topic: c for c in self.reader.connections}
        self.metadata: dict[str, Any] | None = None  # /testbed/trial, once `_metadata` has read it
        note_input(self.path)

    def __enter__(self) -> "_Bag":
        return self

    def __exit__(self, *exc) -> None:
        self.reader.close()

    def has(self, topic: str) -> bool:
        return topic in self.topics

    def last_stamp(self, topic: str) -> int | None:
        """The latest header stamp (ns) of `topic`'s messages, reading only the last recorded
        ones; None without any."""
        last = self.last_time(topic)
        if last is None:
            return None
        return max(_stamp_ns(m.header) for _, m in self.messages(topic, TYPES[topic], start=last))

    def last_time(self, topic: str) -> int | None:
        """The latest record time (ns) of `topic`'s messages, from the index; None without any."""
        times = [entry.time for c in self.reader.connections if c.topic == topic
                 for entry in self.reader.indexes.get(c.id, ())]
        return max(times) if times else None

    def wrong_type(self, topic: str, expected: str) -> str | None:
        """The message type of `topic` when it is not `expected` (None when it is, or absent)."""
        found = {c.msgtype for c in self.reader.connections if c.topic == topic} - {expected}
        return _ros1(sorted(found)[0]) if found else None

    def messages(self, topic: str, expected: str | None = None, start: int | None = None) -> Iterator[tuple[int, Any]]:
        """(bag time ns, message) for every message on `topic` (recorded at `start` ns or later)."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        for c in conns:
            if expected is not None and c.msgtype != expected:
                raise InputError(f"{self.path}: {topic}: expected {_ros1(expected)}, found {_ros1(c.msgtype)}")
        index = 0
        try:
            for index, (c, t_ns, raw) in enumerate(self.reader.messages(connections=conns, start=start)):
                if c.topic != topic:  # a damaged connection id: the index leads to another topic's message
                    raise self._error(f"a {topic} index entry leads to a {c.topic} message")
                yield t_ns, self.store.deserialize_ros1(raw, c.msgtype)
        except self._error as exc:
            raise InputError(f"{self.path}: damaged bag ({_reason(exc)})") from None
        except Exception as exc:  # a message that does not decode as its declared type
            raise InputError(f"{self.path}: {topic}: message {index} (counting from 0, in record time order) does "
                             f"not decode as {_ros1(conns[0].msgtype)} ({exc.__class__.__name__})") from None


def _reason(exc: Exception) -> str:
    return str(exc).rstrip(".") or exc.__class__.__name__


def _ros1(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _stamp_or_record_ns(header, record_ns: int, unset_offset_ns: int | None) -> int:
    """The header stamp; with `unset_offset_ns` (a bag recorded elsewhere), a stamp left unset
    (0) is the record time moved onto the stamps' clock, as the bridge takes the receive time."""
    stamp = _stamp_ns(header)
    return record_ns + unset_offset_ns if stamp == 0 and unset_offset_ns is not None else stamp


def _require_odometry(bag: _Bag, topic: str) -> None:
    if not bag.has(topic):
        raise InputError(f"{bag.path}: no odometry: topic {topic} is not in the bag "
                         f"(topics: {', '.join(sorted(bag.topics)) or 'none'})")


def check_recorded_bag(path: str | Path, world: World, odom_topic: str = ODOM) -> tuple[str, str | None]:
    """InputError unless `path` opens as a bag whose odometry on `odom_topic` reads (`_odometry`:
    finite, unit quaternions, stamps in order and within 24 h) and, when `read_any_bag` would
    read it as a testbed bag (not re-recorded on another clock), has `world`'s goals and is
    whole (`_check_whole`): the index, the odometry and a testbed bag's metadata, so a command
    checks them before any model is trained. Returns the digest of its odometry
    (`odometry_digest`), the same for every copy of one recording, and, for a testbed bag, the
    digest of the world it was recorded in (None for a bag recorded elsewhere)."""
    recorded = None
    with _Bag(path) as bag:
        odometry = _odometry(bag, odom_topic)
        if _read_as_own(bag, odom_topic, odometry):
            meta = _metadata(bag)
            _check_goals(path, meta["world"], meta["goals"], world)
            origin = _time_origin(bag, meta, odometry[0])
            _check_whole(bag, meta, origin, odometry[0] - origin, odometry[2])
            recorded = meta["world_digest"]
    return odometry_digest(odometry), recorded


DIGEST_MESSAGES = 10


def odometry_digest(odometry: tuple) -> str:
    """A digest of the last DIGEST_MESSAGES of `_odometry`'s header stamps, positions,
    orientations and twists: the same for every copy of one recording, however it is encoded
    (compressed, reindexed), filtered (other topics left out) or re-recorded late (its first
    messages missed), and different for any other drive."""
    import hashlib

    stamps, _, xy, quat, twist = odometry
    digest = hashlib.sha256()
    for part in (stamps, xy, quat, twist):
        digest.update(np.ascontiguousarray(part[-DIGEST_MESSAGES:]).tobytes())
    return digest.hexdigest()



def _read_as_own(bag: _Bag, odom_topic: str, odometry: tuple | None = None) -> bool:
    """Whether `read_any_bag` reads `bag` as a testbed bag: it has the metadata and its
    odometry on /odom, recorded on the clock of its stamps (not `rerecorded`). The odometry is
    read only for such a bag, unless given (`_odometry`'s)."""
    if not (bag.has(TRIAL) and odom_topic == ODOM):
        return False
    stamps, received, *_ = odometry if odometry is not None else _odometry(bag, odom_topic)
    return not rerecorded(stamps, received) and _late_start(_metadata(bag), stamps) == 0


def _late_start(meta: dict[str, Any], stamps: np.ndarray) -> int:
    """How long (ns) after the trial's first tick a testbed bag's odometry starts (`first_ns`
    in its metadata, which bags written since 2026-12-25 have): 0 for a bag as testbed wrote it
    (and for older bags, which do not say), more for a copy that missed the trial's beginning
    (re-recorded late, or filtered by time with the metadata kept), which is not the whole trial."""
    first = meta.get("first_ns", {}).get(ODOM)
    if first is None:
        return 0
    return max(0, int(stamps[0]) - int(meta.get("time_origin_ns", 0)) - first)


def _check_goals(path: str | Path, recorded_world: str, goals: dict[str, Any], world: World) -> None:
    """InputError unless a testbed bag's recorded `goals` are `world`'s, in the same order
    (every per-goal array follows the goal order)."""
    if [(k, tuple(v)) for k, v in goals.items()] != [(k, tuple(v)) for k, v in world.goals.items()]:
        shown = json.dumps({k: [float(x) for x in v] for k, v in goals.items()})
        raise InputError(f"{path}: recorded in world {recorded_world!r} with goals {shown}, "
                         f"which are not the goals of world {world.name!r} (in this order)")


def _odometry(bag: _Bag, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Header stamps (ns), bag times (ns), positions, quaternions and body twists of the
    odometry topic, in header stamp order."""
    _require_odometry(bag, topic)
    stamps, received, xy, quat, twist = [], [], [], [], []
    for t_ns, m in bag.messages(topic, TYPES[ODOM]):
        stamps.append(_stamp_ns(m.header))
        received.append(t_ns)
        p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        xy.append((p.x, p.y))
        quat.append((o.x, o.y, o.z, o.w))
        twist.append((tw.linear.x, tw.linear.y, tw.angular.z))
    if not stamps:
        raise InputError(f"{bag.path}: {topic}: no odometry messages")
    for part, rows in (("position", xy), ("orientation", quat), ("twist", twist)):
        values = np.array(rows)
        limit = math.inf if part == "orientation" else MAX_MAGNITUDE  # the unit check below is its range
        bad = np.flatnonzero(~(np.abs(values) <= limit).all(axis=1))  # NaN fails too
        if bad.size:
            problem = "is not finite" if not np.isfinite(values[bad[0]]).all() else f"is beyond ±{MAX_MAGNITUDE:g}"
            raise InputError(f"{bag.path}: {topic}: message {bad[0]} (counting from 0): the {part} {problem}")
    bad = np.flatnonzero(~unit_quaternions(np.array(quat)))
    if bad.size:
        norm = math.hypot(*quat[bad[0]])
        raise InputError(f"{bag.path}: {topic}: message {bad[0]} (counting from 0): the orientation is not a unit "
                         f"quaternion (norm {norm:.6g})")
    in_order = np.array(stamps, dtype=np.int64)
    latest = np.maximum.accumulate(in_order)  # and which message set it:
    latest_at = np.maximum.accumulate(np.where(in_order >= latest, np.arange(len(in_order)), 0))
    behind = latest[:-1] - in_order[1:]
    back = np.flatnonzero(behind > MAX_STAMP_BACK_NS)
    if back.size:
        raise InputError(f"{bag.path}: {topic}: message {back[0] + 1} (counting from 0): header.stamp "
                         f"{behind[back[0]] / 1e9:.6g} s before message {latest_at[back[0]]}'s: the odometry goes "
                         "back in time (a bag played with --loop, a robot restarted, a stamp out of place?); a bag "
                         "is one trial")
    order = np.argsort(in_order, kind="stable")
    arrays = [np.asarray(a)[order] for a in (in_order, np.array(received, dtype=np.int64),
                                             np.array(xy), np.array(quat), np.array(twist))]
    span = int(arrays[0][-1] - arrays[0][0])
    if span > MAX_ODOMETRY_SPAN_NS:
        raise InputError(f"{bag.path}: {topic}: message {order[-1]} (counting from 0): header.stamp {span / 1e9:.6g} s "
                         f"after message {order[0]}'s; the odometry may span at most "
                         f"{MAX_ODOMETRY_SPAN_NS // 10**9} s (24 h)")
    # A message published twice is dropped; one stamp with two poses (e.g. stamps left at 0) has no time.
    values = np.hstack(arrays[2:])
    repeated = np.diff(arrays[0]) == 0
    twice = repeated & (values[1:] == values[:-1]).all(axis=1)
    if (repeated & ~twice).any():
        raise InputError(f"{bag.path}: {topic}: {int(np.count_nonzero(repeated & ~twice))} of {len(values)} messages "
                         "repeat an earlier header.stamp with another pose or twist (stamps not set?); the "
                         "odometry's times come from its header stamps")
    keep = np.r_[True, ~twice]
    return tuple(a[keep] for a in arrays)  # type: ignore[return-value]


def _goal_changes(bag: _Bag, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Times (ns) and goal indices of the /intent/true_goal messages (none without the topic)."""
    times, goals = [], []
    for t_ns, m in bag.messages(TRUE_GOAL, TYPES[TRUE_GOAL]) if bag.has(TRUE_GOAL) else ():
        if m.data not in names:
            raise InputError(f"{bag.path}: {TRUE_GOAL}: unknown goal {m.data!r} (goals are {', '.join(names)})")
        times.append(t_ns)
        goals.append(names.index(m.data))
    return np.array(times, dtype=np.int64), np.array(goals, dtype=np.int64)


def _labels(at_ns: np.ndarray, times: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The latest goal announced at or before each time; UNKNOWN_GOAL before the first (and
    everywhere when no goal was announced)."""
    k = np.searchsorted(times, at_ns, side="right")
    return np.r_[UNKNOWN_GOAL, goals].astype(np.int64)[k]


def _commands(bag: _Bag, skip_invalid: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Bag times (ns) and (linear.x, angular.z) of the /cmd_vel messages, each finite; with
    `skip_invalid` one that is not is left out (the bridge ignored it when it was sent)."""
    sent, twists = [], []
    for t_ns, m in bag.messages(CMD_VEL, TYPES[CMD_VEL]):
        sent.append(t_ns)
        twists.append((m.linear.x, m.angular.z))
    t, cmd = np.array(sent, dtype=np.int64), np.array(twists, dtype=float).reshape(-1, 2)
    if skip_invalid:
        finite = np.isfinite(cmd).all(axis=1)
        return t[finite], cmd[finite]
    bad = np.argwhere(~np.isfinite(cmd))
    if bad.size:
        k, part = bad[0]
        raise InputError(f"{bag.path}: {CMD_VEL}: message {k} (counting from 0): "
                         f"{('linear.x', 'angular.z')[part]} is not finite ({cmd[k, part]})")
    return t, cmd


def _scans(bag: _Bag, unset_offset_ns: int | None = None) -> tuple[np.ndarray | None, np.ndarray | None, dict | None]:
    """Header stamps (ns; unset ones as `_stamp_or_record_ns` places them), ranges (K, beams)
    and the LaserScan geometry of the first scan."""
    if not bag.has(SCAN):
        return None, None, None
    t, ranges, geometry = [], [], None
    for record_ns, m in bag.messages(SCAN, TYPES[SCAN]):
        t.append(_stamp_or_record_ns(m.header, record_ns, unset_offset_ns))
        ranges.append(np.asarray(m.ranges, dtype=np.float32))
        if geometry is None:
            geometry = {k: float(getattr(m, k)) for k in
                        ("angle_min", "angle_max", "angle_increment", "range_min", "range_max", "scan_time")}
    if len({r.shape for r in ranges}) > 1:
        raise InputError(f"{bag.path}: {SCAN}: scans of different lengths ({', '.join(sorted({str(len(r)) for r in ranges}, key=int))} beams)")
    return np.array(t, dtype=np.int64), (np.stack(ranges) if ranges else np.zeros((0, 0), np.float32)), geometry


def _events(bag: _Bag, origin_ns: int = 0, skip_invalid: bool = False,
            unset_offset_ns: int | None = None) -> tuple[tuple[float, float, float], ...]:
    """(time, x, y) of the /intent/indication points, each finite and within MAX_MAGNITUDE; with
    `skip_invalid` one that is not is left out (the bridge ignores such an indication). Unset
    stamps as `_stamp_or_record_ns` places them."""
    events = []
    for k, (record_ns, m) in enumerate(bag.messages(INDICATION, TYPES[INDICATION]) if bag.has(INDICATION) else ()):
        x, y = float(m.point.x), float(m.point.y)
        if in_range(x) and in_range(y):
            events.append(((_stamp_or_record_ns(m.header, record_ns, unset_offset_ns) - origin_ns) / 1e9, x, y))
        elif not skip_invalid:
            part, value = ("point.x", x) if not in_range(x) else ("point.y", y)
            problem = "is not finite" if not math.isfinite(value) else f"is beyond ±{MAX_MAGNITUDE:g}"
            raise InputError(f"{bag.path}: {INDICATION}: message {k} (counting from 0): {part} {problem} ({value:g})")
    return tuple(events)


def _metadata(bag: _Bag) -> dict[str, Any]:
    """The bag's checked /testbed/trial metadata, read once per open bag."""
    if bag.metadata is not None:
        return bag.metadata
    if not bag.has(TRIAL):
        raise InputError(f"{bag.path}: no {TRIAL} metadata: not a bag recorded by testbed "
                         f"(score it with 'testbed run --bag {bag.path} --world W')")
    for _, m in bag.messages(TRIAL, TYPES[TRIAL]):
        try:
            meta = json.loads(m.data)
        except json.JSONDecodeError as exc:
            raise InputError(f"{bag.path}: {TRIAL}: invalid JSON ({exc.msg})") from None
        except (ValueError, RecursionError) as exc:  # an integer of over 4300 digits, nesting too deep
            raise InputError(f"{bag.path}: {TRIAL}: invalid JSON ({exc.__class__.__name__})") from None
        if not isinstance(meta, dict):
            raise InputError(f"{bag.path}: {TRIAL}: expected a JSON object, got {show_value(meta)}")
        missing = [k for k in ("world", "world_digest", "goals", "operator", "seed", "control_dt") if k not in meta]
        if missing:
            raise InputError(f"{bag.path}: {TRIAL}: missing field(s) {', '.join(missing)}")
        _check_metadata(bag.path, meta)
        bag.metadata = meta
        return meta
    raise InputError(f"{bag.path}: {TRIAL}: no message")


def _check_metadata(path: Path, meta: dict[str, Any]) -> None:
    """InputError naming the first field the readers use whose value they cannot use."""
    fields: list[tuple[str, Callable[[Any], bool], str]] = [
        ("format", lambda v: v == FORMAT and not isinstance(v, bool),
         f"{FORMAT} (the layout this testbed reads; a newer testbed wrote this bag?)"),
        ("world", lambda v: isinstance(v, str) and v != "", "a world name"),
        ("world_digest", lambda v: isinstance(v, str), "a string"),
        ("goals", lambda v: isinstance(v, dict) and bool(v) and all(_numbers(p, 2) for p in v.values()),
         "an object of goal name -> [x, y], at least one goal"),
        ("operator", lambda v: isinstance(v, str), "a string"),
        ("seed", _count, "an integer >= 0"),
        # (finite_number: a numbers.Real, which typeshed gives only < and <=, though every real number compares)
        ("control_dt", lambda v: finite_number(v) and MIN_CONTROL_DT <= v <= MAX_CONTROL_DT,  # type: ignore[operator]
         f"a positive number of seconds from {MIN_CONTROL_DT:g} to {MAX_CONTROL_DT:g}"),
        ("version", lambda v: isinstance(v, str), "a string"),
        ("trial_index", _count, "an integer >= 0"),
        ("sim_seed", _count, "an integer >= 0"),
        ("start_pose", lambda v: v is None or _numbers(v, 3), "null or [x, y, yaw]"),
        ("goal_sequence", lambda v: isinstance(v, list) and all(isinstance(g, str) and g in meta["goals"] for g in v),
         "a list of goal names"),
        ("time_origin_ns", lambda v: _count(v) and v <= INT64_MAX, "an integer from 0 to 2**63 - 1 (ns)"),
        ("end", lambda v: isinstance(v, str), "a string (why the drive ended)"),
        ("max_time", lambda v: finite_number(v) and v > 0, "a positive number of seconds"),  # type: ignore[operator]
        ("last_ns", lambda v: isinstance(v, dict) and all(isinstance(k, str) and _count(t) and t <= INT64_MAX
                                                          for k, t in v.items()),
         "an object of topic -> its last record time (ns, an integer >= 0)"),
        ("first_ns", lambda v: isinstance(v, dict) and all(isinstance(k, str) and _count(t) and t <= INT64_MAX
                                                           for k, t in v.items()),
         "an object of topic -> its first record time (ns, an integer >= 0)"),
    ]
    for key, ok, expected in fields:
        if key in meta and not ok(meta[key]):
            raise InputError(f"{path}: {TRIAL}: {key}: expected {expected}, got {show_value(meta[key])}")


def _numbers(v: Any, n: int) -> bool:
    """A JSON list of `n` such numbers."""
    return isinstance(v, list) and len(v) == n and all(finite_number(x) for x in v)


def _count(v: Any) -> bool:
    """A JSON integer >= 0 (not a boolean)."""
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def read_trial_bag(path: str | Path) -> Trial:
    """Read a bag written by `write_trial_bag` back into the identical Trial."""
    with _Bag(path) as bag:
        return _own_trial(bag)


def _own_trial(bag: _Bag, odometry: tuple | None = None) -> Trial:
    """The Trial of an open testbed bag, with its `_odometry` if already read."""
    meta = _metadata(bag)
    if not bag.has(CMD_VEL):
        raise InputError(f"{bag.path}: no {CMD_VEL} commands: cannot re-drive this trial")
    names = list(meta["goals"])
    dt = float(meta["control_dt"])
    dt_ns = ns(dt)
    stamps, received, xy, quat, twist = _odometry(bag, ODOM) if odometry is None else odometry
    if rerecorded(stamps, received):
        raise InputError(f"{bag.path}: {ODOM}: recorded on another clock than its header stamps (re-recorded "
                         "by rosbag record without rosbag play --clock and /use_sim_time?): a testbed bag "
                         "places its commands and true goal by record time, so it cannot be re-driven")
    origin = _time_origin(bag, meta, stamps)
    late = _late_start(meta, stamps)
    if late:
        raise InputError(f"{bag.path}: {ODOM}: starts {late / 1e9:.2f} s after the trial's tick 0 (a copy that missed "
                         "its beginning, or filtered by time?): it is not the whole trial, so it cannot be re-driven")
    stamps = stamps - origin
    if np.any(stamps % dt_ns):
        raise InputError(f"{bag.path}: {ODOM}: stamps are not on the {dt} s control tick")
    pose, velocity = states_from_odometry(xy, quat, twist)
    times, goals = _goal_changes(bag, names)
    cmd_ns, cmd = _commands(bag)
    _check_whole(bag, meta, origin, stamps, xy)
    scan_ns, scans, _ = _scans(bag)
    times, cmd_ns = times - origin, cmd_ns - origin
    early = np.flatnonzero(cmd_ns < 0)
    if early.size:  # tick 0 is the first command anyone could have given
        raise InputError(f"{bag.path}: {CMD_VEL}: message {early[0]} (counting from 0) was recorded "
                         f"{-cmd_ns[early[0]] / 1e9:g} s before time_origin_ns")
    scan_ns = None if scan_ns is None else scan_ns - origin
    known = {"format", "world", "world_digest", "goals", "operator", "seed", "trial_index", "version",
             "control_dt", "start_pose", "goal_sequence", "time_origin_ns", "last_ns", "first_ns"}
    return Trial(
        world=meta["world"], world_digest=meta["world_digest"],
        goals={k: (float(v[0]), float(v[1])) for k, v in meta["goals"].items()},
        operator=meta["operator"], seed=int(meta["seed"]), control_dt=dt,
        t=(stamps // dt_ns) * dt, pose=pose, velocity=velocity,
        true_goal=_labels(stamps, times, goals),
        cmd_t=(cmd_ns // dt_ns) * dt if not np.any(cmd_ns % dt_ns) else cmd_ns / 1e9, cmd=cmd,
        version=meta.get("version", ""), trial_index=int(meta.get("trial_index", 0)),
        start_pose=None if meta.get("start_pose") is None else tuple(meta["start_pose"]),
        goal_sequence=tuple(meta.get("goal_sequence", ())),
        scan_t=None if scan_ns is None else (scan_ns // dt_ns) * dt,
        scans=scans, events=_events(bag, origin), orientation=quat, twist=twist,
        meta={k: v for k, v in meta.items() if k not in known},
    )


def _time_origin(bag: _Bag, meta: dict[str, Any], stamps: np.ndarray) -> int:
    """A testbed bag's `time_origin_ns` (tick 0), InputError when it lies after the first
    odometry header stamp (no odometry comes before tick 0)."""
    origin = int(meta.get("time_origin_ns", 0))
    if origin > stamps[0]:
        raise InputError(f"{bag.path}: {TRIAL}: time_origin_ns: {origin} lies after the first {ODOM} "
                         f"header.stamp ({stamps[0]} ns)")
    return origin


def _check_whole(bag: _Bag, meta: dict[str, Any], origin: int, stamps: np.ndarray, xy: np.ndarray) -> None:
    """InputError when a testbed bag stops before its trial did, as a bag cut short and repaired
    by rosbag reindex does, so it is not scored or re-driven as if it were the whole trial: a
    topic whose last message is gone (`last_ns` in /testbed/trial, which bags written since
    2026-12-25 have: compared with the header stamps of the topics that have them, which a copy
    re-recorded on the bag's clock keeps, and with the record time of /cmd_vel, which such a copy
    moves by up to RECORD_CLOCK_TOLERANCE_NS), a command recorded after the last odometry, or
    odometry (header stamps from the time origin, ns) whose last pose is not where the drive
    ended (`end`: at the last goal of `goal_sequence`, or at `max_time`). `stamps` are the
    odometry's header stamps (ns from `origin`, the bag's `_time_origin`), `xy` its positions."""
    cut = "the bag was cut short (and repaired by rosbag reindex?), so it is not the whole trial"
    for topic, last in meta.get("last_ns", {}).items():
        if topic == CMD_VEL:  # no header: its record time
            found, slack = bag.last_time(topic), RECORD_CLOCK_TOLERANCE_NS
        elif topic in (SCAN, INDICATION):
            found, slack = bag.last_stamp(topic), 0
        elif topic == ODOM:
            found, slack = int(stamps[-1]) + origin, 0  # (read already)
        else:
            continue
        if found is not None and found - origin < last - slack:
            raise InputError(f"{bag.path}: {topic}: ends at {(found - origin) / 1e9:.2f} s, but the trial's ran to "
                             f"{last / 1e9:.2f} s (last_ns in {TRIAL}): {cut}")
    odom, cmd = bag.last_time(ODOM), bag.last_time(CMD_VEL)
    if odom is not None and cmd is not None and cmd > odom + RECORD_CLOCK_TOLERANCE_NS:
        raise InputError(f"{bag.path}: {ODOM}: ends at {(odom - origin) / 1e9:.2f} s, but {CMD_VEL} runs to "
                         f"{(cmd - origin) / 1e9:.2f} s: {cut}")
    where = f"{bag.path}: {ODOM}: ends at {int(stamps[-1]) / 1e9:.2f} s"
    sequence = meta.get("goal_sequence") or []
    if meta.get("end") == "reached" and sequence:
        goal = sequence[-1]
        radius = meta.get("task", {}).get("reach_radius") if isinstance(meta.get("task"), dict) else None
        radius = float(radius) if finite_number(radius) else REACH_RADIUS
        gap = math.dist(xy[-1], meta["goals"][goal])
        if gap > radius + REACH_TOLERANCE:
            raise InputError(f"{where} {gap:.2f} m from goal {goal}, which the trial reached (end: reached in "
                             f"{TRIAL}): {cut}")
    elif meta.get("end") == "max_time" and "max_time" in meta:
        dt_ns = ns(float(meta["control_dt"]))
        if int(stamps[-1]) // dt_ns < round(float(meta["max_time"]) / float(meta["control_dt"])):
            raise InputError(f"{where}, before the trial's max_time ({float(meta['max_time']):.2f} s, end: max_time "
                             f"in {TRIAL}): {cut}")


def rerecorded(stamps: np.ndarray, received: np.ndarray) -> bool:
    """Whether odometry was recorded on another clock than its header stamps: a testbed bag
    records every message at its stamp (a copy played with --clock and recorded under
    /use_sim_time stays within a few ticks of it), one recorded from a bag played without
    --clock gets the wall clock's times."""
    return bool(np.abs(received - stamps).max() > RECORD_CLOCK_TOLERANCE_NS)


def read_any_bag(path: str | Path, *, world: World | str | os.PathLike, odom_topic: str = ODOM) -> Trial:
    """Read a bag for scoring in `world`: a testbed bag (its goals must be the world's), or a
    bag recorded elsewhere: odometry (nav_msgs/Odometry) from `odom_topic`, the true goal
    from /intent/true_goal when present (else UNKNOWN_GOAL), scans from /scan when present.
    A testbed bag re-recorded on another clock (`rerecorded`), or whose odometry starts after
    tick 0 (`_late_start`), is read as one recorded elsewhere. In a bag recorded elsewhere, an optional topic (/cmd_vel, /scan,
    /intent/indication) of another type, or scans of different lengths, are left out;
    Trial.meta["notes"] says so. `world` may be a name or path to load."""
    world = as_world(world)
    with _Bag(path) as bag:
        odometry = _odometry(bag, odom_topic)
        stamps, received, xy, quat, twist = odometry
        own = _read_as_own(bag, odom_topic, odometry)
        if own:
            trial = _own_trial(bag, odometry)
        else:
            names = list(world.goals)
            times, goals = _goal_changes(bag, names)
            unset = int(stamps[0]) - int(received[0])  # record time -> the odometry stamps' clock
            notes = []
            if bag.has(TRIAL) and odom_topic == ODOM:
                notes.append(f"{TRIAL}: recorded on another clock than its {ODOM} stamps (re-recorded without rosbag "
                             "play --clock?): read as a bag recorded elsewhere" if rerecorded(stamps, received) else
                             f"{ODOM}: starts {_late_start(_metadata(bag), stamps) / 1e9:.2f} s after the trial's tick 0 (a copy "
                             "that missed its beginning, or filtered by time?): read as a bag recorded elsewhere")
            wrong = {topic: bag.wrong_type(topic, TYPES[topic]) for topic in (CMD_VEL, SCAN, INDICATION)}
            notes += [f"{topic} is {found}, not {_ros1(TYPES[topic])}: left out" for topic, found in wrong.items() if found]
            usable = {topic: bag.has(topic) and not found for topic, found in wrong.items()}
            cmd_ns, cmd = (_commands(bag, skip_invalid=True) if usable[CMD_VEL]
                           else (np.zeros(0, np.int64), np.zeros((0, 2))))
            try:
                scan_ns, scans, lidar = _scans(bag, unset) if usable[SCAN] else (None, None, None)
            except InputError as exc:
                notes.append(f"{str(exc).removeprefix(f'{bag.path}: ')}: left out")
                scan_ns = scans = lidar = None
            events = _events(bag, skip_invalid=True, unset_offset_ns=unset) if usable[INDICATION] else ()
    if own:
        _check_goals(path, trial.world, trial.goals, world)
        return trial
    # header stamps give the times of odometry and scans; bag (receive) times place the
    # commands and the true goal, each relative to the first odometry message
    t0, r0 = int(stamps[0]), int(received[0])
    pose, velocity = states_from_odometry(xy, quat, twist)
    return Trial(
        world=world.name, world_digest=world.digest, goals=dict(world.goals), operator="",
        seed=None, control_dt=float(np.median(np.diff(stamps))) / 1e9 if len(stamps) > 1 else 0.0,
        t=(stamps - t0) / 1e9, pose=pose, velocity=velocity, true_goal=_labels(received, times, goals),
        cmd_t=(cmd_ns - r0) / 1e9, cmd=cmd,
        scan_t=None if scan_ns is None else (scan_ns - t0) / 1e9, scans=scans,
        events=tuple((t - t0 / 1e9, x, y) for t, x, y in events), orientation=quat, twist=twist,
        meta={"source": str(path), "odom_topic": odom_topic, "lidar": lidar, "notes": notes},
    )



def recorded_world(name: str, digest: str, bag: str | Path, world_name: str | None = None) -> World:
    """The world a bag was recorded in: `world_name` if given, else the one its metadata names;
    InputError naming the bag when that is not known here or its digest is not the recorded one."""
    from testbed.world import load_world, world_files

    if world_name is not None:
        world = load_world(world_name)
    else:
        try:
            world = load_world(name)
        except InputError:
            known = ", ".join(sorted(world_files()))
            raise InputError(f"{bag}: recorded in world {name!r}, which is not known here "
                             f"(known worlds: {known}; give its file with --world)") from None
    if world.digest != digest:
        hint = "" if world_name else "; give its file with --world"
        raise InputError(f"{bag}: world {world.name!r} differs from the one recorded "
                         f"(digest {world.digest} here, {digest} in the bag{hint})")
    return world


def bags_world(paths: Sequence[str | Path]) -> World:
    """The one world testbed bags were recorded in, each checked by name and digest
    (`recorded_world`); InputError naming the first bag of another world."""
    world = None
    for path in paths:
        meta = read_trial_metadata(path)
        this = recorded_world(meta["world"], meta["world_digest"], path)
        if world is None:
            world = this
        elif this.name != world.name:
            raise InputError(f"{path}: recorded in world {this.name!r}, the bags before it in {world.name!r} "
                             "(give each world's bags their own folder)")
    if world is None:
        raise InputError("no bags given")
    return world


def read_trial_metadata(path: str | Path) -> dict[str, Any]:
    """The /testbed/trial metadata of a testbed bag (world, goals, operator, seed, ...)."""
    with _Bag(path) as bag:
        return _metadata(bag)
