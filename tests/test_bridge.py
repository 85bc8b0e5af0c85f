"""`testbed bridge` against a real ROS 1 master (rosmaster --core on a free port), never a mock."""

from __future__ import annotations

import math
import os
import re
import statistics
import subprocess
import sys
import signal
import threading
import time

import pytest
from ros_fixtures import Bridge, free_port, ros_env, ros_master, ros_node, running_master, wait_until  # noqa: F401

from bridges.goals_file import parse_goals_document
from bridges.ros_names import intent_namespaces, ros_name
from testbed.errors import InputError
from testbed_cli import run_testbed

WORLD = "scenario1"
GOALS = ["a", "b", "c"]  # scenario1's goals, in order
STARTUP_S = 60.0


class Recorder:
    """Every message on one topic, as received by the test node."""

    def __init__(self, rospy, topic: str, msg_type):
        self.messages: list = []
        self.received: list[float] = []  # time.monotonic() at each message
        self.lock = threading.Lock()
        self.sub = rospy.Subscriber(topic, msg_type, self._keep, queue_size=100)

    def _keep(self, msg) -> None:
        with self.lock:
            self.messages.append(msg)
            self.received.append(time.monotonic())

    def since(self, n: int) -> list:
        with self.lock:
            return self.messages[n:]

    def count(self) -> int:
        with self.lock:
            return len(self.messages)

    def last(self):
        with self.lock:
            return self.messages[-1] if self.messages else None


def connected(*endpoints) -> bool:
    """True once every rospy publisher/subscriber has a connection to the bridge."""
    return all(e.get_num_connections() > 0 for e in endpoints)




# --- without ROS, and without a master -------------------------------------------------------


def test_names_map_to_valid_ros_topics():
    assert ros_name("min-angle") == "min_angle"
    assert ros_name("2x.y") == "e_2x_y"
    assert intent_namespaces(["boir", "min-angle"]) == {"boir": "intent/boir", "min-angle": "intent/min_angle"}
    with pytest.raises(InputError, match="same ROS topic"):
        intent_namespaces(["min-angle", "min_angle"])


@pytest.mark.parametrize("document, problem", [
    ([1, 2], "document: expected a mapping"),
    ({"goals": {"a": [0, 0]}}, "goals: expected at least 2 goals, got 1"),
    ({"goals": {"a": [0, 0], "b": [1]}}, "goals.b: expected [x, y]"),
    ({"goals": {"a": [0, 0], "b": [1, float("nan")]}}, "goals.b: expected [x, y]"),
    ({"goals": {"a": [0, 0], "b,c": [1, 1]}}, 'goals."b,c": goal names must be'),
    ({"goals": {"a": [10**400, 0], "b": [0, 0]}}, "goals.a: expected [x, y] numbers"),  # was an OverflowError
    ({"goals": {"a": [0, 0], "b": [1, 1]}, "frame": "map"}, "frame: unknown field"),
    ({"goals": {"a": [0, 0], "b": [1, 1e300]}}, "goals.b: [1.0, 1e+300] is beyond ±1e+09 m, no robot's goal"),
])
def test_goals_file_errors_name_the_field(document, problem):
    with pytest.raises(InputError) as info:
        parse_goals_document(document, "g.yaml")
    assert str(info.value).startswith(f"g.yaml: {problem}")


def test_without_rospy_the_bridge_says_how_to_install_ros_in_one_line(tmp_path):
    """As on a machine without ROS: rospy does not import (a stand-in module that fails)."""
    (tmp_path / "rospy.py").write_text("raise ImportError(\"No module named 'rospy'\")\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-m", "testbed", "bridge", "--world", "scenario1"], capture_output=True,
                          text=True, env=env, timeout=60)
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert done.stderr.startswith("testbed: error: the bridge needs ROS 1 (rospy): cannot import rospy (No module named")
    assert "sudo apt-get install ros-core python3-rospy" in done.stderr and "/usr/bin/python3 -m venv" in done.stderr


def test_bad_goals_file_is_one_line_exit_2(tmp_path):
    path = tmp_path / "goals.yaml"
    path.write_text("goals:\n  a: [0, 0]\n  b: [1, oops]\n")
    done = run_testbed("bridge", "--no-sim", "--goals", str(path))
    assert done.returncode == 2
    assert done.stderr.strip() == f'testbed: error: {path}: goals.b: expected [x, y] numbers, got [1, "oops"]'
    path.write_text("goals: " + "[" * 5000 + "]" * 5000 + "\n")  # was a RecursionError
    done = run_testbed("bridge", "--no-sim", "--goals", str(path))
    assert done.returncode == 2
    assert done.stderr.strip() == f"testbed: error: {path}: document: invalid YAML (nested too deeply)"


def test_remappings_and_frames_rospy_or_tf2_would_refuse():
    """The checks behind the CLI's one-line errors (two cases above go through the CLI)."""
    from bridges.ros_names import check_frame, check_remapping

    for arg in ("cmd_vel:=/teleop/cmd_vel", "odom:=~odom", "__ns:=robot2", "__ns:=/robot2/", "__ns:=/",
                "__name:=testbed_bridge2", "__master:=http://127.0.0.1:11311", "__ip:=127.0.0.1"):
        check_remapping(arg)
    for arg, message in ((":=x", ":=x: '' is not a ROS topic name"), ("odom:=", "odom:=: '' is not a ROS topic name"),
                         ("1bad:=x", "1bad:=x: '1bad' is not a ROS topic name"),
                         ("__ns:=1bad", "__ns:=1bad: '1bad' is not a ROS topic name"),
                         ("__ns:=~private", "__ns:=~private: '~private' is not a ROS namespace"),
                         ("__name:=a/b", "__name:=a/b: 'a/b' is not a ROS node name"),
                         ("__name:=", "__name:=: '' is not a ROS node name")):
        with pytest.raises(InputError, match="^" + re.escape(message)):
            check_remapping(arg)
    for frame in ("odom", "map", "robot1/odom", "base_link-2"):
        assert check_frame("--goals-frame", frame) == frame
    for frame in ("", "/map", "my frame", "a//b"):
        with pytest.raises(InputError, match=re.escape(f"--goals-frame: {frame!r} is not a tf frame id")):
            check_frame("--goals-frame", frame)


@pytest.mark.parametrize("args, message", [
    (["--no-sim", "--world", WORLD, "--seed", "3"], "--seed: only without --no-sim"),
    (["--world", WORLD, "--pose-topic", "/amcl_pose"], "--pose-topic: only with --no-sim"),
    (["--world", WORLD, "--goals", "lab.yaml"], "--goals: only with --no-sim (the simulation's goals are its world's)"),
    (["--world", WORLD, "--goals-frame", "map"],
     "--goals-frame: only with --no-sim (the simulation's goals are in its odom frame)"),
    (["--no-sim"], "--no-sim: give either --world or --goals FILE.yaml"),
    (["--world", WORLD, "--estimator", "nope"], "--estimator: unknown estimator 'nope' (known estimators: boir"),
    (["--world", WORLD, "--estimator", "min-angle", "--estimator", "min_angle"], "map to the same ROS topic"),
    (["--world", WORLD, "cmd_vel"], "cmd_vel: unexpected argument (ROS remappings look like NAME:=VALUE)"),
    (["--world", WORLD, "_rate:=5"], "_rate:=5: the bridge reads no private parameters; use its options"),
    (["--world", WORLD, "cmd_vel:=bad name"], "cmd_vel:=bad name: 'bad name' is not a ROS topic name"),
    (["--no-sim", "--world", WORLD, "--goals-frame", "/map"], "--goals-frame: '/map' is not a tf frame id"),
    (["--world", WORLD, "--rate", "100"], "--rate: expected a rate from 0.01 to 50 Hz, got 100"),
    (["--world", WORLD, "--rate", "0"], "--rate: expected a rate from 0.01 to 50 Hz, got 0"),
    (["--no-sim", "--world", WORLD, "--rate", "1e-300"], "--rate: expected a rate from 0.01 to 1000 Hz, got 1e-300"),
    (["--no-sim", "--world", WORLD, "--rate", "nan"], "--rate: expected a rate from 0.01 to 1000 Hz, got nan"),
    (["--no-sim", "--world", WORLD, "--odom-topic", "a b"], "--odom-topic: 'a b' is not a ROS topic name"),
    (["--no-sim", "--world", WORLD, "--odom-topic", ""], "--odom-topic: '' is not a ROS topic name"),
    (["--no-sim", "--world", WORLD, "--pose-topic", "1abc"], "--pose-topic: '1abc' is not a ROS topic name"),
    (["--no-sim", "--world", WORLD, "--pose-topic", "/a//b"], "--pose-topic: '/a//b' is not a ROS topic name"),
    (["--no-sim", "--world", WORLD, "--odom-topic", "/"], "--odom-topic: '/' is not a ROS topic name"),
    (["--world", WORLD, "--speed", "1e-12"], "--speed: expected 0.01 to 1000 times real time, got 1e-12"),
    (["--world", WORLD, "--param", "boir.switch_prob=2"],
     "estimator 'boir': parameter switch_prob: expected a number in [0, 1], got 2.0"),
    (["--no-sim", "--world", WORLD, "-e", "nearest", "--param", "boir.c=1"], "estimator 'boir' is not run here"),
    (["--world", WORLD, "-e", "mloii", "--model", "absent.npz"], "absent.npz: no such model file"),  # as run says it
])
def test_bad_options_are_one_line_exit_2(args, message):
    done = run_testbed("bridge", *args)
    assert done.returncode == 2
    assert done.stderr.startswith("testbed: error: ") and message in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_without_rospy_bridge_says_how_to_install_and_every_other_command_works(tmp_path):
    shim = tmp_path / "shim"
    for module in ("rospy", "rosgraph"):
        (shim / module).mkdir(parents=True)
        (shim / module / "__init__.py").write_text(f"raise ImportError('no module named {module} (test shim)')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), os.environ.get("PYTHONPATH", "")])}
    done = run_testbed("bridge", "--world", WORLD, env=env)
    assert done.returncode == 2, done.stderr
    assert "cannot import rospy" in done.stderr
    assert "apt-get install ros-core python3-rospy python3-std-msgs" in done.stderr
    assert "--system-site-packages" in done.stderr
    assert "Traceback" not in done.stderr
    assert run_testbed("--help", env=env).returncode == 0
    listed = run_testbed("worlds", env=env)
    assert listed.returncode == 0 and WORLD in listed.stdout
    assert "rospy" not in run_testbed("bridge", "--help", env=env).stderr


def test_unreachable_master_is_a_clear_error_after_the_timeout(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}/"
    started = time.monotonic()
    done = run_testbed("bridge", "--no-sim", "--world", WORLD, "--master-timeout", "1", env=ros_env(uri, tmp_path))
    elapsed = time.monotonic() - started
    assert done.returncode == 2
    assert f"ROS master {uri} unreachable after 1 s" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert elapsed < 30


@pytest.mark.parametrize("env, args, message", [
    ({"ROS_MASTER_URI": "http://[::1"}, [], "ROS master URI (ROS_MASTER_URI or __master:=): expected http://HOST:PORT, "
                                            "got 'http://[::1'"),
    ({"ROS_MASTER_URI": "http://localhost:1x"}, [], "got 'http://localhost:1x'"),
    ({"ROS_MASTER_URI": "http://local host:11311"}, [], "got 'http://local host:11311'"),
    ({"ROS_MASTER_URI": "http://[zz]:11311"}, [], "got 'http://[zz]:11311'"),
    ({}, ["__master:=http://localhost:1x"], "got 'http://localhost:1x'"),
    ({"ROS_NAMESPACE": "bad ns"}, [], "ROS_NAMESPACE: 'bad ns' is not a ROS topic name"),
    ({}, ["a:=b:=c"], "a:=b:=c: 'b:=c' is not a ROS topic name"),
])
def test_a_malformed_master_uri_namespace_or_remapping_is_one_line(tmp_path, env, args, message):
    """They made the URL parsers raise (a traceback), let the node run with nothing registered,
    or had rospy print a line of its own at import before testbed's."""
    done = run_testbed("bridge", "--world", WORLD, "--master-timeout", "1", *args,
                   env={**ros_env(f"http://127.0.0.1:{free_port()}/", tmp_path), **env})
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("testbed: error: ") and message in done.stderr
    assert len(done.stderr.splitlines()) == 1, done.stderr


@pytest.mark.parametrize("mode", [[], ["--no-sim"]])
def test_an_unreachable_master_is_found_before_a_model_trains(tmp_path, mode):
    """Training first (minutes, for a real model) and then finding no master wasted the wait."""
    uri = f"http://127.0.0.1:{free_port()}/"
    done = run_testbed("bridge", *mode, "--world", WORLD, "-e", "mloii", "--param", "mloii.trials=6", "--master-timeout",
                   "1", env={**ros_env(uri, tmp_path), "XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert done.returncode == 2 and done.stderr.startswith(f"testbed: error: ROS master {uri} unreachable after 1 s")
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "cache" / "testbed" / "models").exists()


# --- --no-sim: odometry (or a pose) in, intent out --------------------------------------------


def odometry(rospy, t: float, x: float, y: float, yaw: float, v: float):
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.stamp = rospy.Time.from_sec(t)
    msg.header.frame_id = "odom"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    msg.twist.twist.linear.x = v
    return msg


def test_messages_with_values_no_robot_has_are_ignored():
    """A live message beyond ±1e9 (garbage; the features would overflow) is ignored as NaN is."""
    import rospy
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped

    from bridges.ros_messages import BadMessage, indication, odometry_state, pose_state

    assert odometry_state(odometry(rospy, 1.0, 3.0, 4.0, 0.5, 0.8))[0] == (3.0, 4.0, pytest.approx(0.5))
    beyond = "(expected a finite number within ±1e9)"
    with pytest.raises(BadMessage, match=re.escape(f"pose.pose.position.x is 3e+300 {beyond}")):
        odometry_state(odometry(rospy, 1.0, 3e300, 4.0, 0.5, 0.8))
    with pytest.raises(BadMessage, match=re.escape(f"twist.twist.linear.x is -2e+09 {beyond}")):
        odometry_state(odometry(rospy, 1.0, 3.0, 4.0, 0.5, -2e9))
    pose, point = PoseWithCovarianceStamped(), PoseStamped()
    pose.pose.pose.orientation.w = 1.0
    pose.pose.pose.position.y = point.pose.position.y = 1e9
    pose.pose.covariance = [math.nan] * 36  # not read
    assert pose_state(pose) == (0.0, 1e9, 0.0) and indication(point) == (0.0, 1e9)
    pose.pose.pose.position.y = point.pose.position.y = -1.5e9
    with pytest.raises(BadMessage, match=re.escape(f"pose.pose.position.y is -1.5e+09 {beyond}")):
        pose_state(pose)
    with pytest.raises(BadMessage, match=re.escape(f"pose.position.y is -1.5e+09 {beyond}")):
        indication(point)
    pose.pose.pose.position.y, pose.pose.pose.orientation.w = 0.0, 2.0
    with pytest.raises(BadMessage, match=re.escape("pose.pose.orientation (x 0, y 0, z 0, w 2) is no unit quaternion")):
        pose_state(pose)


def test_a_publisher_of_another_type_on_an_input_topic_is_named(ros_master, ros_node):
    """rospy refuses the connection and says so only in its log file: the bridge waited for ever."""
    from nav_msgs.msg import Odometry

    pub = ros_node.Publisher("/typo/odom", Odometry, queue_size=1)
    bridge = Bridge(ros_master, "--no-sim", "--world", WORLD, "--pose-topic", "/typo/odom", "__name:=typo_bridge")
    try:
        wait_until(lambda: "testbed: /typo/odom: published as nav_msgs/Odometry, but the bridge takes "
                           "geometry_msgs/PoseWithCovarianceStamped there" in bridge.output()
                   or bridge.proc.poll() is not None, STARTUP_S + 10, "the type warning")
        assert bridge.proc.poll() is None, bridge.output()
    finally:
        assert bridge.stop() == 0, bridge.output()
        pub.unregister()
    assert bridge.output().count("published as") == 1


def test_a_master_that_stops_answering_or_restarts_is_said_once_each_time(tmp_path):
    """A suspended master (SIGSTOP: calls time out), one that answers again, one killed and one
    restarted on the same port, which no longer knows the node: a line each, no more."""
    for home in ("first", "second"):
        (tmp_path / home).mkdir()
    lost = "stopped answering"
    with running_master(tmp_path / "first") as (master, proc):
        bridge = Bridge(master, "--no-sim", "--world", WORLD)
        try:
            wait_until(lambda: master.node_registered("/testbed_bridge") or bridge.proc.poll() is not None,
                       STARTUP_S, "the bridge")
            time.sleep(2.5)  # one look at the master while it knows the node
            proc.send_signal(signal.SIGSTOP)
            wait_until(lambda: lost in bridge.output(), 30, "the silent-master warning")
            assert "stopped answering (TimeoutError" in bridge.output()
            proc.send_signal(signal.SIGCONT)
            wait_until(lambda: "answers again" in bridge.output(), 10, "the master back")
            proc.send_signal(signal.SIGINT)
            proc.wait(10)
            wait_until(lambda: bridge.output().count(lost) == 2, 20, "the lost-master warning")
            assert "stopped answering (ConnectionRefusedError" in bridge.output()
            port = int(master.uri.rstrip("/").rsplit(":", 1)[1])
            with running_master(tmp_path / "second", port=port):
                wait_until(lambda: "no longer knows this node" in bridge.output(), 10, "the restarted-master warning")
                assert bridge.proc.poll() is None, bridge.output()
                time.sleep(2.5)  # a further look says nothing new
        finally:
            code = bridge.stop()
    output = bridge.output()
    assert code == 0, output
    assert output.count(lost) == 2 and output.count("answers again") == 1, output
    assert output.count("no longer knows this node") == 1, output


def test_no_sim_reads_odometry_and_publishes_intent(ros_master, ros_node):
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray, String

    rospy = ros_node
    probs = Recorder(rospy, "/intent/boir/probabilities", Float64MultiArray)
    best = Recorder(rospy, "/intent/boir/most_probable", String)
    pub = rospy.Publisher("/robot/odom", Odometry, queue_size=100)
    bridge = Bridge(ros_master, "--no-sim", "--world", WORLD, "--odom-topic", "/robot/odom")
    try:
        wait_until(lambda: connected(pub, probs.sub, best.sub) or bridge.proc.poll() is not None, STARTUP_S,
                   "the bridge")
        assert bridge.proc.poll() is None, bridge.output()
        # Drive straight at goal c of scenario1 (33.76, 12.60) from (28.7, 5.3), 20 Hz of message time.
        x0, y0, gx, gy = 28.7, 5.3, 33.76, 12.60
        yaw = math.atan2(gy - y0, gx - x0)
        for k in range(60):
            s = 0.05 * k * 0.8
            pub.publish(odometry(rospy, 100.0 + 0.05 * k, x0 + s * math.cos(yaw), y0 + s * math.sin(yaw), yaw, 0.8))
            time.sleep(0.01)
        wait_until(lambda: probs.count() >= 10 and best.count() >= 10, 10, "intent messages")
        assert ros_master.node_registered("/testbed_bridge")
        last = probs.last()
        assert last.layout.dim[0].label == ",".join(GOALS)
        assert len(last.data) == 3 and abs(sum(last.data) - 1) < 1e-9
        assert best.last().data == "c"
        assert "path lengths from its map" in bridge.output()
        unset = odometry(rospy, 103.5, x0, y0, yaw, 0.8)  # an orientation never filled in: no yaw
        unset.pose.pose.orientation.z = unset.pose.pose.orientation.w = 0.0
        pub.publish(unset)
        wait_until(lambda: "/robot/odom: odometry ignored: pose.pose.orientation (x 0, y 0, z 0, w 0) is no unit "
                           "quaternion" in bridge.output(),
                   5, "the orientation warning")
        pub.publish(odometry(rospy, 50.0, x0, y0, yaw, 0.0))  # a bag restarting: time goes backwards
        wait_until(lambda: "/robot/odom: message time went backwards by 52.900 s (from 102.900 s to 50.000 s): the "
                           "estimators start afresh" in bridge.output(), 5, "the restart warning")
        assert "is not the goals' frame" not in bridge.output()
        pub.publish(odometry(rospy, 40.0, x0, y0, yaw, 0.0))  # again within 5 s: no second warning
        in_map = odometry(rospy, 51.0, x0, y0, yaw, 0.0)
        in_map.header.frame_id = "map"
        pub.publish(in_map)
        wait_until(lambda: "/robot/odom: header.frame_id 'map' is not the goals' frame 'odom'" in bridge.output(), 5,
                   "the frame warning")
        assert "went backwards by 10.000 s" not in bridge.output()
        from geometry_msgs.msg import PoseStamped

        goal_pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=10)
        wait_until(lambda: goal_pub.get_num_connections() > 0, 10, "the goal tool's subscriber")
        clicked = PoseStamped()
        clicked.header.frame_id = "base_link"
        clicked.pose.orientation.w = 1.0
        goal_pub.publish(clicked)
        wait_until(lambda: "/move_base_simple/goal: header.frame_id 'base_link' is not the goals' frame 'odom'"
                   in bridge.output(), 5, "the goal frame warning")
    finally:
        assert bridge.stop() == 0, bridge.output()
    assert not ros_master.node_registered("/testbed_bridge")


def test_no_sim_learned_estimator_from_a_model_file_with_a_goals_file(ros_master, ros_node, tmp_path, toy_mloii_model):
    """On a real robot there may be no world, only its goals: --model gives MLOII its forest."""
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    from testbed.world import load_world

    assert WORLD == "scenario1"  # the toy model's world
    model = toy_mloii_model
    goals = tmp_path / "goals.yaml"
    goals.write_text("goals:\n" + "".join(f"  {g}: [{x}, {y}]\n" for g, (x, y) in load_world(WORLD).goals.items()))
    refused = run_testbed("bridge", "--no-sim", "--goals", str(goals), "-e", "mloii")
    assert refused.returncode == 2 and "estimator 'mloii': needs a world (--world) or a model file (--model)" in refused.stderr
    other = tmp_path / "other.yaml"
    other.write_text("goals:\n  dock: [1.0, 1.0]\n  bench: [5.0, 1.0]\n  door: [3.0, 6.0]\n")
    wrong = Bridge(ros_master, "--no-sim", "--goals", str(other), "-e", "mloii", "--model", str(model))
    assert wrong.proc.wait(timeout=60) == 2
    lines = wrong.output().strip().splitlines()  # refused before the node starts: nothing logged on ROS
    assert len(lines) == 1 and "is for goals a, b, c, not dock, bench, door" in lines[0], lines
    rospy = ros_node
    probs = Recorder(rospy, "/intent/mloii/probabilities", Float64MultiArray)
    pub = rospy.Publisher("/odom", Odometry, queue_size=100)
    bridge = Bridge(ros_master, "--no-sim", "--goals", str(goals), "-e", "mloii", "--model", str(model))
    try:
        wait_until(lambda: connected(pub, probs.sub) or bridge.proc.poll() is not None, STARTUP_S, "the bridge")
        assert bridge.proc.poll() is None, bridge.output()
        for k in range(40):
            pub.publish(odometry(rospy, 10.0 + 0.05 * k, 28.7, 5.3 + 0.04 * k, math.pi / 2, 0.8))
            time.sleep(0.01)
        wait_until(lambda: probs.count() >= 5, 10, "mloii probabilities")
        last = probs.last()
        assert last.layout.dim[0].label == ",".join(GOALS) and abs(sum(last.data) - 1) < 1e-9
    finally:
        assert bridge.stop() == 0, bridge.output()


@pytest.mark.parametrize("mode", [["--world", WORLD], ["--no-sim", "--world", WORLD]])
def test_bad_input_an_estimators_reset_finds_is_refused_before_the_node_starts(ros_master, tmp_path, mode):
    """A model for other goals is found only once the goals are known, in reset: the node had
    started and logged its topics first."""
    from fakeplugins import MEDDLING, fake_distribution

    fake_distribution(tmp_path / "site", "meddling-plugin", {"tb_meddling": MEDDLING})
    env = dict(ros_master.env, PYTHONPATH=str(tmp_path / "site"))
    refused = Bridge(ros_master, *mode, "-e", "reset-refuses-input", env=env)
    assert refused.proc.wait(timeout=60) == 2
    assert refused.output().strip().splitlines() == [
        "testbed: error: estimator 'reset-refuses-input': model.npz: trained for other goals"]


def test_sim_bridge_hands_estimators_the_scans_a_run_does(ros_master, ros_node, tmp_path):
    """720 float32 ranges, as plugins.md says and as `run` gives them (it handed the
    simulator's float64 ones, so a live estimator saw other values than offline)."""
    from std_msgs.msg import Float64MultiArray

    from fakeplugins import MEDDLING, fake_distribution

    fake_distribution(tmp_path / "site", "meddling-plugin", {"tb_meddling": MEDDLING})
    probs = Recorder(ros_node, f"/intent/{ros_name('wants-float32-scans')}/probabilities", Float64MultiArray)
    bridge = Bridge(ros_master, "--world", WORLD, "-e", "wants-float32-scans",
                    env=dict(ros_master.env, PYTHONPATH=str(tmp_path / "site")))
    try:
        wait_until(lambda: probs.count() >= 15 or bridge.proc.poll() is not None, STARTUP_S, "probabilities")
        assert bridge.proc.poll() is None and "failed" not in bridge.output(), bridge.output()
    finally:
        assert bridge.stop() == 0, bridge.output()


def test_no_sim_estimators_take_their_parameters(ros_master, ros_node):
    """--param reaches the node's estimators: nearest with c = 0 has a flat likelihood, so its
    belief stays uniform while the default one follows the robot."""
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    rospy = ros_node
    flat = Recorder(rospy, "/intent/nearest/probabilities", Float64MultiArray)
    default = Recorder(rospy, "/intent/boir/probabilities", Float64MultiArray)
    pub = rospy.Publisher("/odom", Odometry, queue_size=100)
    bridge = Bridge(ros_master, "--no-sim", "--world", WORLD, "-e", "nearest", "-e", "boir",
                    "--param", "nearest.c=0")
    try:
        wait_until(lambda: connected(pub, flat.sub, default.sub) or bridge.proc.poll() is not None, STARTUP_S,
                   "the bridge")
        assert bridge.proc.poll() is None, bridge.output()
        for k in range(40):
            pub.publish(odometry(rospy, 10.0 + 0.05 * k, 28.7, 5.3 + 0.04 * k, math.pi / 2, 0.8))
            time.sleep(0.01)
        wait_until(lambda: flat.count() >= 5 and default.count() >= 5, 10, "intent messages")
        assert flat.last().data == pytest.approx([1 / 3] * 3, abs=1e-12)
        assert max(default.last().data) > 1 / 3 + 0.01
    finally:
        assert bridge.stop() == 0, bridge.output()


def test_no_sim_pose_topic_with_a_goals_file(ros_master, ros_node, tmp_path):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from std_msgs.msg import Float64MultiArray

    rospy = ros_node
    goals = tmp_path / "goals.yaml"
    goals.write_text("goals:\n  left: [0.0, 5.0]\n  right: [0.0, -5.0]\n")
    probs = Recorder(rospy, "/intent/min_angle/probabilities", Float64MultiArray)
    pub = rospy.Publisher("/amcl_pose", PoseWithCovarianceStamped, queue_size=100)
    bridge = Bridge(ros_master, "--no-sim", "--goals", str(goals), "--pose-topic", "/amcl_pose", "--estimator",
                    "min-angle")
    try:
        wait_until(lambda: connected(pub, probs.sub) or bridge.proc.poll() is not None, STARTUP_S, "the bridge")
        assert bridge.proc.poll() is None, bridge.output()
        # Keep publishing until the bridge has answered 20 times: a subscriber that connects
        # late drops the first poses, and a fixed burst could then fall short.
        deadline = time.monotonic() + 10
        k = 0
        while probs.count() < 20 and time.monotonic() < deadline:
            msg = PoseWithCovarianceStamped()
            msg.header.stamp = rospy.Time.from_sec(5.0 + 0.1 * k)
            msg.header.frame_id = "map"
            msg.pose.pose.position.y = -0.1 * min(k, 30)  # heading -y, towards "right", never past it
            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = -math.sqrt(0.5), math.sqrt(0.5)
            pub.publish(msg)
            k += 1
            time.sleep(0.01)
        wait_until(lambda: probs.count() >= 20, 10, "min-angle probabilities")
        last = probs.last()
        assert last.layout.dim[0].label == "left,right"
        assert last.data[1] > last.data[0] and abs(sum(last.data) - 1) < 1e-9
        assert "straight-line path lengths" in bridge.output()
    finally:
        assert bridge.stop() == 0, bridge.output()


def test_no_sim_a_message_stamped_0_takes_its_receive_time_on_the_ros_clock(ros_master, ros_node):
    """Under /use_sim_time (a bag played with --clock) an indication without a stamp was
    echoed with the wall clock's time, outside the bag's, so run --bag never applied it."""
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rosgraph_msgs.msg import Clock

    rospy = ros_node
    ros_master.call("setParam", "/use_sim_time", True)
    clock = rospy.Publisher("/clock", Clock, queue_size=10)
    echoed = Recorder(rospy, "/intent/indication", PointStamped)
    goal_pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=10)
    bridge = Bridge(ros_master, "--no-sim", "--world", WORLD)
    try:
        wait_until(lambda: connected(goal_pub, echoed.sub, clock) or bridge.proc.poll() is not None, STARTUP_S,
                   "the bridge")
        assert bridge.proc.poll() is None, bridge.output()
        for _ in range(10):  # the clock first: a goal overtaking the first /clock takes the wall clock
            clock.publish(Clock(clock=rospy.Time.from_sec(123.0)))
            time.sleep(0.05)
        deadline = time.monotonic() + 10
        while echoed.count() == 0 and time.monotonic() < deadline:
            clock.publish(Clock(clock=rospy.Time.from_sec(123.0)))
            clicked = PoseStamped()  # stamped 0, as rostopic pub leaves it
            clicked.header.frame_id = "odom"
            clicked.pose.position.x, clicked.pose.position.y = 33.76, 12.6
            clicked.pose.orientation.w = 1.0
            goal_pub.publish(clicked)
            time.sleep(0.2)
        assert echoed.count() > 0, bridge.output()
        assert echoed.last().header.stamp.to_sec() == 123.0
    finally:
        for endpoint in (clock, goal_pub, echoed.sub):  # a /clock publisher left would refuse the simulation bridges
            endpoint.unregister()
        assert bridge.stop() == 0, bridge.output()
        ros_master.call("deleteParam", "/use_sim_time")


# --- the simulation as a ROS node --------------------------------------------------------------


@pytest.fixture(scope="class")
def sim_bridge(ros_master, ros_node):
    """One simulation bridge for the tests of TestSimBridge, stopped after the last of them: the
    tests after it start simulation bridges of their own on the same master."""
    bridge = Bridge(ros_master, "--world", WORLD, "--estimator", "boir", "--estimator", "min-angle")
    from nav_msgs.msg import Odometry

    odom = Recorder(ros_node, "/odom", Odometry)
    wait_until(lambda: odom.count() > 0 or bridge.proc.poll() is not None, STARTUP_S, "the first /odom")
    assert bridge.proc.poll() is None, bridge.output()
    odom.sub.unregister()
    yield bridge
    # stopped mid-loop, after every test of the class: a clean exit too
    assert bridge.stop() == 0 and "Traceback" not in bridge.output(), bridge.output()[-3000:]


def body_speed(msg) -> float:
    return msg.twist.twist.linear.x


def stamp(msg) -> float:
    return msg.header.stamp.to_sec()


def drive(rospy, pub, v: float, omega: float, seconds: float, hz: float = 20.0) -> None:
    from geometry_msgs.msg import Twist

    msg = Twist()
    msg.linear.x, msg.angular.z = v, omega
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pub.publish(msg)
        time.sleep(1.0 / hz)


def pace(rospy, clock_type, seconds: float) -> float:
    """Simulation seconds per wall second, from /clock over `seconds` of wall time."""
    clock = Recorder(rospy, "/clock", clock_type)
    wait_until(lambda: clock.count() > 0, 10, "/clock")
    time.sleep(seconds)
    clock.sub.unregister()
    with clock.lock:
        first, last = clock.messages[0].clock.to_sec(), clock.messages[-1].clock.to_sec()
        return (last - first) / (clock.received[-1] - clock.received[0])


class TestSimBridge:
    """The simulation bridge: one bridge (sim_bridge) serves every test here."""

    def test_sim_publishes_the_topics_and_sets_use_sim_time(self, ros_master, sim_bridge):
        topics = ros_master.published_topics()
        expected = {
            "/clock": "rosgraph_msgs/Clock", "/odom": "nav_msgs/Odometry", "/scan": "sensor_msgs/LaserScan",
            "/tf": "tf2_msgs/TFMessage", "/goals": "visualization_msgs/MarkerArray",
            "/intent/boir/probabilities": "std_msgs/Float64MultiArray", "/intent/boir/most_probable": "std_msgs/String",
            "/intent/min_angle/probabilities": "std_msgs/Float64MultiArray",
            "/intent/min_angle/most_probable": "std_msgs/String", "/intent/indication": "geometry_msgs/PointStamped",
        }
        assert {k: topics.get(k) for k in expected} == expected
        assert ros_master.param("/use_sim_time") is True

    def test_sim_clock_scan_tf_and_goals(self, ros_node, sim_bridge):
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import LaserScan
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import MarkerArray

        rospy = ros_node
        assert 0.8 < pace(rospy, Clock, 2.0) < 1.2  # --speed 1: simulation time at the wall clock's pace
        later = rospy.wait_for_message("/clock", Clock, timeout=10).clock.to_sec()
        assert round(later / 0.02, 6) == round(later / 0.02)  # a whole number of control ticks
        scan = rospy.wait_for_message("/scan", LaserScan, timeout=10)
        assert len(scan.ranges) == 720 and scan.header.frame_id == "base_laser"
        assert all(r > 0 for r in scan.ranges)
        assert math.isclose(scan.angle_min + 719 * scan.angle_increment, scan.angle_max, abs_tol=1e-6)
        tf = rospy.wait_for_message("/tf", TFMessage, timeout=10)
        assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [("odom", "base_link"),
                                                                                 ("base_link", "base_laser")]
        markers = rospy.wait_for_message("/goals", MarkerArray, timeout=10)  # latched
        assert [mk.text for mk in markers.markers if mk.text] == GOALS

    def test_sim_cmd_vel_moves_odom_as_commanded_until_the_timeout(self, ros_node, sim_bridge):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry

        rospy = ros_node
        odom = Recorder(rospy, "/odom", Odometry)
        pub = rospy.Publisher("/cmd_vel", Twist, queue_size=10)
        wait_until(lambda: pub.get_num_connections() > 0 and odom.count() > 0, 10, "the bridge's /cmd_vel subscription")
        start = odom.last()
        drive(rospy, pub, 0.5, 0.0, 2.0)
        moving = odom.last()
        x0, y0 = start.pose.pose.position.x, start.pose.pose.position.y
        yaw = 2 * math.atan2(start.pose.pose.orientation.z, start.pose.pose.orientation.w)
        dx, dy = moving.pose.pose.position.x - x0, moving.pose.pose.position.y - y0
        ahead = dx * math.cos(yaw) + dy * math.sin(yaw)
        assert 0.5 < ahead < 1.1 and abs(-dx * math.sin(yaw) + dy * math.cos(yaw)) < 0.15
        assert body_speed(moving) == pytest.approx(0.5, abs=0.1)
        stamps = [stamp(m) for m in odom.since(0)]
        gaps = [round((b - a) / 0.02, 6) for a, b in zip(stamps, stamps[1:])]
        assert all(g == int(g) >= 1 for g in gaps) and statistics.median(gaps) == 1  # stamped per tick, 50 Hz
        drive(rospy, pub, 0.0, 0.6, 1.5)
        turned = odom.last()
        yaw1 = 2 * math.atan2(turned.pose.pose.orientation.z, turned.pose.pose.orientation.w)
        assert 0.4 < (yaw1 - yaw) % (2 * math.pi) < 1.2
        n = odom.count()
        time.sleep(1.0)  # no command: the 0.25 s timeout stops the robot
        assert abs(body_speed(odom.last())) < 0.05 and abs(odom.last().twist.twist.angular.z) < 0.05
        assert len(odom.since(n)) > 30
        odom.sub.unregister()
        pub.unregister()

    def test_sim_nan_twist_is_ignored_and_the_last_command_holds_until_the_timeout(self, ros_node, sim_bridge):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry

        rospy = ros_node
        odom = Recorder(rospy, "/odom", Odometry)
        pub = rospy.Publisher("/cmd_vel", Twist, queue_size=10)
        wait_until(lambda: pub.get_num_connections() > 0 and odom.count() > 0, 10, "the bridge's /cmd_vel subscription")
        drive(rospy, pub, 0.5, 0.0, 1.5)
        switched = stamp(odom.last())
        drive(rospy, pub, float("nan"), 0.0, 0.5)
        drive(rospy, pub, 0.0, float("inf"), 0.5)
        after = [m for m in odom.since(0) if stamp(m) > switched]
        early = [body_speed(m) for m in after if stamp(m) <= switched + 0.1]
        late = [m for m in after if stamp(m) >= switched + 0.8]
        assert early and min(early) > 0.3  # the last valid command still holds
        assert late and all(abs(body_speed(m)) < 0.05 and math.isfinite(m.pose.pose.position.x) for m in late)
        wait_until(lambda: "/cmd_vel: command with NaN or inf ignored" in sim_bridge.output(), 5, "the warning")
        odom.sub.unregister()
        pub.unregister()

    def test_sim_intent_topics_and_the_goal_tool_indication(self, ros_master, ros_node, sim_bridge):
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import Float64MultiArray, String

        rospy = ros_node
        for name in ("boir", "min_angle"):
            msg = rospy.wait_for_message(f"/intent/{name}/probabilities", Float64MultiArray, timeout=10)
            assert msg.layout.dim[0].label == ",".join(GOALS) and msg.layout.dim[0].size == 3
            assert len(msg.data) == 3 and abs(sum(msg.data) - 1) < 1e-9 and min(msg.data) >= 0
            assert rospy.wait_for_message(f"/intent/{name}/most_probable", String, timeout=10).data in GOALS
        from geometry_msgs.msg import PointStamped

        probs = Recorder(rospy, "/intent/boir/probabilities", Float64MultiArray)
        echoed = Recorder(rospy, "/intent/indication", PointStamped)
        pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=1)
        wait_until(lambda: pub.get_num_connections() > 0 and ros_master.sends("/testbed_bridge", "/intent/indication"),
                   10, "the goal-tool and /intent/indication connections")
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x, goal.pose.position.y = 33.76, 12.60  # goal c
        goal.pose.orientation.w = 1.0
        n = probs.count()
        pub.publish(goal)
        wait_until(lambda: any(m.data[2] >= 0.9 for m in probs.since(n)), 5, "AIRM to favour goal c")
        wait_until(lambda: echoed.count() == 1, 5, "the indication on /intent/indication")
        point = echoed.last()
        assert (point.point.x, point.point.y, point.header.frame_id) == (33.76, 12.60, "odom")
        assert round(point.header.stamp.to_sec() / 0.02, 6) == round(point.header.stamp.to_sec() / 0.02)
        goal.pose.position.x = float("nan")
        pub.publish(goal)
        wait_until(lambda: "/move_base_simple/goal: goal ignored: pose.position.x is nan (expected a finite number "
                           "within ±1e9)" in sim_bridge.output(), 5, "the ignored-goal warning")
        assert echoed.count() == 1
        probs.sub.unregister()
        echoed.sub.unregister()
        pub.unregister()

    def test_a_second_simulation_on_the_master_is_refused_and_leaves_the_first_as_it_was(self, ros_master, sim_bridge,
                                                                                          tmp_path):
        """Refused before its model trains, too."""
        second = Bridge(ros_master, "--world", WORLD, "-e", "mloii", "--param", "mloii.trials=6",
                        "__name:=testbed_bridge2", env={**ros_master.env, "XDG_CACHE_HOME": str(tmp_path)})
        assert second.proc.wait(60) == 2
        assert second.output().strip().splitlines() == [
            "testbed: error: /clock is already published on this master by /testbed_bridge (another simulation "
            "bridge, or rosbag play --clock): run this bridge on a master of its own"]
        assert not (tmp_path / "testbed" / "models").exists()
        assert sim_bridge.proc.poll() is None and ros_master.param("/use_sim_time") is True


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP], ids=["SIGINT", "SIGHUP"])
def test_sim_sigint_shuts_down_cleanly(tmp_path, sig):
    """On a master of its own, so that the module's shared bridge runs whatever the test order.
    A closed terminal (SIGHUP) stops it as Ctrl-C does."""
    with running_master(tmp_path) as (master, _):
        bridge = Bridge(master, "--world", WORLD, "--estimator", "boir")
        wait_until(lambda: "/intent/boir/probabilities" in master.published_topics() or bridge.proc.poll() is not None,
                   STARTUP_S, "the bridge's intent topics")
        time.sleep(1.0)  # into its loop, stepping and publishing
        assert bridge.proc.poll() is None, bridge.output()[-3000:]
        assert master.param("/use_sim_time") is True
        assert bridge.stop(sig=sig) == 0, bridge.output()[-3000:]
        assert not master.node_registered("/testbed_bridge")
        assert master.param("/use_sim_time") is None  # restored: it was not set before
        assert "Traceback" not in bridge.output()


def test_a_terminal_that_really_closes_stops_the_bridge_cleanly(tmp_path):
    """rospy's log lines to a hung-up terminal raise EIO: the bridge exited 1 with a traceback."""
    import pty

    with running_master(tmp_path) as (master, _):
        pid, fd = pty.fork()
        if pid == 0:  # the child, in a session of its own whose terminal is the pty
            os.execve(sys.executable, [sys.executable, "-m", "testbed", "bridge", "--world", WORLD, "--estimator",
                                       "boir"], master.env)
        os.set_blocking(fd, False)
        try:
            wait_until(lambda: "/intent/boir/probabilities" in master.published_topics(), STARTUP_S,
                       "the bridge's intent topics")
            time.sleep(1.0)  # into its loop, logging to the terminal
        finally:
            os.close(fd)  # the terminal closes: the kernel hangs up its session
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
        assert not master.node_registered("/testbed_bridge")
        assert master.param("/use_sim_time") is None  # restored: it was not set before


def test_speed_scales_real_time_and_ros_remappings_apply(ros_master, ros_node):
    from rosgraph_msgs.msg import Clock

    from std_msgs.msg import String

    bridge = Bridge(ros_master, "--world", WORLD, "--speed", "4", "--rate", "40",
                    "cmd_vel:=/husky_velocity_controller/cmd_vel", "__ns:=robot1")
    try:
        wait_until(lambda: ros_master.published_topics().get("/clock") or bridge.proc.poll() is not None, STARTUP_S,
                   "the bridge's /clock")
        assert bridge.proc.poll() is None, bridge.output()
        intents = Recorder(ros_node, "/robot1/intent/boir/most_probable", String)
        speed = pace(ros_node, Clock, 2.0)
        intents.sub.unregister()
        assert 3.0 < speed < 4.4
        with intents.lock:  # 40 updates per second of simulation time; they were rounded to 50 (one per tick)
            per_second = (len(intents.received) - 1) / ((intents.received[-1] - intents.received[0]) * speed)
        assert 37 < per_second < 43, per_second
        subscribed = ros_master.subscriptions("/robot1/testbed_bridge")
        assert "/husky_velocity_controller/cmd_vel" in subscribed and "/robot1/cmd_vel" not in subscribed
        assert "/robot1/intent/boir/probabilities" in ros_master.published_topics()
        assert "estimator boir -> /robot1/intent/boir/{probabilities,most_probable}" in bridge.output()
    finally:
        assert bridge.stop() == 0, bridge.output()


def test_stock_rosbag_play_plays_a_recorded_bag_from_its_first_instant(ros_master, tmp_path):
    """rosbag play refuses messages stamped 0 ("contains invalid time"); /testbed/trial is
    written at the first instant only, so a bag starting at 0 never played it."""
    from testbed_cli import run_testbed

    recorded = run_testbed("record", "--world", WORLD, "--operator", "p1", "--out", str(tmp_path), "--no-scan",
                           "--quiet")
    assert recorded.returncode == 0, recorded.stderr
    bag = next(tmp_path.glob("*.bag"))
    played = subprocess.run(["rosbag", "play", "-q", "-r", "100", "--topics", "/testbed/trial", "/odom", "--",
                             str(bag)], env=ros_master.env, capture_output=True, text=True, timeout=120)
    assert played.returncode == 0, played.stderr
    assert "invalid time" not in played.stdout + played.stderr and "No messages to play" not in played.stdout


def test_a_publish_racing_the_shutdown_is_dropped_not_a_traceback(ros_master):
    """Ctrl-C closes the topics while a subscriber's callback may still be publishing intents."""
    script = (
        "import rospy\n"
        "from std_msgs.msg import String\n"
        "from bridges.ros import publish\n"
        "rospy.init_node('racer', disable_signals=True)\n"
        "pub = rospy.Publisher('/racer', String, queue_size=1)\n"
        "print(publish(pub, String('before')))\n"
        "pub.impl.close()  # as the shutdown closes it\n"
        "try:\n"
        "    publish(pub, String('closed, the node still up'))\n"
        "except rospy.ROSException as exc:\n"
        "    print('raised')\n"
        "pub = rospy.Publisher('/racer2', String, queue_size=1)\n"
        "# run after rospy's own pre-shutdown hook has closed the topics, before is_shutdown() is true\n"
        "rospy.core.add_preshutdown_hook(lambda reason: print(publish(pub, String('closing'))))\n"
        "rospy.signal_shutdown('test')\n"
    )
    done = subprocess.run([sys.executable, "-c", script], env=ros_master.env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "raised", "False"] and "Traceback" not in done.stderr


def test_the_live_rate_keeps_to_its_grid_when_stamps_jitter():
    """300 odometry stamps at 50 Hz (6 s) give 60 updates at 10 Hz, exact or jittering by 1 ms
    (an update skipped a period whenever the due message came stamped 1 ns early)."""
    import random

    from bridges.ros import RateGate

    rng = random.Random(3)
    for jitter in (0, 1_000_000):
        gate = RateGate(100_000_000)
        stamps = [k * 20_000_000 + rng.randint(-jitter, jitter) for k in range(300)]
        assert sum(bool(gate.admit(ns)) for ns in stamps) == 60
    gate = RateGate(100_000_000)
    ms = 1_000_000
    # 20 ms back is a message out of order (skipped); more than a period back restarts; after a
    # gap the grid starts again
    assert [gate.admit(t * ms) for t in (1000, 1050, 1100, 1080, 1100, 1200, 990, 3000)] == [
        True, False, True, False, False, True, "restart", True]



def test_the_simulations_rate_is_on_its_grid_from_sim_time_0():
    """The simulation bridge's gate over its 50 Hz ticks: at a rate that divides 50 Hz the ticks
    it updated on before (every fifth at 10 Hz, from tick 5; every fiftieth at 1 Hz, not a tenth
    of a period early); at others as many updates a second as asked (40 Hz was rounded to one
    update a tick, 50 Hz)."""
    from bridges.ros_sim import update_gate

    ticks = [k * 20_000_000 for k in range(1, 501)]  # 10 s
    for rate in (50, 25, 10, 5, 2, 1, 0.5):
        gate, every = update_gate(rate), round(50 / rate)
        assert [k for k, ns in enumerate(ticks, 1) if gate.admit(ns)] == list(range(every, 501, every)), rate
    for rate in (40, 30, 7):
        gate = update_gate(rate)
        assert abs(sum(bool(gate.admit(ns)) for ns in ticks) - 10 * rate) <= 1  # the last may fall past 10 s


def test_a_bridge_that_ros_shuts_down_says_why_and_a_second_one_runs_under_its_own_name(ros_master):
    first = Bridge(ros_master, "--no-sim", "--world", WORLD)
    started = [first]  # each stopped at the end, whatever fails (a second bridge outlived a failure)
    try:
        wait_until(lambda: ros_master.node_registered("/testbed_bridge"), 30, "the first bridge")
        named = Bridge(ros_master, "--no-sim", "--world", WORLD, "__name:=testbed_bridge2", "__ns:=robot2")
        started.append(named)
        wait_until(lambda: ros_master.node_registered("/robot2/testbed_bridge2"), 30, "the second bridge")
        assert first.proc.poll() is None
        # the default odometry topic is under the namespace: it was /odom, the first robot's
        wait_until(lambda: "/robot2/odom" in ros_master.subscriptions("/robot2/testbed_bridge2"), 30,
                   "the second bridge's /robot2/odom subscription")
        wait_until(lambda: "/odom" in ros_master.subscriptions("/testbed_bridge"), 30, "the first bridge's /odom")
        killed = subprocess.run(["rosnode", "kill", "/robot2/testbed_bridge2"], env=ros_master.env,
                                capture_output=True, text=True, timeout=30)
        assert killed.returncode == 0, killed.stderr
        assert named.proc.wait(30) == 0  # a node asked to stop ends normally
        assert "testbed: ROS shut the bridge down: " in named.output() and "user request" in named.output()
        assert "__name:=" not in named.output() and "Traceback" not in named.output()
        clash = Bridge(ros_master, "--no-sim", "--world", WORLD)  # the same name: ROS stops the first
        started.append(clash)
        assert first.proc.wait(30) == 2
        assert ("testbed: error: ROS shut the bridge down: external shutdown request from [/master]: "
                "[[/testbed_bridge] Reason: new node registered with same name]") in first.output()
        assert "__name:=testbed_bridge2" in first.output()
    finally:
        for bridge in started:
            bridge.stop()


def test_a_master_that_stops_answering_cannot_hold_the_bridge(tmp_path):
    """rospy's calls to the master have no timeout: the bridge gives up STOP_GRACE s after
    Ctrl-C, or at once on a second one."""
    with running_master(tmp_path) as (master, master_proc):
        for signals in (1, 2):
            bridge = Bridge(master, "--no-sim", "--world", WORLD)
            try:
                wait_until(lambda: "listening to /odom" in bridge.output(), 30, "the bridge")  # the node is up
                master_proc.send_signal(signal.SIGSTOP)
                started = time.monotonic()
                for _ in range(signals):
                    time.sleep(0.5)
                    bridge.proc.send_signal(signal.SIGINT)
                assert bridge.proc.wait(30) == 130
                took = time.monotonic() - started
            finally:
                master_proc.send_signal(signal.SIGCONT)
                if bridge.proc.poll() is None:  # a failed check leaves no bridge behind
                    bridge.proc.kill()
                    bridge.proc.wait()
            why = ("the bridge had not stopped 10 s after it was asked to (does the ROS master answer?)" if signals == 1
                   else "asked to stop again")
            assert f"testbed: {why}; stopped without unregistering from the ROS master" in bridge.output()
            assert (9 < took < 20) if signals == 1 else took < 5, took


def test_a_shutdown_rospy_begins_is_reported_even_when_its_hooks_are_slow(ros_master):
    """rospy sets the bridge's stop event (a client hook) before the hooks that record why it
    shuts down: the bridge must wait for them, or it takes ROS's shutdown for its own (silent)."""
    code = (
        "import threading, time, rospy\n"
        "from bridges.ros import ros_node\n"
        "with ros_node([], master_timeout=10, sim_time=False) as stop:\n"
        "    rospy.on_shutdown(lambda: time.sleep(0.5))  # runs after stop.set, before the reason is recorded\n"
        "    threading.Thread(target=rospy.signal_shutdown, args=('external reason',)).start()\n"
        "    stop.wait(10)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=ros_master.env, capture_output=True, text=True,
                          timeout=60, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert done.returncode == 0, done.stderr
    assert "testbed: ROS shut the bridge down: external reason\n" in done.stderr, done.stderr[-500:]
