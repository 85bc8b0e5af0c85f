"""`testbed record` and `testbed replay`: recorded bags, byte-identical re-recording, bit-identical
replay, atomic output under Ctrl-C, and stock rosbag reading what we wrote."""

import contextlib
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from bridges.bag import TIME_ORIGIN_NS, read_trial_bag, write_trial_bag
from testbed_cli import TESTBED, default_sigint, run_testbed



@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The issue's example twice: two scenario1 trials of p1 with seed 7, into two folders."""
    out = [tmp_path_factory.mktemp(f"rec{i}") for i in range(2)]
    for d in out:
        proc = run_testbed("record", "--world", "scenario1", "--operator", "p1", "--trials", 2, "--seed", 7,
                       "--out", d, "--quiet")
        assert proc.returncode == 0, proc.stderr
    return out


def _odom(path):
    from rosbags.rosbag1 import Reader

    with Reader(path) as reader:
        return [(t, bytes(raw)) for c, t, raw in reader.messages() if c.topic == "/odom"]


def test_record_writes_one_bag_per_trial(recorded):
    names = sorted(p.name for p in recorded[0].iterdir())
    assert names == ["scenario1-p1-s7-000.bag", "scenario1-p1-s7-001.bag"]
    first, second = (read_trial_bag(recorded[0] / n) for n in names)
    assert (first.trial_index, second.trial_index) == (0, 1) and first.seed != second.seed
    assert first.meta["base_seed"] == 7 and first.operator == "p1" and first.world == "scenario1"
    assert first.scans is not None and first.scans.shape[1] == 720


def test_record_seeds_trials_like_run(recorded):
    from testbed.driving import simulate_trial
    from testbed.runner import trial_seed

    trial = read_trial_bag(recorded[0] / "scenario1-p1-s7-001.bag")
    assert trial.seed == trial_seed(7, "p1", 1)
    live = simulate_trial("scenario1", "p1", trial.seed, trial_index=1)
    for name in ("t", "pose", "velocity", "true_goal", "cmd_t", "cmd", "scan_t", "scans"):
        assert np.array_equal(getattr(live, name), getattr(trial, name)), name


def test_recording_again_gives_byte_identical_odometry(recorded):
    for name in ("scenario1-p1-s7-000.bag", "scenario1-p1-s7-001.bag"):
        a, b = _odom(recorded[0] / name), _odom(recorded[1] / name)
        assert len(a) > 500 and a == b
        assert (recorded[0] / name).read_bytes() == (recorded[1] / name).read_bytes()


def test_replay_check_is_bit_identical(recorded):
    bag = recorded[0] / "scenario1-p1-s7-000.bag"
    proc = run_testbed("replay", bag, "--check")
    assert proc.returncode == 0, proc.stderr
    scans = len(read_trial_bag(bag).scan_t)
    assert ("max position deviation 0 m, max yaw deviation 0 rad, max speed deviation 0 m/s, "
            f"max yaw-rate deviation 0 rad/s, max range deviation 0 m over {scans} scans (bit-identical)") in proc.stdout


def test_replay_refuses_an_empty_world_option(recorded):
    """--world '' was taken for no --world, and the bag replayed in its recorded world."""
    proc = run_testbed("replay", recorded[0] / "scenario1-p1-s7-000.bag", "--world", "")
    assert proc.returncode == 2 and proc.stderr == "testbed: error: --world: expected a world name or file path, got ''\n"


def test_replay_check_fails_on_a_changed_scan(recorded, tmp_path):
    """The scans are re-taken too: one range changed in the bag, or the noise its metadata
    records, is NOT bit-identical though the odometry is."""
    import json

    from test_bag import _edited, _with_metadata

    def nearer(k, m):
        if k == 30:
            m.ranges = m.ranges.copy()
            m.ranges[100] -= np.float32(0.25)
        return m

    source = recorded[0] / "scenario1-p1-s7-000.bag"
    bag = _edited(source, tmp_path / "scan.bag", "/scan", nearer)
    proc = run_testbed("replay", bag, "--check")
    assert proc.returncode == 1 and "max yaw-rate deviation 0 rad/s, max range deviation 0.25 m over " in proc.stdout
    assert "(NOT bit-identical)" in proc.stdout
    quiet = _with_metadata(tmp_path, source, "noiseless",
                           lambda meta: json.dumps({**meta, "lidar": {**meta["lidar"], "noise": 0.0}}))
    proc = run_testbed("replay", quiet, "--check")
    assert proc.returncode == 1 and "max position deviation 0 m," in proc.stdout and "(NOT bit-identical)" in proc.stdout
    bad = _with_metadata(tmp_path, source, "badrate",
                         lambda meta: json.dumps({**meta, "lidar": {**meta["lidar"], "rate": 7}}))
    proc = run_testbed("replay", bad, "--check")
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {bad}: /testbed/trial: lidar: rate and noise: expected a rate the simulation can scan at "
        "and a noise >= 0, got 7 and 0.01\n"), proc.stderr


@pytest.mark.parametrize("field, value", [("rate", 10**400), ("rate", "10"), ("noise", 10**400), ("noise", -0.5)],
                         ids=["huge-rate", "text-rate", "huge-noise", "negative-noise"])
def test_replay_refuses_unusable_lidar_metadata_in_one_line(recorded, tmp_path, field, value):
    """A rate or noise that is no finite number (a JSON integer too large for a float, text) or
    out of range: one line naming the bag, exit 2, no traceback."""
    import json

    from test_bag import _with_metadata

    source = recorded[0] / "scenario1-p1-s7-000.bag"
    bad = _with_metadata(tmp_path, source, f"bad{field}",
                         lambda meta: json.dumps({**meta, "lidar": {**meta["lidar"], field: value}}))
    proc = run_testbed("replay", bad)
    assert proc.returncode == 2 and proc.stderr.startswith(
        f"testbed: error: {bad}: /testbed/trial: lidar: rate and noise: expected ") and proc.stderr.count("\n") == 1, proc.stderr
    assert str(10**400) not in proc.stderr  # the value named, not its 401 digits


def test_replay_reports_a_changed_odometry_twist(recorded, tmp_path):
    """A twist changed in the bag is no position or yaw deviation: the verdict says where it is."""
    from test_bag import _edited

    def faster(k, m):
        if k == 200:
            m.twist.twist.linear.x += 1.5
        return m

    bag = _edited(recorded[0] / "scenario1-p1-s7-000.bag", tmp_path / "twist.bag", "/odom", faster)
    proc = run_testbed("replay", bag, "--check")
    assert proc.returncode == 1
    assert ("max position deviation 0 m, max yaw deviation 0 rad, max speed deviation 1.5 m/s, "
            "max yaw-rate deviation 0 rad/s, max range deviation 0 m over 229 scans (NOT bit-identical)") in proc.stdout


def test_replay_without_a_start_pose_names_the_bag(recorded, tmp_path):
    import json

    from test_bag import _with_metadata

    bag = _with_metadata(tmp_path, recorded[0] / "scenario1-p1-s7-000.bag", "nostart",
                         lambda meta: json.dumps({k: v for k, v in meta.items() if k != "start_pose"}))
    proc = run_testbed("replay", bag)
    assert proc.returncode == 2 and proc.stderr == (f"testbed: error: {bag}: /testbed/trial: no start_pose "
                                                    "recorded: cannot re-drive it\n"), proc.stderr



def test_replay_refuses_a_start_pose_outside_the_arena_or_in_an_obstacle(recorded, tmp_path):
    """Such a start was re-driven and reported NOT bit-identical (exit 1); simulate_trial
    refuses it, and so does replay, with the same check."""
    import json

    from test_bag import _with_metadata

    cases = {"outside": ([0, 0, 0], "start_pose: [0, 0] lies outside the arena [20.0, 2.0]..[38.0, 17.0]"),
             "obstacle": ([35.5, 6.5, 0], "start_pose: [35.5, 6.5] lies inside an obstacle or within 0.45 m (the "
                                          "robot's radius) of an obstacle or wall")}
    for name, (start, message) in cases.items():
        bag = _with_metadata(tmp_path, recorded[0] / "scenario1-p1-s7-000.bag", name,
                             lambda meta: json.dumps({**meta, "start_pose": start}))
        proc = run_testbed("replay", bag, "--check")
        assert proc.returncode == 2 and proc.stderr == f"testbed: error: {bag}: /testbed/trial: {message}\n", \
            proc.stderr

def test_replay_check_fails_on_a_changed_command(recorded, tmp_path):
    trial = read_trial_bag(recorded[0] / "scenario1-p1-s7-000.bag")
    trial.cmd[100, 1] += 0.3
    bag = write_trial_bag(trial, tmp_path / "changed.bag")
    proc = run_testbed("replay", bag, "--check")
    assert proc.returncode == 1
    deviation = float(proc.stdout.split("max position deviation ")[1].split(" m")[0])
    assert deviation > 0.01 and "NOT bit-identical" in proc.stdout


def test_replay_without_true_goal(recorded, tmp_path):
    """The true goal is not needed to re-drive a trial: a bag without it replays bit-identically."""
    from test_bag import _without

    proc = run_testbed("replay", _without(tmp_path, recorded[0] / "scenario1-p1-s7-000.bag", "/intent/true_goal"),
                   "--check")
    assert proc.returncode == 0 and "(bit-identical)" in proc.stdout, proc.stderr


def test_replay_names_an_unknown_world(recorded, tmp_path):
    trial = read_trial_bag(recorded[0] / "scenario1-p1-s7-000.bag")
    trial.world = "atlantis"
    proc = run_testbed("replay", write_trial_bag(trial, tmp_path / "x.bag"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "recorded in world 'atlantis', which is not known here" in proc.stderr
    # and so does scoring a folder of such bags, which takes the world from the first one
    proc = run_testbed("run", "--bags", tmp_path, "-e", "nearest", "--quiet")
    assert proc.returncode == 2 and proc.stderr.startswith(f"testbed: error: {tmp_path / 'x.bag'}: recorded in "
                                                           "world 'atlantis', which is not known here"), proc.stderr
    assert "give its file with --world" in proc.stderr


def test_replay_takes_the_world_from_world_when_the_bag_names_an_unknown_one(recorded, tmp_path):
    from pathlib import Path

    trial = read_trial_bag(recorded[0] / "scenario1-p1-s7-000.bag")
    trial.world = "atlantis"
    bag = write_trial_bag(trial, tmp_path / "x.bag")
    world_file = Path(__file__).resolve().parent.parent / "worlds/scenario1.yaml"
    proc = run_testbed("replay", bag, "--world", world_file, "--check")
    assert proc.returncode == 0 and "(bit-identical)" in proc.stdout, proc.stderr
    proc = run_testbed("replay", bag, "--world", "scenario2", "--check")
    assert proc.returncode == 2 and proc.stderr == (
        f"testbed: error: {bag}: world 'scenario2' differs from the one recorded (digest 2ecb02eefc1802f6 here, "
        "5a19d330094eac97 in the bag)\n"), proc.stderr


def test_replay_detects_a_changed_world(recorded, tmp_path):
    trial = read_trial_bag(recorded[0] / "scenario1-p1-s7-000.bag")
    trial.world_digest = "0" * 16
    proc = run_testbed("replay", write_trial_bag(trial, tmp_path / "x.bag"))
    assert proc.returncode == 2 and "differs from the one recorded" in proc.stderr
    # scoring a folder of such bags takes the world from them: the same check, of every bag
    import shutil

    shutil.copy(recorded[0] / "scenario1-p1-s7-000.bag", tmp_path / "a.bag")  # sorts first, and is good
    proc = run_testbed("run", "--bags", tmp_path, "-e", "nearest", "--quiet")
    assert proc.returncode == 2 and proc.stderr.startswith(f"testbed: error: {tmp_path / 'x.bag'}: world "
                                                           "'scenario1' differs from the one recorded"), proc.stderr


def test_no_scan(tmp_path):
    proc = run_testbed("record", "--world", "scenario2", "--operator", "p2", "--seed", 1, "--out", tmp_path,
                   "--no-scan", "--quiet")
    assert proc.returncode == 0, proc.stderr
    trial = read_trial_bag(tmp_path / "scenario2-p2-s1-000.bag")
    assert trial.scans is None and trial.meta["lidar"] is None


def _interrupt_when(args: list[str], folder: Path, ready, sig: int = signal.SIGINT, group: bool = False) -> list[str]:
    """Start `testbed *args` and send it `sig` (SIGINT or SIGTERM) as soon as `ready(names of
    the files in folder)`, to its whole process group as a terminal does if `group`; it must
    stop as interrupted (or terminated), and the files it leaves (returned) be whole bags, none
    .partial."""
    proc = subprocess.Popen([*TESTBED, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint, start_new_session=group)
    deadline = time.monotonic() + 120
    while not ready({p.name for p in folder.iterdir()}):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.005)
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    # 128 + sig, or killed by the signal when it lands in code rosbags compiles with exec()
    # (CPython 3.11 then re-raises the signal at exit, which a shell also reports as 128 + sig)
    said = {signal.SIGINT: "testbed: interrupted", signal.SIGTERM: "testbed: terminated",
            signal.SIGHUP: "testbed: hung up"}[sig]
    assert proc.returncode in (128 + sig, -sig) and err.strip() == said, err  # one line, no traceback
    left = sorted(p.name for p in folder.iterdir())
    assert not any(n.endswith(".partial") for n in left), left
    for name in left:  # whatever was completed is a whole bag
        read_trial_bag(folder / name)
    return left


def test_ctrl_c_leaves_no_partial_bag(tmp_path):
    """SIGINT while a bag is being written (the rosbags Writer has the file open): completed
    bags stay, the partial one is removed."""
    _interrupt_when(["record", "--world", "scenario3", "--operator", "p1", "--trials", "50", "--seed", "1",
                     "--out", str(tmp_path), "--quiet"], tmp_path,
                    lambda names: any(n.endswith(".partial") for n in names))


def test_sigterm_leaves_no_partial_bag(tmp_path):
    """SIGTERM, as a job scheduler or `kill` sends it, cleans up like Ctrl-C: no .partial left."""
    _interrupt_when(["record", "--world", "scenario3", "--operator", "p1", "--trials", "50", "--seed", "1",
                     "--out", str(tmp_path), "--quiet"], tmp_path,
                    lambda names: any(n.endswith(".partial") for n in names), signal.SIGTERM)


def test_a_closed_terminal_leaves_no_partial_results(tmp_path):
    """SIGHUP (the terminal closed, ssh dropped) killed the command by its default action,
    leaving a staging folder with half the results in --out for good."""
    bags = tmp_path / "bags"
    assert run_testbed("record", "--world", "scenario1", "--trials", "2", "--out", bags, "--quiet").returncode == 0
    out = tmp_path / "out"
    out.mkdir()
    _interrupt_when(["run", "--bags", str(bags), "-e", "boir", "-e", "nearest", "--jobs", "1", "--out", str(out),
                     "--quiet"], out, lambda names: any(n.startswith(".testbed-staging-") for n in names),
                    signal.SIGHUP, group=True)
    assert list(out.iterdir()) == []


def test_a_closed_terminal_stops_parallel_workers_in_one_line(tmp_path):
    """SIGHUP to the group killed loky's resource tracker, and the parent printed some 40 lines
    of warnings and tracebacks relaunching it after 'testbed: hung up'."""
    _interrupt_when(["run", "--world", "scenario1", "-e", "nearest", "--jobs", "2", "--save-bags", str(tmp_path),
                     "--quiet"], tmp_path, lambda names: any(n.endswith(".bag") for n in names), signal.SIGHUP,
                    group=True)


def test_a_terminal_that_really_closes_ends_the_command_with_129(tmp_path):
    """A hung-up terminal fails every write with EIO: "testbed: hung up" itself raised, exit 1
    (the SIGHUP tests above keep their stderr on a pipe)."""
    import pty

    pid, fd = pty.fork()
    if pid == 0:  # the child, in a session of its own whose terminal is the pty
        os.execv(TESTBED[0], [*TESTBED, "run", "--world", "scenario1", "-e", "nearest", "--jobs", "2",
                              "--operators", "p1,p2", "--trials-per-operator", "3", "--save-bags", str(tmp_path)])
    os.set_blocking(fd, False)
    deadline = time.monotonic() + 120
    try:
        while not any(p.suffix == ".bag" for p in tmp_path.iterdir()):
            assert time.monotonic() < deadline
            with contextlib.suppress(BlockingIOError, OSError):
                os.read(fd, 65536)
            time.sleep(0.01)
    finally:
        os.close(fd)  # the terminal closes: the kernel hangs up its session
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 128 + signal.SIGHUP
    assert not any(p.name.endswith(".partial") for p in tmp_path.iterdir())


def test_under_nohup_a_closed_terminal_does_not_stop_the_command(tmp_path):
    """nohup starts a command with SIGHUP ignored; testbed must not put its own handler there."""
    def as_nohup() -> None:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    proc = subprocess.Popen([*TESTBED, "record", "--world", "scenario3", "--operator", "p1", "--trials", "2",
                             "--out", str(tmp_path), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=as_nohup, start_new_session=True)
    deadline = time.monotonic() + 120
    while not any(p.name.endswith(".partial") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario3-p1-s0-000.bag", "scenario3-p1-s0-001.bag"]


def test_run_save_bags_ctrl_c_leaves_no_partial_bag(tmp_path):
    """SIGINT to `testbed run --save-bags --jobs 2` alone (not its workers): joblib kills the
    workers mid-write, without their cleanup; still no .partial is left, completed bags stay."""
    left = _interrupt_when(["run", "--world", "scenario3", "-e", "nearest", "--save-bags", str(tmp_path),
                            "--jobs", "2", "--quiet"], tmp_path,
                           lambda names: {Path(n).suffix for n in names} >= {".bag", ".partial"})  # done, writing
    assert left


def test_ctrl_c_at_a_terminal_prints_one_line(tmp_path):
    """Ctrl-C at a terminal reaches `testbed run --jobs 2` and its workers alike: the one line
    "testbed: interrupted", no worker's traceback."""
    _interrupt_when(["run", "--world", "scenario3", "-e", "nearest", "--save-bags", str(tmp_path),
                     "--jobs", "2", "--quiet"], tmp_path, lambda names: any(n.endswith(".bag") for n in names),
                    group=True)


SLOW_WORKER_START = """
import os, sys, time
if any("popen_loky_posix" in arg for arg in sys.orig_argv):  # a loky worker, before it imports anything
    open(os.path.join(os.environ["TB_WORKER_MARKS"], f"worker-{os.getpid()}"), "w").close()
    time.sleep(30)
"""


def test_ctrl_c_while_the_workers_start_prints_one_line(tmp_path):
    """Ctrl-C at a terminal while the workers are still starting (importing, before joblib runs
    their initializer): they were started with Ctrl-C ignored, so none prints a traceback."""
    site, marks = tmp_path / "site", tmp_path / "marks"
    site.mkdir()
    marks.mkdir()
    (site / "sitecustomize.py").write_text(SLOW_WORKER_START)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
           "TB_WORKER_MARKS": str(marks)}
    proc = subprocess.Popen([*TESTBED, "run", "--world", "scenario1", "-e", "nearest", "--jobs", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=default_sigint, start_new_session=True)
    deadline = time.monotonic() + 60
    while len(list(marks.iterdir())) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip() == "testbed: interrupted", err


def test_run_save_bags_refuses_a_folder_in_the_way(tmp_path):
    """A folder where a trial's bag goes is bad input found before any trial runs (it used to
    fail that trial and leave the other workers' partial bags)."""
    (tmp_path / "scenario1-p1-s0-001.bag").mkdir()
    proc = run_testbed("run", "--world", "scenario1", "-e", "nearest", "--operators", "p1", "--trials-per-operator", 3,
                   "--save-bags", tmp_path, "--jobs", 2, "--quiet")
    assert proc.returncode == 2
    assert proc.stderr == (f"testbed: error: {tmp_path / 'scenario1-p1-s0-001.bag'}: a folder is in the way of this output "
                           "file; nothing was written\n")
    assert [p.name for p in tmp_path.iterdir()] == ["scenario1-p1-s0-001.bag"]


def test_record_refuses_a_folder_in_the_way_before_the_first_trial(tmp_path):
    """It drove and wrote the first bag, then stopped at the second."""
    (tmp_path / "scenario1-p1-s0-001.bag").mkdir()
    proc = run_testbed("record", "--world", "scenario1", "--operator", "p1", "--trials", 2, "--out", tmp_path, "--quiet")
    assert proc.returncode == 2
    assert proc.stderr == (f"testbed: error: {tmp_path / 'scenario1-p1-s0-001.bag'}: a folder is in the way of this "
                           "output file; nothing was written\n")
    assert [p.name for p in tmp_path.iterdir()] == ["scenario1-p1-s0-001.bag"]


def test_stock_rosbag_reads_a_recorded_bag(recorded, stock_rosbag):
    path = recorded[0] / "scenario1-p1-s7-000.bag"
    trial = read_trial_bag(path)
    info = subprocess.run([shutil.which("rosbag") or "/usr/bin/rosbag", "info", str(path)], capture_output=True,
                          text=True, check=True, env={**os.environ, "PYTHONWARNINGS": "ignore"}).stdout
    for line in ("nav_msgs/Odometry", "sensor_msgs/LaserScan", "tf2_msgs/TFMessage", "geometry_msgs/Twist",
                 "std_msgs/String"):
        assert line in info
    counts: dict[str, int] = {}
    goals = []
    with stock_rosbag.Bag(str(path)) as bag:
        types = {topic: info.msg_type for topic, info in bag.get_type_and_topic_info().topics.items()}
        for topic, msg, t in bag.read_messages():
            counts[topic] = counts.get(topic, 0) + 1
            if topic == "/odom" and counts[topic] == 1:
                assert msg.pose.pose.position.x == trial.pose[0, 0] and t.to_nsec() == TIME_ORIGIN_NS
            if topic == "/intent/true_goal":
                goals.append(((t.to_nsec() - TIME_ORIGIN_NS) // 20_000_000, msg.data))
            assert t.to_nsec() >= 1  # rosbag play drops anything before ros::TIME_MIN (1 ns)
    n = len(trial.t)
    assert types == {"/cmd_vel": "geometry_msgs/Twist", "/odom": "nav_msgs/Odometry",
                     "/scan": "sensor_msgs/LaserScan", "/tf": "tf2_msgs/TFMessage",
                     "/intent/true_goal": "std_msgs/String", "/testbed/trial": "std_msgs/String"}
    assert counts["/odom"] == counts["/tf"] == n
    assert counts["/cmd_vel"] == len(trial.cmd) == (n - 1 + 1) // 2
    assert counts["/scan"] == len(trial.scans) == (n - 1) // 5 + 1
    assert counts["/testbed/trial"] == 1
    # the true goal on every change and at least once a second
    names = list(trial.goals)
    changes = [0, *(np.flatnonzero(np.diff(trial.true_goal)) + 1)]
    assert [(int(k), names[trial.true_goal[k]]) for k in changes] == [g for g in goals if g[0] in changes]
    assert all(names[trial.true_goal[k]] == g for k, g in goals)
    assert max(np.diff([k for k, _ in goals] + [n])) <= 50


def test_scan_deviation_of_beams_that_hit_nothing_warns_of_nothing():
    """Misses (inf) in both scans made inf - inf: a RuntimeWarning on stderr of replay --check
    in any arena where a beam can travel its full range."""
    import warnings

    from testbed.driving import _scan_deviation

    inf = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _scan_deviation(np.array([[inf, 1.0, 2.0]]), np.array([[inf, 1.5, 2.0]])) == 0.5
        assert _scan_deviation(np.array([[inf, 1.0]]), np.array([[3.0, 1.0]])) == inf
        assert _scan_deviation(np.array([[inf, np.nan]]), np.array([[inf, np.nan]])) == 0.0
