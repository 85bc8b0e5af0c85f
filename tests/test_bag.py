"""Trials as ROS 1 bags: exact round trips, atomic writes, stock rosbag, bags from elsewhere, bad input."""

import dataclasses
import json
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bridges.bag import (TIME_ORIGIN_NS, TYPES, check_recorded_bag, read_any_bag, read_trial_bag, read_trial_metadata,
                         typestore, write_trial_bag)
from testbed.errors import InputError
from testbed.trial import Trial, odometry_from_states, states_from_odometry
from testbed.world import load_world

ROOT = Path(__file__).resolve().parents[1]
LIDAR = {"angle_min": -np.pi, "angle_max": np.pi, "angle_increment": 2 * np.pi / 720, "scan_time": 0.1,
         "range_min": 0.1, "range_max": 30.0}


def make_trial(n: int = 300, seed: int = 0, events=((1.0, 24.44, 12.73),)) -> Trial:
    """A trial with random states in scenario1's goals (no simulation needed)."""
    rng = np.random.default_rng(seed)
    world = load_world("scenario1")
    raw = np.column_stack([rng.uniform(20, 38, n), rng.uniform(2, 17, n), rng.uniform(-3.2, 3.2, n)])
    quat, twist = odometry_from_states(raw, rng.normal(size=(n, 3)))
    pose, velocity = states_from_odometry(raw[:, :2], quat, twist)
    dt = 0.02
    scans = rng.uniform(0.1, 30, (n // 5, 720)).astype(np.float32)
    scans[:, ::7] = np.inf
    return Trial(
        world=world.name, world_digest=world.digest, goals=dict(world.goals), operator="p1", seed=seed,
        control_dt=dt, t=np.arange(n) * dt, pose=pose, velocity=velocity,
        true_goal=np.r_[np.ones(n // 2, int), np.zeros(n - n // 2, int)],
        cmd_t=np.arange(0, n, 2) * dt, cmd=rng.uniform(-0.5, 0.5, (len(range(0, n, 2)), 2)),
        version="0.1.0", start_pose=(28.7, 5.3, 1.55), goal_sequence=("b", "a"),
        scan_t=np.arange(0, n, 5) * dt, scans=scans, events=tuple(events), orientation=quat, twist=twist,
        meta={"lidar": LIDAR, "sim_seed": seed},
    )


ARRAYS = ("t", "pose", "velocity", "true_goal", "cmd_t", "cmd", "scan_t", "scans", "orientation", "twist")


def test_round_trip_is_bit_identical(tmp_path):
    trial = make_trial()
    back = read_trial_bag(write_trial_bag(trial, tmp_path / "a.bag"))
    for name in ARRAYS:
        a, b = getattr(trial, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    for name in ("world", "world_digest", "goals", "operator", "seed", "control_dt", "version", "start_pose",
                 "goal_sequence", "events"):
        assert getattr(back, name) == getattr(trial, name), name
    assert back.meta["lidar"] == LIDAR


def test_a_driven_trials_metadata_reads_back_equal(tmp_path):
    """The profile's ranges were tuples in the driven trial and lists in the one read back."""
    from testbed.driving import simulate_trial

    trial = simulate_trial(load_world("scenario1"), "p1", 3, lidar=False)
    back = read_trial_bag(write_trial_bag(trial, tmp_path / "a.bag"))
    assert back.meta == trial.meta and back.meta["profile"]["start_delay"] == trial.meta["profile"]["start_delay"]
    assert type(back.meta["profile"]["start_delay"]) is type(trial.meta["profile"]["start_delay"])


def test_goals_keep_their_order_whatever_their_names(tmp_path):
    """The metadata's keys are sorted, the goals' are not: their order is the estimators'."""
    world = load_world("scenario1")
    reordered = dataclasses.replace(world, goals=dict(reversed(list(world.goals.items()))))
    trial = dataclasses.replace(make_trial(), goals=dict(reordered.goals))
    path = write_trial_bag(trial, tmp_path / "a.bag")
    assert list(read_trial_bag(path).goals) == ["c", "b", "a"]
    assert list(read_trial_metadata(path)["goals"]) == ["c", "b", "a"]
    assert list(read_any_bag(path, world=reordered).goals) == ["c", "b", "a"]
    with pytest.raises(InputError, match=r"not the goals of world 'scenario1' \(in this order\)"):
        read_any_bag(path, world=world)


def test_without_scans(tmp_path):
    path = write_trial_bag(make_trial(), tmp_path / "a.bag", scan=False)
    back = read_trial_bag(path)
    assert back.scans is None and back.scan_t is None
    # no LaserScan in the bag, so no geometry in its metadata (docs/bags.md: null without scans)
    assert back.meta["lidar"] is None and read_trial_metadata(path)["lidar"] is None
    assert read_any_bag(path, world=load_world("scenario1")).scans is None
    assert read_trial_metadata(write_trial_bag(make_trial(), tmp_path / "b.bag"))["lidar"] == LIDAR


def test_true_goal_on_change_and_at_1hz(tmp_path):
    from rosbags.rosbag1 import Reader

    trial = make_trial(n=300)
    path = write_trial_bag(trial, tmp_path / "a.bag")
    store = typestore()
    with Reader(path) as reader:
        msgs = [(t, store.deserialize_ros1(raw, c.msgtype).data) for c, t, raw in reader.messages()
                if c.topic == "/intent/true_goal"]
        latched = [c for c in reader.connections if c.topic == "/testbed/trial"]
    # b from tick 0 (1 Hz: ticks 0, 50, 100), a from tick 150 (then 200, 250); times from 1 s
    assert [((t - TIME_ORIGIN_NS) // 20_000_000, g) for t, g in msgs] == [
        (0, "b"), (50, "b"), (100, "b"), (150, "a"), (200, "a"), (250, "a")]
    assert latched[0].ext.latching == 1


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    import bridges.bag as bag

    def boom(trial, path, scan):
        path.write_bytes(b"#ROSBAG V2.0\npartial")
        raise KeyboardInterrupt

    monkeypatch.setattr(bag, "_write", boom)
    with pytest.raises(KeyboardInterrupt):
        write_trial_bag(make_trial(), tmp_path / "a.bag")
    assert list(tmp_path.iterdir()) == []


def test_overwrites_atomically(tmp_path):
    path = write_trial_bag(make_trial(seed=1), tmp_path / "a.bag")
    write_trial_bag(make_trial(seed=2), path)
    assert read_trial_bag(path).seed == 2
    assert [p.name for p in tmp_path.iterdir()] == ["a.bag"]


def _foreign_bag(path, topic="/husky/odometry", goals=("c", "a"), with_truth=True, stamped=True, repeat=None,
                 commands=(), indications=()):
    """A bag as stock `rosbag record` on a robot would write it: odometry at 20 Hz with
    wall-clock stamps (all 0 unless `stamped`: a driver that leaves them unset; message `repeat`
    written twice), no testbed metadata; `commands`: linear.x of /cmd_vel messages, one per
    odometry message from the first; `indications`: (x, y) of /intent/indication points, likewise."""
    from rosbags.rosbag1 import Writer

    store = typestore()
    T = store.types
    base = 1_700_000_000_000_000_000
    with Writer(path) as w:
        odom = w.add_connection(topic, TYPES["/odom"], typestore=store)
        truth = w.add_connection("/intent/true_goal", TYPES["/intent/true_goal"], typestore=store)
        cmd_vel = w.add_connection("/cmd_vel", TYPES["/cmd_vel"], typestore=store) if commands else None
        pointed = w.add_connection("/intent/indication", TYPES["/intent/indication"], typestore=store) \
            if indications else None
        for i in range(40):
            t = base + i * 50_000_000
            stamp = t if stamped else 0
            yaw = 0.05 * i
            msg = T["nav_msgs/msg/Odometry"](
                header=T["std_msgs/msg/Header"](seq=i, stamp=T["builtin_interfaces/msg/Time"](
                    sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=20.0 + 0.01 * i, y=3.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=0.4, y=0.0, z=0.0),
                    angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1)), covariance=np.zeros(36)),
            )
            w.write(odom, t + 3_000_000, store.serialize_ros1(msg, TYPES["/odom"]))
            if i == repeat:  # published twice
                w.write(odom, t + 4_000_000, store.serialize_ros1(msg, TYPES["/odom"]))
            if i < len(commands):
                w.write(cmd_vel, t + 2_000_000, store.serialize_ros1(T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=commands[i], y=0.0, z=0.0),
                    angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)), TYPES["/cmd_vel"]))
            if i < len(indications):
                w.write(pointed, t + 2_000_000, store.serialize_ros1(T["geometry_msgs/msg/PointStamped"](
                    header=msg.header, point=T["geometry_msgs/msg/Point"](x=indications[i][0], y=indications[i][1],
                                                                          z=0.0)), TYPES["/intent/indication"]))
            if with_truth and i in (5, 20):
                w.write(truth, t + 3_000_000, store.serialize_ros1(T["std_msgs/msg/String"](
                    data=goals[0] if i == 5 else goals[1]), TYPES["/intent/true_goal"]))
    return path


def test_an_indication_the_bridge_ignored_is_left_out_of_a_bag_recorded_elsewhere(tmp_path):
    """The bridge ignores a goal-tool point that is not finite or beyond 1e9 m; scoring leaves it out."""
    path = _foreign_bag(tmp_path / "session.bag", indications=((24.4, 12.7), (float("nan"), 1.0), (1.0, 3e300)))
    trial = read_any_bag(path, world=load_world("scenario1"), odom_topic="/husky/odometry")
    assert [(x, y) for _, x, y in trial.events] == [(24.4, 12.7)]


def test_unset_stamps_of_indications_recorded_elsewhere_take_their_record_times(tmp_path):
    """A driver or a goal tool that leaves header.stamp at 0: the message took the time 0 on the
    odometry's wall clock, 1.7e9 s before the trial, so the indication fired at the first step
    (and a scan's, read the same way, made every step get the last scan). Like the bridge with a
    receive time, scoring takes the
    record time, on the odometry stamps' clock (each message here is recorded 1 ms before the
    odometry message of its stamp, and odometry 3 ms after its stamp)."""
    def unset(k, m):
        m.header.stamp.sec, m.header.stamp.nanosec = 0, 0
        return m

    world = load_world("scenario1")
    session = _foreign_bag(tmp_path / "session.bag", indications=((24.4, 12.7), (24.5, 12.6)))
    kept = read_any_bag(session, world=world, odom_topic="/husky/odometry")
    edited = read_any_bag(_edited(session, tmp_path / "unset.bag", "/intent/indication", unset), world=world,
                          odom_topic="/husky/odometry")
    assert [t for t, _, _ in kept.events] == pytest.approx([0.0, 0.05], abs=1e-6)
    assert [t for t, _, _ in edited.events] == pytest.approx([-0.001, 0.049], abs=1e-6)


def test_a_command_the_bridge_ignored_is_left_out_of_a_bag_recorded_elsewhere(tmp_path):
    """The bridge ignores a NaN /cmd_vel, and `rosbag record` keeps it: scoring leaves it out."""
    path = _foreign_bag(tmp_path / "session.bag", commands=(0.5, float("nan"), 0.4, float("inf")))
    trial = read_any_bag(path, world=load_world("scenario1"), odom_topic="/husky/odometry")
    assert trial.cmd.tolist() == [[0.5, 0.0], [0.4, 0.0]] and len(trial.cmd_t) == 2


def test_read_a_bag_recorded_elsewhere(tmp_path):
    world = load_world("scenario1")
    trial = read_any_bag(_foreign_bag(tmp_path / "robot.bag"), world=world, odom_topic="/husky/odometry")
    assert trial.goals == world.goals and len(trial.t) == 40
    np.testing.assert_allclose(np.diff(trial.t), 0.05)
    assert trial.t[0] == 0.0
    np.testing.assert_allclose(trial.pose[:, 2], 0.05 * np.arange(40))
    np.testing.assert_allclose(trial.velocity[:, 0], 0.4 * np.cos(0.05 * np.arange(40)))
    assert list(trial.true_goal[:5]) == [-1] * 5
    assert set(trial.true_goal[5:20]) == {2} and set(trial.true_goal[20:]) == {0}


def test_a_trial_recorded_elsewhere_has_no_seed_in_the_results(tmp_path):
    """It was given seed 0, which reads as a real seed; and it cannot be written as a testbed
    bag, which needs a seed to re-drive it."""
    robot = _foreign_bag(tmp_path / "robot.bag")
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(robot), "--odom-topic",
                           "/husky/odometry", "--world", "scenario1", "-e", "nearest", "--json", "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    [row] = json.loads(proc.stdout)["estimators"]["nearest"]["trials"]
    assert (row["seed"], row["operator"]) == (None, "")
    trial = read_any_bag(robot, world="scenario1", odom_topic="/husky/odometry")
    assert trial.seed is None
    with_commands = dataclasses.replace(trial, cmd_t=trial.t[::2].copy(), cmd=np.zeros((len(trial.t[::2]), 2)))
    with pytest.raises(InputError, match="cannot write this trial as a testbed bag: it has no seed"):
        write_trial_bag(with_commands, tmp_path / "again.bag")


def test_read_any_bag_checks_goals_of_testbed_bags(tmp_path):
    from testbed.errors import InputError

    path = write_trial_bag(make_trial(), tmp_path / "a.bag")
    assert read_any_bag(path, world=load_world("scenario1")).operator == "p1"
    with pytest.raises(InputError, match="not the goals of world 'scenario2'"):
        read_any_bag(path, world=load_world("scenario2"))
    world = load_world("scenario1")
    reordered = dataclasses.replace(world, goals=dict(reversed(list(world.goals.items()))))
    with pytest.raises(InputError, match=r"not the goals of world 'scenario1' \(in this order\)"):
        read_any_bag(path, world=reordered)


def test_run_bag_takes_a_testbed_bags_world_and_asks_a_foreign_one_for_world(tmp_path):
    """`--bag` of a testbed bag needs no --world (its metadata names it, as for --bags); a bag
    recorded elsewhere does, and says so."""
    path = write_trial_bag(make_trial(), tmp_path / "a.bag")
    scores = []
    for world in ([], ["--world", "scenario1"]):
        proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), *world, "-e", "nearest",
                               "--json", "--quiet"], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        scores.append(json.loads(proc.stdout)["estimators"]["nearest"])
    assert scores[0] == scores[1]
    robot = _foreign_bag(tmp_path / "robot.bag")
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(robot), "--odom-topic",
                           "/husky/odometry", "-e", "nearest", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {robot}: no /testbed/trial metadata: not a bag recorded by testbed "
        f"(score it with 'testbed run --bag {robot} --world W')\n"), proc.stderr


def test_run_bag_in_another_world_is_refused_before_any_model_trains(tmp_path):
    path = write_trial_bag(make_trial(), tmp_path / "a.bag")
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--world", "scenario2", "-e",
                           "mloii", "--param", "mloii.trials=6"], capture_output=True, text=True,
                          env={**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {path}: recorded in world 'scenario1' with goals "
        '{"a": [24.44, 12.73], "b": [29.08, 12.85], "c": [33.76, 12.6]}, '
        "which are not the goals of world 'scenario2' (in this order)\n"), proc.stderr


def test_foreign_bag_whose_odometry_stamps_are_not_set(tmp_path):
    """All 40 stamps 0 were read as one step at the last pose and scored 100 %."""
    path = _foreign_bag(tmp_path / "robot.bag", stamped=False)
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--world", "scenario1",
                           "--odom-topic", "/husky/odometry", "-e", "nearest", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {path}: /husky/odometry: 39 of 40 messages repeat an earlier header.stamp with another "
        "pose or twist (stamps not set?); the odometry's times come from its header stamps\n"), proc.stderr



def test_foreign_bag_whose_odometry_time_goes_back_is_refused_where_it_does(tmp_path):
    """Stamps 3 s back from message 20 on (a bag played with --loop, a restarted robot) were
    sorted into one trial, the two runs interleaved; at exactly 3 s back, where stamps then
    repeat, the error blamed unset stamps. The message names the earlier message, so that a
    stamp out of place is found too. Less than a second out of order is still sorted."""
    def back(seconds):
        def edit(k, m):
            if k >= 20:
                total = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - int(seconds * 1e9)
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(total, 10**9)
            return m
        return edit

    robot = _foreign_bag(tmp_path / "robot.bag")
    for seconds, shown in ((3.011, "2.961"), (3.0, "2.95")):
        path = _edited(robot, tmp_path / f"back{seconds}.bag", "/husky/odometry", back(seconds))
        proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--world", "scenario1",
                               "--odom-topic", "/husky/odometry", "-e", "nearest", "--quiet"], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 2 and proc.stderr == (
            f"testbed: error: {path}: /husky/odometry: message 20 (counting from 0): header.stamp {shown} s before "
            "message 19's: the odometry goes back in time (a bag played with --loop, a robot restarted, a stamp out "
            "of place?); a bag is one trial\n"), proc.stderr
    # one stamp 5 s ahead (sorting moved its pose 5 s on, a jump): the message after it is behind that one
    ahead = _edited(robot, tmp_path / "ahead.bag", "/husky/odometry",
                    lambda k, m: (setattr(m.header.stamp, "sec", m.header.stamp.sec + 5) or m) if k == 20 else m)
    with pytest.raises(InputError, match=r"message 21 \(counting from 0\): header.stamp 4.95 s before message 20's"):
        read_any_bag(ahead, world=load_world("scenario1"), odom_topic="/husky/odometry")
    jitter = read_any_bag(_edited(robot, tmp_path / "jitter.bag", "/husky/odometry", back(0.06)),
                          world=load_world("scenario1"), odom_topic="/husky/odometry")
    assert np.all(np.diff(jitter.t) > 0)


def test_a_trial_a_testbed_bag_cannot_hold_is_not_written(tmp_path):
    """Stamps are written as control ticks: a trial read from a bag recorded elsewhere with
    jittered stamps had its times moved (by up to 2.1 ms, into a bag its own reader refused),
    and a single-message one (control_dt 0) was a ZeroDivisionError. One without commands was
    written, and no reader took the bag back."""
    world = load_world("scenario1")
    robot = _foreign_bag(tmp_path / "robot.bag")
    jitter = _edited(robot, tmp_path / "jitter.bag", "/husky/odometry",
                     lambda k, m: (setattr(m.header.stamp, "nanosec", m.header.stamp.nanosec + 1_300_000) or m)
                     if k == 7 else m)
    off_grid = read_any_bag(jitter, world=world, odom_topic="/husky/odometry")
    slow = make_trial()
    for trial, why in ((off_grid, r"its times are not ticks of its control_dt \(0.05 s\)"),
                       (dataclasses.replace(slow, control_dt=0.0), r"its control_dt \(0 s\) is not from 0.0001 to 1 s"),
                       (dataclasses.replace(slow, control_dt=1.5, t=slow.t * 75),  # which the reader refuses
                        r"its control_dt \(1.5 s\) is not from 0.0001 to 1 s"),
                       (read_any_bag(robot, world=world, odom_topic="/husky/odometry"),
                        r"it has no commands \(nothing to re-drive it by\)")):
        with pytest.raises(InputError, match=r"a.bag: cannot write this trial as a testbed bag: " + why):
            write_trial_bag(trial, tmp_path / "a.bag")
    assert not (tmp_path / "a.bag").exists()


def test_a_bag_recorded_elsewhere_with_bad_odometry_is_refused_before_any_estimator_prepares(tmp_path):
    """Its odometry was read only once the estimators were prepared, so MLOII trained a model
    for a new world first (minutes), then the bag was refused. An estimator whose prepare
    leaves a file shows which comes first."""
    from fakeplugins import MEDDLING, fake_distribution

    fake_distribution(tmp_path / "site", "meddling-plugin", {"tb_meddling": MEDDLING})
    robot = _foreign_bag(tmp_path / "robot.bag")
    path = _edited(robot, tmp_path / "nan.bag", "/husky/odometry",
                   lambda k, m: (setattr(m.pose.pose.position, "x", float("nan")) or m) if k == 3 else m)
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--world", "scenario1",
                           "--odom-topic", "/husky/odometry", "-e", "prepare-marks", "--quiet"], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(tmp_path / "site"),
                                                           TB_PREPARED=str(tmp_path / "prepared")))
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {path}: /husky/odometry: message 3 (counting from 0): the position is not finite\n")
    assert not (tmp_path / "prepared").exists()


def test_foreign_bag_whose_odometry_spans_over_a_day(tmp_path):
    """One stamp 63 years on made run --bag allocate its update grid over the span (149 GiB):
    the odometry may span 24 h (here 25 h, a grid small enough that the test cannot exhaust the
    memory without the check); a gap within that costs nothing more."""
    def later(seconds):
        def edit(k, m):
            if k == 39:
                m.header.stamp.sec += seconds
            return m
        return edit

    robot = _foreign_bag(tmp_path / "robot.bag")
    path = _edited(robot, tmp_path / "day.bag", "/husky/odometry", later(25 * 3600))
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--world", "scenario1",
                           "--odom-topic", "/husky/odometry", "-e", "nearest"], capture_output=True,
                          text=True, timeout=120)  # with the progress bar, cleared before the error
    assert proc.returncode == 2 and proc.stderr.splitlines()[-1] == (
        f"testbed: error: {path}: /husky/odometry: message 39 (counting from 0): header.stamp 90001.9 s after "
        "message 0's; the odometry may span at most 86400 s (24 h)"), proc.stderr
    gap = read_any_bag(_edited(robot, tmp_path / "gap.bag", "/husky/odometry", later(24 * 3600 - 2)),
                       world=load_world("scenario1"), odom_topic="/husky/odometry")
    assert gap.duration == 24 * 3600 - 0.05

def test_an_odometry_message_recorded_twice_is_read_once(tmp_path):
    """The same stamp with the same pose and twist is a message published twice, not a conflict."""
    world = load_world("scenario1")
    once = read_any_bag(_foreign_bag(tmp_path / "robot.bag"), world=world, odom_topic="/husky/odometry")
    twice = _foreign_bag(tmp_path / "twice.bag", repeat=7)
    read = read_any_bag(twice, world=world, odom_topic="/husky/odometry")
    assert np.array_equal(read.t, once.t) and np.array_equal(read.pose, once.pose)


def test_foreign_bag_without_odometry(tmp_path):
    from testbed.errors import InputError

    path = _foreign_bag(tmp_path / "robot.bag")
    with pytest.raises(InputError, match=r"robot.bag: no odometry: topic /odom is not in the bag"):
        read_any_bag(path, world=load_world("scenario1"))


def test_foreign_bag_with_unknown_goal(tmp_path):
    from testbed.errors import InputError

    path = _foreign_bag(tmp_path / "robot.bag", goals=("c", "zz"))
    with pytest.raises(InputError, match="unknown goal 'zz'"):
        read_any_bag(path, world=load_world("scenario1"), odom_topic="/husky/odometry")


def test_without_true_goal_nothing_is_scored(tmp_path):
    """No /intent/true_goal topic, or the topic without messages: every step is unknown, and
    `run --bag` scores nothing (exit 0, and says so) instead of failing."""
    world = load_world("scenario1")
    absent = _without(tmp_path, _foreign_bag(tmp_path / "robot.bag"), "/intent/true_goal")
    silent = _foreign_bag(tmp_path / "silent.bag", with_truth=False)
    for path in (absent, silent):
        assert set(read_any_bag(path, world=world, odom_topic="/husky/odometry").true_goal) == {-1}
        proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--odom-topic",
                               "/husky/odometry", "--world", "scenario1", "-e", "nearest", "--json", "--quiet"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert "no step of any trial has a true goal" in proc.stderr and "so nothing was scored" in proc.stderr
        (trial,) = json.loads(proc.stdout)["estimators"]["nearest"]["trials"]
        assert trial["error"] == "no ground truth in this trial"
    own = write_trial_bag(make_trial(), tmp_path / "own" / "a.bag")
    assert set(read_trial_bag(_without(own.parent, own, "/intent/true_goal")).true_goal) == {-1}


def _appended(source, out, extra):
    """A copy of the bag `source` with `extra` messages: (topic, msgtype, t_ns, message)."""
    from rosbags.rosbag1 import Reader, Writer

    store = typestore()
    with Reader(source) as reader, Writer(out) as writer:
        conns = {}
        for c, t, raw in reader.messages():
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            writer.write(conns[c.topic], t, raw)
        for topic, msgtype, t, msg in extra:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t, store.serialize_ros1(msg, msgtype))
    return out


def test_an_optional_topic_it_cannot_use_is_left_out_of_a_bag_recorded_elsewhere(tmp_path):
    """A TwistStamped /cmd_vel or scans of two lengths refused the whole bag, whose odometry
    is all scoring needs."""
    T = typestore().types
    t0 = 1_700_000_000_000_000_000

    def header(k):
        return T["std_msgs/msg/Header"](seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=t0 // 10**9,
                                                                                   nanosec=k * 100_000_000),
                                        frame_id="base_laser")

    def scan(k, beams):
        return T["sensor_msgs/msg/LaserScan"](header=header(k), angle_min=-2.0, angle_max=2.0, angle_increment=4 / beams,
                                              time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=30.0,
                                              ranges=np.full(beams, 5.0, np.float32), intensities=np.zeros(0, np.float32))

    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    stamped = T["geometry_msgs/msg/TwistStamped"](header=header(0), twist=T["geometry_msgs/msg/Twist"](
        linear=zero, angular=zero))
    path = _appended(_foreign_bag(tmp_path / "robot.bag"), tmp_path / "mixed.bag", [
        ("/cmd_vel", "geometry_msgs/msg/TwistStamped", t0, stamped),
        ("/scan", TYPES["/scan"], t0, scan(0, 720)), ("/scan", TYPES["/scan"], t0 + 100_000_000, scan(1, 360)),
    ])
    trial = read_any_bag(path, world=load_world("scenario1"), odom_topic="/husky/odometry")
    assert len(trial.t) == 40 and len(trial.cmd) == 0 and trial.scans is None
    assert trial.meta["notes"] == ["/cmd_vel is geometry_msgs/TwistStamped, not geometry_msgs/Twist: left out",
                                   "/scan: scans of different lengths (360, 720 beams): left out"]
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--bag", str(path), "--odom-topic",
                           "/husky/odometry", "--world", "scenario1", "-e", "nearest", "--json", "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines() == [
        f"testbed: {path}: /cmd_vel is geometry_msgs/TwistStamped, not geometry_msgs/Twist: left out",
        f"testbed: {path}: /scan: scans of different lengths (360, 720 beams): left out"]
    assert json.loads(proc.stdout)["estimators"]["nearest"]["trials"][0]["accuracy"] >= 0


def test_a_testbed_bag_re_recorded_on_the_wall_clock_is_scored_as_one_from_elsewhere(tmp_path):
    """`rosbag play` without --clock into `rosbag record` keeps /testbed/trial but records every
    message at wall-clock time: read by record time against its stamps, it had no true goal."""
    from rosbags.rosbag1 import Reader, Writer

    original = write_trial_bag(make_trial(), tmp_path / "a.bag")
    copy = tmp_path / "re-recorded.bag"
    with Reader(original) as reader, Writer(copy) as writer:
        conns = {}
        for c, t, raw in reader.messages():
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            writer.write(conns[c.topic], t + 1_700_000_000_000_000_000 + 1_234_567, raw)
    with pytest.raises(InputError, match=r"re-recorded.bag: /odom: recorded on another clock than its header stamps "
                                         r"\(re-recorded by rosbag record without rosbag play --clock"):
        read_trial_bag(copy)
    world = load_world("scenario1")
    trial = read_any_bag(copy, world=world)
    assert trial.meta["notes"][0].startswith("/testbed/trial: recorded on another clock than its /odom stamps")
    np.testing.assert_array_equal(trial.true_goal, read_any_bag(original, world=world).true_goal)
    # read as a bag from elsewhere, its goals come from the world: run's early check agrees
    moved = tmp_path / "moved.yaml"
    moved.write_text((ROOT / "worlds/scenario1.yaml").read_text().replace("name: scenario1", "name: moved")
                     .replace("[24.44, 12.73]", "[24.40, 12.73]"))
    check_recorded_bag(copy, load_world(moved))
    with pytest.raises(InputError, match="not the goals of world 'moved'"):
        check_recorded_bag(original, load_world(moved))


# --------------------------------------------------------------------------- bad input, through the CLI


def _edited(source, out, topic: str, edit=None, retime=None):
    """A copy of the bag `source` at `out` in which the k-th message m on `topic` becomes
    `edit(k, m)` (a message of the topic's type, or serialised bytes as they are), recorded at
    `retime(k, t)` (ns) if given; without either the topic is left out."""
    from rosbags.rosbag1 import Reader, Writer

    store = typestore()
    seen = 0
    with Reader(source) as reader, Writer(out) as writer:
        conns = {}
        for c, t, raw in reader.messages():
            if c.topic == topic:
                if edit is None and retime is None:
                    continue
                if edit is not None:
                    edited = edit(seen, store.deserialize_ros1(raw, c.msgtype))
                    raw = edited if isinstance(edited, memoryview) else store.serialize_ros1(edited, c.msgtype)
                t = t if retime is None else retime(seen, t)
                seen += 1
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                                                       latching=c.ext.latching)
            writer.write(conns[c.topic], t, raw)
    return out


def _without(tmp_path, source, drop: str):
    """A copy of the bag `source` without topic `drop`."""
    return _edited(source, tmp_path / f"no{drop.replace('/', '_')}.bag", drop)


def _undecodable(source, out, topic: str, k: int):
    """A copy of the bag `source` whose k-th message on `topic` holds a std_msgs/String."""
    from rosbags.typesys.stores.ros1_noetic import std_msgs__msg__String as String

    text = typestore().serialize_ros1(String(data="x"), "std_msgs/msg/String")
    return _edited(source, out, topic, edit=lambda i, m: text if i == k else m)


def _bad_inputs(tmp_path):
    good = write_trial_bag(make_trial(), tmp_path / "good.bag")
    text = tmp_path / "notes.bag"
    text.write_text("this is not a bag\n")
    truncated = tmp_path / "truncated.bag"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    unindexed = tmp_path / "unindexed.bag"
    data = bytearray(good.read_bytes())
    # the bag header's index_pos field (after '#ROSBAG V2.0\n', a 4-byte header length and
    # the 'index_pos=' field) set to 0, as `rosbag record` leaves it when killed
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at:at + 8] = bytes(8)
    unindexed.write_bytes(bytes(data))
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    return {
        "not a bag": (text, "not a readable ROS 1 bag (File magic is invalid)"),
        "empty": (empty, "not a readable ROS 1 bag"),
        "truncated": (truncated, "not a readable ROS 1 bag"),
        "unindexed": (unindexed, "not a readable ROS 1 bag (Bag is not indexed, reindex before reading)"),
        "no cmd_vel": (_without(tmp_path, good, "/cmd_vel"), "no /cmd_vel commands"),
        "no metadata": (_without(tmp_path, good, "/testbed/trial"), "no /testbed/trial metadata"),
        "undecodable": (_undecodable(good, tmp_path / "undecodable.bag", "/odom", 4),
                        "/odom: message 4 (counting from 0, in record time order) does not decode as nav_msgs/Odometry"),
        "missing": (tmp_path / "nowhere.bag", "no such bag file"),
        "device": ("/dev/null", "is a device, pipe or socket, not a bag file"),
    }


def test_bad_bags_give_one_line_and_exit_2(tmp_path):
    for case, (path, message) in _bad_inputs(tmp_path).items():
        proc = subprocess.run([sys.executable, "-m", "testbed", "replay", str(path)], capture_output=True, text=True)
        assert proc.returncode == 2, (case, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, (case, proc.stderr)
        assert lines[0].startswith(f"testbed: error: {path}: ") and message in lines[0], (case, lines[0])


def _damaged_bags(tmp_path):
    """Bytes of a good bag changed where rosbags' reader does not check them itself, with what
    used to escape: {case: (path, message)}."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag")
    data = good.read_bytes()

    def u32(at: int) -> int:
        return struct.unpack_from("<I", data, at)[0]

    def damaged(name: str, at: int, new: bytes):
        path = tmp_path / f"{name}.bag"
        path.write_bytes(data[:at] + new + data[at + len(new):])
        return path

    index_pos = struct.unpack_from("<Q", data, data.index(b"index_pos=") + len(b"index_pos="))[0]
    # records are <header length> <header> <data length> <data>: the first chunk follows the bag
    # header record, its data length follows its header
    chunk = 13 + 4 + u32(13) + 4 + u32(13 + 4 + u32(13))
    size_at = chunk + 4 + u32(chunk)
    unreadable = "not a readable ROS 1 bag (damaged: "
    return {
        "UnicodeDecodeError": (damaged("name", data.index(b"index_pos="), b"\x90"),
                               unreadable + "'utf-8' codec can't decode byte 0x90"),
        "ValueError": (damaged("op", data.index(b"op=\x03") + 3, b"\xfc"),
                       unreadable + "252 is not a valid RecordType)"),
        "AssertionError": (damaged("size1", size_at, struct.pack("<I", u32(size_at) + 1)),
                           unreadable + "AssertionError)"),
        # the chunk's data length leads to 2 bytes before the end, where its index records should be
        "struct.error": (damaged("size2", size_at, struct.pack("<I", len(data) - 2 - (size_at + 4))),
                         unreadable + "unpack_from requires a buffer of at least 4 bytes"),
        # the /testbed/trial connection given the id of /cmd_vel: Twist messages read as metadata
        "AttributeError": (damaged("conn", data.index(b"conn=", index_pos) + 5, struct.pack("<I", 1)),
                           "damaged bag (a /testbed/trial index entry leads to a /cmd_vel message)"),
    }


def test_damaged_bags_give_one_line_and_exit_2(tmp_path):
    from testbed.errors import InputError

    world = load_world("scenario1")
    for case, (path, message) in _damaged_bags(tmp_path).items():
        proc = subprocess.run([sys.executable, "-m", "testbed", "replay", str(path)], capture_output=True, text=True)
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2 and len(lines) == 1, (case, proc.stderr)
        assert lines[0].startswith(f"testbed: error: {path}: {message}"), (case, proc.stderr)
        with pytest.raises(InputError, match=re.escape(f"{path}: {message}")):  # run --bag
            read_any_bag(path, world=world)


def _with_metadata(tmp_path, source, name: str, change):
    """A copy of the bag `source` whose /testbed/trial JSON is `change(metadata)` (a JSON text)."""
    String = typestore().types["std_msgs/msg/String"]
    return _edited(source, tmp_path / f"{name}.bag", "/testbed/trial",
                   lambda k, m: String(data=change(json.loads(m.data))))


def test_bad_metadata_names_the_field(tmp_path):
    from testbed.errors import InputError

    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def field(key, value):
        return lambda meta: json.dumps({**meta, key: value})

    cases = {
        "data5": (lambda meta: "5", "expected a JSON object, got 5"),
        "datanull": (lambda meta: "null", "expected a JSON object, got null"),
        "goalslist": (field("goals", [[1, 2]]), "goals: expected an object of goal name -> [x, y]"),
        "goalsnull": (field("goals", None), "goals: expected an object of goal name -> [x, y]"),
        "goalsword": (field("goals", {"a": [1, "x"]}), 'goals: expected an object of goal name -> [x, y], at least '
                                                       'one goal, got {"a": [1, "x"]}'),
        "dtword": (field("control_dt", "abc"), 'control_dt: expected a positive number of seconds from 0.0001 to 1, got "abc"'),
        "dtnan": (field("control_dt", float("nan")), "control_dt: expected a positive number of seconds from 0.0001 to 1, got nan"),
        "dtneg": (field("control_dt", -0.02), "control_dt: expected a positive number of seconds from 0.0001 to 1, got -0.02"),
        "dt0": (field("control_dt", 0), "control_dt: expected a positive number of seconds from 0.0001 to 1, got 0"),
        "dt1ns": (field("control_dt", 1e-9), "control_dt: expected a positive number of seconds from 0.0001 to 1, "
                                             "got 1e-09"),
        "dt2s": (field("control_dt", 2), "control_dt: expected a positive number of seconds from 0.0001 to 1, got 2"),
        "seed": (field("seed", "7"), 'seed: expected an integer >= 0, got "7"'),
        "index": (field("trial_index", -1), "trial_index: expected an integer >= 0, got -1"),
        "simseed": (field("sim_seed", None), "sim_seed: expected an integer >= 0, got null"),
        "start": (field("start_pose", [1, "a"]), 'start_pose: expected null or [x, y, yaw], got [1, "a"]'),
        "sequence": (field("goal_sequence", ["zz"]), 'goal_sequence: expected a list of goal names, got ["zz"]'),
        "format2": (field("format", 2), "format: expected 1 (the layout this testbed reads; a newer testbed wrote "
                                        "this bag?), got 2"),
        "formattrue": (field("format", True), "format: expected 1 (the layout this testbed reads"),
        "endlist": (field("end", ["goal"]), 'end: expected a string (why the drive ended), got ["goal"]'),
    }
    world = load_world("scenario1")
    for name, (change, message) in cases.items():
        path = _with_metadata(tmp_path, good, name, change)
        for read in (read_trial_bag, lambda p: read_any_bag(p, world=world)):
            with pytest.raises(InputError) as info:
                read(path)
            assert str(info.value).startswith(f"{path}: /testbed/trial: {message}"), (name, str(info.value))
    # through the CLI: one line, exit 2 (control_dt 0 crashed replay and gave run --bag a bogus 100 %)
    path = tmp_path / "dt0.bag"
    for args in (["replay", str(path)],
                 ["run", "--bag", str(path), "--world", "scenario1", "-e", "nearest", "--quiet"]):
        proc = subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True)
        assert proc.returncode == 2 and proc.stderr == (f"testbed: error: {path}: /testbed/trial: control_dt: "
                                                        "expected a positive number of seconds from 0.0001 to 1, got 0\n"), proc.stderr


@pytest.mark.parametrize("orientation, norm", [((0.0, 0.0, 0.0, 0.0), "0"), ((0.0, 0.0, 1e300, 1e300), "1.41421e+300")])
def test_odometry_whose_orientation_is_no_unit_quaternion(tmp_path, orientation, norm):
    """An orientation never set (all zeros) has no yaw; a huge one overflowed into warnings and
    a made-up yaw."""

    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def set_at_4(k, m):
        if k == 4:
            o = m.pose.pose.orientation
            o.x, o.y, o.z, o.w = orientation
        return m

    path = _edited(good, tmp_path / "q.bag", "/odom", set_at_4)
    message = f"{path}: /odom: message 4 (counting from 0): the orientation is not a unit quaternion (norm {norm})"
    with pytest.raises(InputError) as info:
        read_any_bag(path, world=load_world("scenario1"))
    assert str(info.value) == message


def test_unit_quaternions_within_rviz_tolerance():
    from testbed.trial import unit_quaternions

    unit = np.array([0.0, 0.0, 0.6, 0.8])
    q = [unit, unit * 1.009, unit * 0.991, unit * 1.011, unit * 0.989, (0, 0, 0, 0), (0, 0, np.nan, 1), (0, 0, np.inf, 1)]
    assert unit_quaternions(np.array(q, dtype=float)).tolist() == [True, True, True, False, False, False, False, False]


def test_a_command_before_the_time_origin_is_refused(tmp_path):
    """Replay starts at the origin and never applied it: 'NOT bit-identical' for a bad bag."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)
    path = _edited(good, tmp_path / "early.bag", "/cmd_vel", retime=lambda k, t: t - 500_000_000 if k == 0 else t)
    with pytest.raises(InputError) as info:
        read_trial_bag(path)
    assert str(info.value) == f"{path}: /cmd_vel: message 0 (counting from 0) was recorded 0.5 s before time_origin_ns"


@pytest.mark.parametrize("value, problem", [(float("nan"), "is not finite"), (3e300, "is beyond ±1e+09")])
def test_odometry_that_is_not_finite_or_out_of_range(tmp_path, value, problem):
    """NaN in /odom (crashed run --bag; replay reported 'deviation nan'), or a value so large
    the features overflow: one line naming the bag, the topic and the message."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def bad_at_10(k, m):
        if k == 10:
            m.pose.pose.position.x = value
        return m

    path = _edited(good, tmp_path / "bad.bag", "/odom", bad_at_10)
    for args in (["replay", str(path)],
                 ["run", "--bag", str(path), "--world", "scenario1", "-e", "nearest", "--quiet"]):
        proc = subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True)
        assert proc.returncode == 2 and proc.stderr == (f"testbed: error: {path}: /odom: message 10 (counting from 0): "
                                                        f"the position {problem}\n"), (args, proc.stderr)



def _refused_by_replay_and_run(path, message: str) -> None:
    """`testbed replay` and `testbed run --bag` both refuse `path` with the one line `path: message`."""
    for args in (["replay", str(path)],
                 ["run", "--bag", str(path), "--world", "scenario1", "-e", "nearest", "--quiet"]):
        proc = subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and proc.stderr == f"testbed: error: {path}: {message}\n", (args, proc.stderr)


def test_time_origin_beyond_int64_or_after_the_odometry(tmp_path):
    """A huge time_origin_ns overflowed the stamps (10**30) or left no tick (10**18: replay's
    IndexError, and run --bag scored it)."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def origin(value):
        return lambda meta: json.dumps({**meta, "time_origin_ns": value})

    _refused_by_replay_and_run(_with_metadata(tmp_path, good, "huge", origin(10**30)),
                               "/testbed/trial: time_origin_ns: expected an integer from 0 to 2**63 - 1 (ns), "
                               "got 100000...(31 digits)")
    _refused_by_replay_and_run(_with_metadata(tmp_path, good, "late", origin(10**18)),
                               f"/testbed/trial: time_origin_ns: {10**18} lies after the first /odom header.stamp "
                               f"({TIME_ORIGIN_NS} ns)")
    # at or before the first stamp is a time origin (before it: the trial starts later than 0,
    # where first_ns says it does; an older bag, which does not say, is taken at its word)
    def earlier(meta):
        return json.dumps({**meta, "time_origin_ns": TIME_ORIGIN_NS - 20_000_000, "first_ns": {"/odom": 20_000_000}})

    early = read_trial_bag(_with_metadata(tmp_path, good, "early", earlier))
    assert early.t[0] == 0.02
    old = read_trial_bag(_with_metadata(tmp_path, good, "early-old", lambda meta: json.dumps(
        {k: v for k, v in {**meta, "time_origin_ns": TIME_ORIGIN_NS - 20_000_000}.items() if k != "first_ns"})))
    assert old.t[0] == 0.02


def test_control_dt_replay_cannot_reproduce(tmp_path):
    """control_dt 1 ns passed as a positive number of seconds, and replay then simulated
    6e9 ticks (it hung); replay re-drives the simulator's own tick only, 0.02 s."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def dt(value):
        return lambda meta: json.dumps({**meta, "control_dt": value})

    _refused_by_replay_and_run(_with_metadata(tmp_path, good, "dt1ns", dt(1e-9)),
                               "/testbed/trial: control_dt: expected a positive number of seconds from 0.0001 to 1, "
                               "got 1e-09")
    # the stamps are on a 10 ms tick too, so the bag reads (and scores), but the simulator steps 20 ms
    path = _with_metadata(tmp_path, good, "dt10ms", dt(0.01))
    assert read_trial_bag(path).control_dt == 0.01
    proc = subprocess.run([sys.executable, "-m", "testbed", "replay", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr == (f"testbed: error: {path}: /testbed/trial: control_dt: 0.01 s is not "
                                                    "the simulator's control tick (0.02 s): cannot re-drive it\n"), \
        proc.stderr


def test_commands_that_are_not_finite(tmp_path):
    """NaN or inf in /cmd_vel (replay crashed with a ValueError from the simulation): one line
    naming the bag, the topic, the message and the field, as for /odom."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)

    def at_7(field, value):
        def edit(k, m):
            if k == 7:
                setattr(m.linear if field == "linear.x" else m.angular, field[-1], value)
            return m
        return edit

    for field, value in (("linear.x", float("nan")), ("angular.z", float("inf"))):
        path = _edited(good, tmp_path / f"{field}.bag", "/cmd_vel", at_7(field, value))
        _refused_by_replay_and_run(path, f"/cmd_vel: message 7 (counting from 0): {field} is not finite ({value})")

def test_indications_that_are_not_finite_or_out_of_range(tmp_path):
    """A testbed bag's goal-tool points were checked when recorded: one that is not finite or
    beyond 1e9 m is refused, naming the message and the field, as a command is."""
    good = write_trial_bag(make_trial(), tmp_path / "good.bag", scan=False)
    for field, value, problem in (("x", float("nan"), "is not finite (nan)"), ("y", 3e300, "is beyond ±1e+09 (3e+300)")):
        def edit(k, m):
            setattr(m.point, field, value)
            return m

        path = _edited(good, tmp_path / f"{field}.bag", "/intent/indication", edit)
        _refused_by_replay_and_run(path, f"/intent/indication: message 0 (counting from 0): point.{field} {problem}")


def test_unknown_operator_profile(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", "scenario1", "--operator", "p9",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "testbed: error: --operator: unknown operator profile 'p9' (known: p1, p2, p3, p4)"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("digits, length", [(241, 263), (218, 240)])
def test_a_bag_name_too_long_is_refused_before_any_trial_and_no_folder_is_left(tmp_path, digits, length):
    """A seed of 241 digits made a name over 255 bytes: the trial was driven, then writing it
    failed, and the folder made for it stayed behind, empty. A name of 240 bytes is too long
    for the temporary name the bag is written under first."""
    out = tmp_path / "new"
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", "scenario1", "--seed",
                           "1" + "0" * (digits - 1), "--quiet", "--out", str(out)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1
    assert proc.stderr.endswith(f"-000.bag: file name too long for this file system ({length} bytes, at most 229, "
                                "as it is written under a temporary name first); nothing was written\n")
    assert not out.exists()


def test_the_longest_bag_name_the_check_lets_through_is_written(tmp_path):
    """229 bytes: the temporary name beside it is at most 255."""
    seed = "1" + "0" * 206  # scenario1-p1-s<207 digits>-000.bag
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", "scenario1", "--seed", seed,
                           "--no-scan", "--quiet", "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    (bag,) = tmp_path.glob("*.bag")
    assert len(bag.name) == 229


def test_metadata_json_is_complete(tmp_path):
    from rosbags.rosbag1 import Reader

    path = write_trial_bag(make_trial(), tmp_path / "a.bag")
    with Reader(path) as reader:
        (c, _, raw), = [m for m in reader.messages() if m[0].topic == "/testbed/trial"]
        meta = json.loads(typestore().deserialize_ros1(raw, c.msgtype).data)
    for key in ("world", "world_digest", "goals", "operator", "seed", "trial_index", "version", "control_dt",
                "start_pose", "goal_sequence"):
        assert key in meta
    assert meta["goals"]["a"] == [24.44, 12.73]


def test_stock_rosbag_reads_our_bag(tmp_path, stock_rosbag):
    """Debian's python3-rosbag (installed by tools/test.sh): `rosbag info` and read_messages."""
    trial = make_trial()
    path = write_trial_bag(trial, tmp_path / "a.bag")
    info = subprocess.run([shutil.which("rosbag") or "/usr/bin/rosbag", "info", str(path)], capture_output=True, text=True, check=True).stdout
    assert "tf2_msgs/TFMessage" in info and "/testbed/trial" in info
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    with stock_rosbag.Bag(str(path)) as bag:
        for topic, msg, t in bag.read_messages():
            counts[topic] = counts.get(topic, 0) + 1
            types[topic] = msg._type
            if topic == "/odom":
                assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
            if topic == "/scan":
                assert msg.header.frame_id == "base_laser" and len(msg.ranges) == 720
    assert types == {k: v.replace("/msg/", "/") for k, v in TYPES.items()}
    assert counts == {"/odom": 300, "/tf": 300, "/cmd_vel": 150, "/scan": 60, "/intent/true_goal": 6,
                      "/testbed/trial": 1, "/intent/indication": 1}


def test_stock_rosbag_reindex_keeps_our_bag(tmp_path):
    """The bag header record is stock size (4104 bytes with its length fields), so `rosbag
    reindex`, which rewrites it in place, leaves every message; on a bag cut short (a copy
    interrupted) it recovers the chunks before the cut, as bags.md says, and the copy is then
    refused as not the whole trial (it was read, and scored, as if it were)."""
    trial = make_trial(n=1000)  # two chunks
    path = write_trial_bag(trial, tmp_path / "a.bag")
    data = path.read_bytes()
    (header_len,) = struct.unpack_from("<I", data, 13)
    (data_len,) = struct.unpack_from("<I", data, 17 + header_len)
    assert header_len + data_len == 4096
    rosbag = shutil.which("rosbag") or "/usr/bin/rosbag"
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[:len(data) * 3 // 4])
    for bag in (path, cut):
        subprocess.run([rosbag, "reindex", str(bag)], capture_output=True, check=True)
    back = read_trial_bag(path)
    for name in ARRAYS:
        assert np.array_equal(getattr(trial, name), getattr(back, name)), name
    from rosbags.rosbag1 import Reader

    with Reader(cut) as reader:  # the chunks before the cut, recovered
        kept = {c.topic: len(reader.indexes[c.id]) for c in reader.connections}
    assert kept["/odom"] == len(trial.t) and 0 < kept.get("/scan", 0) < len(trial.scan_t)
    with pytest.raises(InputError) as err:
        read_trial_bag(cut)
    assert re.fullmatch(rf"{re.escape(str(cut))}: /scan: ends at \d+\.\d\d s, but the trial's ran to 19\.90 s "
                        r"\(last_ns in /testbed/trial\): the bag was cut short \(and repaired by rosbag reindex\?\), so it "
                        r"is not the whole trial", str(err.value)), str(err.value)


def test_unwritable_output_folder(tmp_path):
    if os.geteuid() == 0:
        target = tmp_path / "file"
        target.write_text("a file where the folder should be")
        out = target / "sub"
    else:
        out = tmp_path / "locked"
        out.mkdir()
        out.chmod(0o500)
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", "scenario1", "--out", str(out),
                           "--no-scan", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and str(out) in proc.stderr


def test_a_bag_of_another_world_names_its_goals_json_style(tmp_path):
    from testbed.errors import InputError

    path = write_trial_bag(make_trial(), tmp_path / "s1.bag", scan=False)
    with pytest.raises(InputError) as err:
        read_any_bag(path, world=load_world("scenario2"))
    assert str(err.value) == (f"{path}: recorded in world 'scenario1' with goals "
                              '{"a": [24.44, 12.73], "b": [29.08, 12.85], "c": [33.76, 12.6]}, '
                              "which are not the goals of world 'scenario2' (in this order)")


def test_tf_places_the_lidar_when_the_bag_has_scans(tmp_path):
    """RViz or a SLAM node playing a bag could not place /scan: /tf had only odom -> base_link."""
    from rosbags.rosbag1 import Reader

    from testbed.driving import simulate_trial
    from testbed.lidar import LASER_OFFSET

    trial = simulate_trial(load_world("scenario1"), "p1", 0, max_time=2.0)
    store = typestore()
    for scan, frames in ((True, [("odom", "base_link"), ("base_link", "base_laser")]), (False, [("odom", "base_link")])):
        path = write_trial_bag(trial, tmp_path / f"scan{scan}.bag", scan=scan)
        with Reader(path) as reader:
            messages = [store.deserialize_ros1(raw, c.msgtype) for c, _, raw in reader.messages()
                        if c.topic == "/tf"]
        assert len(messages) == len(trial.t)
        assert all([(t.header.frame_id, t.child_frame_id) for t in m.transforms] == frames for m in messages)
        if scan:
            mount = messages[-1].transforms[1]
            assert [mount.transform.translation.x, mount.transform.translation.y,
                    mount.transform.translation.z] == list(LASER_OFFSET)
            assert mount.header.stamp == messages[-1].transforms[0].header.stamp


def test_record_quiet_hides_the_bar_not_the_bags_it_wrote(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", "scenario1", "--no-scan", "--out",
                           str(tmp_path), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == ""
    assert proc.stdout == f"{tmp_path / 'scenario1-p1-s0-000.bag'}  21.4 s  goals b->a  (reached)\n"


def test_a_bags_folder_holding_one_recording_twice_is_refused(tmp_path):
    """A link or a copy of a bag in a --bags folder counted as one more trial (n 3, SD 0.00); so
    did a copy in other bytes (filtered, compressed), which the file's digest did not catch."""
    bags = tmp_path / "bags"
    bags.mkdir()
    write_trial_bag(make_trial(), bags / "a.bag")
    for second, make in (("b-link.bag", lambda p: p.symlink_to("a.bag")),
                         ("b-copy.bag", lambda p: p.write_bytes((bags / "a.bag").read_bytes()))):
        make(bags / second)
        done = subprocess.run([sys.executable, "-m", "testbed", "run", "-e", "uniform", "--bags", str(bags), "--quiet"],
                              capture_output=True, text=True, timeout=120)
        assert (done.returncode, done.stderr) == (2, f"testbed: error: {bags / second}: the same recording as a.bag "
                                                     "(its odometry ends in the same messages; each bag is one trial)\n")
        (bags / second).unlink()
    # the same recording in other bytes: its scans left out, as rosbag filter or compress would
    write_trial_bag(make_trial(), bags / "b-filtered.bag", scan=False)
    done = subprocess.run([sys.executable, "-m", "testbed", "run", "-e", "uniform", "--bags", str(bags), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (2, f"testbed: error: {bags / 'b-filtered.bag'}: the same recording as "
                                                 "a.bag (its odometry ends in the same messages; each bag is one trial)\n")
    (bags / "b-filtered.bag").unlink()
    write_trial_bag(make_trial(seed=1), bags / "c.bag")  # another recording: kept
    (bags / "._c.bag").write_bytes(b"\0\5\x16\7" + bytes(60))  # macOS's AppleDouble file for it: not a bag
    done = subprocess.run([sys.executable, "-m", "testbed", "run", "-e", "uniform", "--bags", str(bags), "--json",
                           "--quiet"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["trials"] == 2


def _re_recorded(source, out, lag_ns: int, skip_ns: int = 0, early_end_ns: int = 0):
    """A copy of the bag `source` as `rosbag play --clock` into `rosbag record` under
    /use_sim_time makes one: every record time `lag_ns` later (those of the last 0.5 s
    `early_end_ns` earlier instead: played fast, a copy records up to a clock step early), and
    the messages of the first `skip_ns` missed (the recorder started late)."""
    from rosbags.rosbag1 import Reader, Writer

    with Reader(source) as reader, Writer(out) as writer:
        start, end = reader.start_time, reader.end_time
        conns = {}
        for c, t, raw in reader.messages():
            if t - start < skip_ns and c.topic != "/testbed/trial":  # latched: a late recorder gets it too
                continue
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                                                       latching=c.ext.latching)
            writer.write(conns[c.topic], t - early_end_ns if early_end_ns and end - t < 500_000_000 else t + lag_ns,
                         raw)
    return out


def test_a_copy_re_recorded_on_the_bags_clock_is_whole_and_the_same_recording(tmp_path):
    """Such a copy, its record times a few ticks late (or early), was refused as cut short (its
    commands, then its topics' record times, were held to the original's); one that missed its
    first ticks was scored and replayed as the whole trial, and counted as a second trial in a
    --bags folder (the odometry digest needed every message)."""
    bags = tmp_path / "bags"
    bags.mkdir()
    original = write_trial_bag(make_trial(), bags / "a.bag")
    for lag_ms, early_ms in ((20, 0), (40, 0), (400, 0), (20, 113)):  # played at -r 20: up to a clock step early
        copy = _re_recorded(original, tmp_path / f"copy{lag_ms}-{early_ms}.bag", lag_ms * 1_000_000,
                            early_end_ns=early_ms * 1_000_000)
        check_recorded_bag(copy, load_world("scenario1"))
        assert read_any_bag(copy, world="scenario1").meta.get("notes", []) == []  # read as a testbed bag
    late = _re_recorded(original, bags / "b-late.bag", 40_000_000, skip_ns=60_000_000)
    # not the whole trial: scored as a bag recorded elsewhere, and not re-driven
    assert read_any_bag(late, world="scenario1").meta["notes"] == [
        "/odom: starts 0.06 s after the trial's tick 0 (a copy that missed its beginning, or filtered by time?): read "
        "as a bag recorded elsewhere"]
    with pytest.raises(InputError, match=r"/odom: starts 0\.06 s after the trial's tick 0 .*: it is not the whole "
                                         r"trial, so it cannot be re-driven"):
        read_trial_bag(late)
    done = subprocess.run([sys.executable, "-m", "testbed", "run", "-e", "uniform", "--bags", str(bags), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (2, f"testbed: error: {bags / 'b-late.bag'}: the same recording as "
                                                 "a.bag (its odometry ends in the same messages; each bag is one trial)\n")


def test_bags_scored_in_an_edited_copy_of_their_world_say_so(tmp_path):
    """`run --bags --world` checked only the goals: bags scored in a copy of their world with an
    obstacle moved gave other figures with no word of it (replay refuses such a copy)."""
    bags = tmp_path / "bags"
    bags.mkdir()
    write_trial_bag(make_trial(), bags / "a.bag", scan=False)
    write_trial_bag(make_trial(seed=1), bags / "b.bag", scan=False)
    edited = tmp_path / "scenario1.yaml"
    text = (Path(load_world("scenario1").source)).read_text()
    edited.write_text(text.replace("center: [35.5, 6.5], radius: 0.5", "center: [35.5, 7.5], radius: 0.5"))
    assert load_world(edited).digest != load_world("scenario1").digest
    for world, warned in (("scenario1", False), (str(edited), True)):
        done = subprocess.run([sys.executable, "-m", "testbed", "run", "-e", "uniform", "--bags", str(bags), "--world",
                               world, "--quiet"], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        line = (f"testbed: 2 of 2 bags (a.bag, b.bag) were recorded in another version of world 'scenario1' than "
                f"{edited} (digest {load_world(edited).digest}): scored in its maps, so paths through walls or "
                "obstacles it moved give other path features\n")
        assert (line in done.stderr) == warned, done.stderr


def _cut(trial: Trial, ticks: int, commands: bool = False) -> Trial:
    """`trial` with its odometry (and with `commands`, its commands) cut after `ticks` ticks."""
    states = {name: getattr(trial, name)[:ticks] for name in ("t", "pose", "velocity", "true_goal", "orientation", "twist")}
    if commands:
        keep = trial.cmd_t < trial.t[ticks]
        states.update(cmd_t=trial.cmd_t[keep], cmd=trial.cmd[keep])
    return dataclasses.replace(trial, **states)


@pytest.mark.parametrize("end", [None, "reached", "max_time"])
def test_a_bag_cut_short_is_refused_not_scored_as_the_whole_trial(tmp_path, end):
    """A bag cut short and repaired with rosbag reindex (as the error for a damaged index
    suggests) replayed "bit-identically" and was scored as a complete trial: its odometry
    stopped before its commands (None), or before where its metadata says the drive ended."""
    trial = make_trial()
    if end is None:
        problem = "ends at 3.98 s, but /cmd_vel runs to 5.96 s"
    elif end == "reached":
        trial.pose[-1, :2] = trial.goals["a"]  # whole, the drive ends at its last goal
        trial = dataclasses.replace(trial, meta=dict(trial.meta, end="reached", task={"reach_radius": 0.7}))
        gap = float(np.hypot(*(trial.pose[199, :2] - trial.goals["a"])))
        problem = f"ends at 3.98 s {gap:.2f} m from goal a, which the trial reached (end: reached in /testbed/trial)"
    else:
        trial = dataclasses.replace(trial, meta=dict(trial.meta, end="max_time", max_time=5.98))
        problem = "ends at 3.98 s, before the trial's max_time (5.98 s, end: max_time in /testbed/trial)"
    whole = write_trial_bag(trial, tmp_path / "whole.bag")
    read_trial_bag(whole)  # whole, it reads
    check_recorded_bag(whole, load_world("scenario1"))
    cut = write_trial_bag(_cut(trial, 200, commands=end is not None), tmp_path / "cut.bag")
    message = f"{cut}: /odom: {problem}: the bag was cut short (and repaired by rosbag reindex?), so it is not the whole trial"
    for read in (read_trial_bag, lambda p: check_recorded_bag(p, load_world("scenario1"))):
        with pytest.raises(InputError) as err:
            read(cut)
        assert str(err.value) == message
    for args in (["replay", "--check", str(cut)], ["run", "--bag", str(cut), "-e", "uniform", "--quiet"]):
        done = subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True, timeout=120)
        assert (done.returncode, done.stderr) == (2, f"testbed: error: {message}\n"), args


def test_replay_of_an_empty_path_says_so():
    """`replay ""` read the current folder: ".: is a folder, not a bag file"."""
    done = subprocess.run([sys.executable, "-m", "testbed", "replay", ""], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.startswith("testbed: error: Invalid value for 'BAG': expected a path, got ''"), done.stderr
