"""The simulation: drive calibration and limits, timeout, clock, world building, start poses."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from testbed import robot as R
from testbed.errors import InputError
from testbed.robot import DriveLimits, SkidSteerController
from testbed.sim import CONTROL_DT, PHYSICS_DT, Simulation, sample_start, settled_twist
from testbed.world import load_world, parse_world


def world(obstacles=(), walls=False, size=40.0, start=(0.0, 0.0, 0.0), jitter=(0.0, 0.0, 0.0)):
    return parse_world({"name": "t", "arena": {"min": [-size, -size], "max": [size, size], "walls": walls},
                        "obstacles": list(obstacles), "goals": {"a": [1, 0], "b": [0, 1]},
                        "start": {"pose": list(start), "jitter": list(jitter)}}, "test world")


@pytest.fixture(scope="module")
def open_sim():
    with Simulation(world(), lidar=None) as sim:
        yield sim


@pytest.mark.parametrize("v,w", [(0.5, 0.0), (1.0, 0.0), (0.5, 0.5), (0.3, -1.0), (0.0, 1.0), (0.8, 0.4),
                                 (0.0, -2.0), (0.48, 0.25), (-0.4, 0.3)])
def test_calibrated_drive_reaches_steady_twists_within_5_percent(open_sim, v, w):
    mv, mw = settled_twist(open_sim, v, w)
    if v:
        assert mv == pytest.approx(v, rel=0.05)
    else:
        assert abs(mv) < 0.02
    if w:
        assert mw == pytest.approx(w, rel=0.05)
    else:
        assert abs(mw) < 0.02


def test_effective_track_is_calibrated_not_geometric(open_sim):
    """With the geometric track the robot turns measurably slower: W really is fitted."""
    open_sim.controller.track = 2 * R.WHEEL_Y
    try:
        _, geometric = settled_twist(open_sim, 0.0, 1.0)
    finally:
        open_sim.controller.track = R.EFFECTIVE_TRACK
    _, calibrated = settled_twist(open_sim, 0.0, 1.0)
    assert abs(calibrated - 1.0) < abs(geometric - 1.0)


def test_limits_clip_and_rate_limit_the_twist(open_sim):
    open_sim.reset((0.0, 0.0, 0.0))
    speeds = []
    for _ in range(150):
        open_sim.command(5.0, 9.0)
        open_sim.step()
        speeds.append(open_sim.controller.twist)
    v, w = np.array(speeds).T
    assert v.max() == pytest.approx(R.V_MAX) and w.max() == pytest.approx(R.OMEGA_MAX)
    assert np.diff(v).max() <= R.ACCEL_MAX * CONTROL_DT + 1e-12
    assert np.diff(w).max() <= R.ALPHA_MAX * CONTROL_DT + 1e-12
    mv, mw = open_sim.body_twist
    assert mv == pytest.approx(1.0, rel=0.05) and mw == pytest.approx(2.0, rel=0.05)


def test_controller_timeout_and_wheel_speeds():
    c = SkidSteerController(DriveLimits(), track=0.6, radius=0.2)
    c.command(0.6, 0.0, t=0.0)
    tick = 0
    while c.twist[0] < 0.6:
        c.update(tick * CONTROL_DT, CONTROL_DT)
        tick += 1
    assert tick == 10  # 0.6 m/s at 3 m/s^2 in 0.2 s
    for tick in range(10, 13):  # the command is 0.24 s old at tick 12: still live
        assert c.update(tick * CONTROL_DT, CONTROL_DT) == (pytest.approx(0.6), 0.0)
    assert c.update(13 * CONTROL_DT, CONTROL_DT)[0] == pytest.approx(0.6 - 0.06)  # 0.26 s: target is zero
    assert c.wheel_speeds(1.0, 2.0) == (pytest.approx((1.0 - 0.6) / 0.2), pytest.approx((1.0 + 0.6) / 0.2))
    with pytest.raises(ValueError):
        c.command(float("nan"), 0.0, 0.0)


def test_command_timeout_stops_the_robot(open_sim):
    open_sim.reset((0.0, 0.0, 0.0))
    open_sim.command(0.8, 0.0)
    for _ in range(12):
        open_sim.step()
    assert open_sim.controller.target == (0.8, 0.0)
    for _ in range(60):
        open_sim.step()
    v, w = open_sim.body_twist
    assert abs(v) < 0.01 and abs(w) < 0.01
    x = open_sim.pose[0]
    for _ in range(50):
        open_sim.step()
    assert abs(open_sim.pose[0] - x) < 0.005


def test_time_is_the_tick_counter_not_the_wall_clock(open_sim, monkeypatch):
    def no_clock():
        raise AssertionError("the simulation read the wall clock")

    for name in ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns"):
        monkeypatch.setattr(time, name, no_clock)
    open_sim.reset((0.0, 0.0, 0.0))
    for k in range(1, 8):
        open_sim.command(0.3, 0.1)
        open_sim.step()
        assert open_sim.tick == k and open_sim.time == k * CONTROL_DT


def test_pose_velocity_and_body_twist_agree():
    with Simulation(world(), lidar=None) as sim:
        sim.reset((2.0, -1.0, 2.5))
        x, y, yaw = sim.pose
        assert (x, y) == (pytest.approx(2.0, abs=1e-3), pytest.approx(-1.0, abs=1e-3))
        assert yaw == pytest.approx(2.5, abs=1e-3)
        poses = []
        for _ in range(200):
            sim.command(0.7, 0.0)
            sim.step()
            poses.append(sim.pose)
        vx, vy, w = sim.velocity
        assert math.hypot(vx, vy) == pytest.approx(0.7, rel=0.03)
        assert math.atan2(vy, vx) == pytest.approx(2.5, abs=0.02)
        assert sim.body_twist[0] == pytest.approx(0.7, rel=0.03)
        step = np.diff(np.array(poses)[-20:, :2], axis=0) / CONTROL_DT  # finite differences match
        assert step.mean(axis=0) == pytest.approx([vx, vy], abs=0.02)


def test_several_simulations_coexist_independently():
    w = world()
    with Simulation(w, lidar=None) as a, Simulation(w, lidar=None) as b:
        assert a.client != b.client
        for _ in range(100):
            a.command(0.5, 0.5)
            a.step()
        for _ in range(100):
            b.command(0.5, 0.5)
            b.step()
        assert a.pose == b.pose  # interleaving nothing changes nothing; each has its own world
        b.command(-0.5, 0.0)
        b.step()
        assert a.tick == 100 and b.tick == 101


def test_reset_replays_bit_identically():
    with Simulation(load_world("scenario2"), seed=3) as sim:
        runs = []
        for _ in range(2):
            sim.reset((10.0, -9.0, 0.3))
            poses = []
            for k in range(150):
                sim.command(0.6, 0.6 * math.sin(k / 20))
                sim.step()
                poses.append(sim.pose)
            runs.append((np.array(poses), sim.scan().copy()))
        assert runs[0][0].tobytes() == runs[1][0].tobytes()
        assert runs[0][1].tobytes() == runs[1][1].tobytes()


def test_walls_and_obstacles_stop_the_robot():
    box = {"type": "box", "center": [4.0, 0.0], "size": [1.0, 6.0], "yaw": 0.3}
    with Simulation(world([box]), lidar=None) as sim:
        for _ in range(400):  # 8 s at 1 m/s into a rotated box 3.5 m ahead
            sim.command(1.0, 0.0)
            sim.step()
        assert sim.pose[0] < 3.5 - 0.45
    with Simulation(world(walls=True, size=3.0), lidar=None) as sim:
        for _ in range(300):
            sim.command(1.0, 0.0)
            sim.step()
        assert sim.pose[0] < 3.0 - 0.45
        # pushing at full command, the wheels slip (traction, not motor torque, limits the
        # push) and the chassis stays level on the ground
        import pybullet as p

        roll, pitch, _ = p.getEulerFromQuaternion(sim.robot.orientation)
        assert abs(roll) < 0.05 and abs(pitch) < 0.05 and abs(sim.robot.position[2]) < 0.02
        wheel_speed = p.getJointState(sim.robot.body, sim.robot.wheels[0], physicsClientId=sim.client)[1]
        assert wheel_speed * R.WHEEL_RADIUS > 0.5 and abs(sim.body_twist[0]) < 0.05


def test_physics_step_is_validated_and_any_step_runs():
    with pytest.raises(ValueError, match="physics_dt"):
        Simulation(world(), physics_dt=0.05)
    with Simulation(world(), lidar=None, physics_dt=1 / 240) as fine:
        for _ in range(50):
            fine.command(0.5, 0.0)
            fine.step()
        assert fine.time == pytest.approx(1.0) and fine.pose[0] == pytest.approx(0.5 - 0.5 * 0.5 / 6, abs=0.03)
    assert PHYSICS_DT == CONTROL_DT


def test_close_is_idempotent_and_bad_poses_are_refused():
    sim = Simulation(world(), lidar=None)
    with pytest.raises(ValueError, match="finite pose"):
        sim.reset((0.0, float("nan"), 0.0))
    sim.close()
    sim.close()


def test_a_closed_simulation_refuses_use_and_leaves_the_next_one_alone():
    w = world()
    a = Simulation(w, lidar=None)
    client = a.client
    a.close()
    with Simulation(w, lidar=None) as b:
        assert b.client == client  # the pool hands a's emptied client on
        start = b.pose
        uses = [lambda: a.command(0.5, 0.0), a.step, lambda: a.reset((0.0, 0.0, 0.0)), lambda: a.pose,
                lambda: a.velocity, lambda: a.body_twist, a.scan, a.scan_due, lambda: a.scan_tick,
                lambda: a.tick, lambda: a.time]  # the last two read the old values
        for use in uses:
            with pytest.raises(RuntimeError, match="Simulation is closed"):
                use()
        for _ in range(50):
            b.step()
        assert b.pose == pytest.approx(start, abs=0.01)  # b only settles: nothing drove its robot
    a.close()


def test_urdf_geometry_constants_match_the_loaded_robot(open_sim):
    import pybullet as p

    open_sim.reset((0.0, 0.0, 0.0))
    c, body = open_sim.client, open_sim.robot.body
    names = [p.getJointInfo(body, j, physicsClientId=c)[1].decode() for j in open_sim.robot.wheels]
    assert names == list(R.WHEEL_JOINTS) and p.getNumJoints(body, physicsClientId=c) == 4  # fixed links merged
    for joint, (sx, sy) in zip(open_sim.robot.wheels, [(1, 1), (1, -1), (-1, 1), (-1, -1)]):
        x, y, z = p.getLinkState(body, joint, physicsClientId=c)[4]
        assert (x, y) == (pytest.approx(sx * R.WHEEL_X, abs=2e-3), pytest.approx(sy * R.WHEEL_Y, abs=2e-3))
        assert z == pytest.approx(R.WHEEL_RADIUS, abs=5e-3)
    assert open_sim.pose == (pytest.approx(0.0, abs=1e-3), pytest.approx(0.0, abs=1e-3), pytest.approx(0.0, abs=1e-3))
    top = p.getAABB(body, -1, physicsClientId=c)[1][2]  # the base: base_link and the fixed links merged
    assert top == pytest.approx(R.CHASSIS_TOP, abs=5e-3)


# ------------------------------------------------------------------ sample_start


class FakeGrid:
    def __init__(self, free):
        self.is_free = free


class FakeMaps:
    """A grid with the given free test, from whose free cells its one goal is reachable."""

    goal_names = ("g",)

    def __init__(self, free):
        self.grid = FakeGrid(free)

    def reachable(self, goal, x, y):
        return self.grid.is_free(x, y)


def test_sample_start_draws_within_the_jitter_and_is_seeded():
    w = world(start=(1.0, 2.0, 0.5), jitter=(0.5, 0.25, 0.2))
    draws = np.array([sample_start(w, np.random.default_rng(s)) for s in range(200)])
    assert np.all(np.abs(draws - [1.0, 2.0, 0.5]) <= [0.5, 0.25, 0.2])
    assert draws[:, 0].std() > 0.2
    assert sample_start(w, np.random.default_rng(7)) == sample_start(w, np.random.default_rng(7))
    assert sample_start(world(start=(1.0, 2.0, 0.5)), np.random.default_rng(0)) == (1.0, 2.0, 0.5)


def test_sample_start_redraws_colliding_poses_without_maps():
    cyl = {"type": "cylinder", "center": [0.0, 0.0], "radius": 0.5}
    box = {"type": "box", "center": [1.5, 1.5], "size": [1.0, 1.0], "yaw": 0.7}
    w = world([cyl, box], start=(0.0, 0.0, 0.0), jitter=(2.5, 2.5, 3.0))
    for s in range(50):
        x, y, _ = sample_start(w, np.random.default_rng(s))
        assert math.hypot(x, y) >= 0.5 + 0.45
        c, si = math.cos(0.7), math.sin(0.7)
        u, v = c * (x - 1.5) + si * (y - 1.5), -si * (x - 1.5) + c * (y - 1.5)
        assert math.hypot(max(abs(u) - 0.5, 0), max(abs(v) - 0.5, 0)) >= 0.45


def test_sample_start_uses_the_maps_grid_when_given():
    w = world(start=(0.0, 0.0, 0.0), jitter=(1.0, 1.0, 0.0))
    x, y, _ = sample_start(w, np.random.default_rng(0), FakeMaps(lambda x, y: x > 0.5 and y < -0.5))
    assert x > 0.5 and y < -0.5


def test_sample_start_gives_up_naming_the_start_field():
    cyl = {"type": "cylinder", "center": [0.0, 0.0], "radius": 2.0}
    w = world([cyl], start=(0.0, 0.0, 0.0), jitter=(0.5, 0.5, 0.0))
    with pytest.raises(InputError, match=r"test world: start: .*1000 draws"):
        sample_start(w, np.random.default_rng(0))
    with pytest.raises(InputError, match="start"):
        sample_start(world(), np.random.default_rng(0), FakeMaps(lambda x, y: False))


def test_scenario_starts_are_free_on_their_maps():
    from testbed.maps import maps_for

    for name in ("scenario1", "scenario2", "scenario3", "scenario4"):
        w = load_world(name)
        x, y, _ = sample_start(w, np.random.default_rng(1), maps_for(w))
        assert maps_for(w).grid.is_free(x, y)


def test_default_step_tracks_the_240_hz_step():
    """A 12 s drive with arcs and a spin stays within 2 cm of the 1/240 s physics step
    (tools/bench_sim.py measures the full 60 s drive)."""
    def drive(dt):
        with Simulation(world(), lidar=None, physics_dt=dt) as sim:
            out = []
            for k in range(600):
                t = k * CONTROL_DT
                sim.command(*((0.0, 1.5) if 6 <= t < 8 else (0.6 + 0.3 * math.sin(t), 0.8 * math.sin(1.3 * t))))
                sim.step()
                out.append(sim.pose)
            return np.array(out)

    fine, default = drive(1 / 240), drive(PHYSICS_DT)
    assert np.hypot(*(fine[:, :2] - default[:, :2]).T).max() < 0.02
    assert np.hypot(*np.diff(fine[:, :2], axis=0).T).sum() > 5.0  # it did drive


def test_a_damaged_cached_robot_file_is_written_again(monkeypatch, tmp_path):
    """A truncated or emptied cached URDF used to make every Simulation fail to load the robot."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    path = R.husky_urdf()
    good = path.read_text()
    for damage in ("", good[: len(good) // 2], "\xff garbage"):
        path.write_text(damage)
        assert R.husky_urdf() == path and path.read_text() == good
    sim = Simulation(load_world("scenario1"))
    sim.close()


def test_every_stage_takes_a_world_by_name_and_refuses_what_is_no_world_or_seed(tmp_path):
    """Simulation, maps_for and read_any_bag took only a World: a name was an AttributeError from
    deep inside, and Simulation took a seed of -1 (numpy's error) or 1.5 (truncated) as given."""
    from bridges.bag import read_any_bag, write_trial_bag
    from testbed.driving import simulate_trial
    from testbed.errors import InputError
    from testbed.maps import maps_for
    from testbed.sim import Simulation
    from testbed.world import as_world

    world = as_world("scenario1")
    assert as_world(world) is world and maps_for("scenario1") is maps_for(world)
    sim = Simulation("scenario1", seed=2, lidar=None)
    assert sim.world.digest == world.digest
    sim.close()
    path = write_trial_bag(simulate_trial("scenario1", "p1", 3, lidar=False), tmp_path / "a.bag")
    assert read_any_bag(path, world="scenario1").world == "scenario1"
    for bad, message in ((-1, "seed: expected an integer >= 0, got -1"), (1.5, "seed: expected an integer >= 0, got 1.5"),
                         ("7", "seed: expected an integer >= 0, got '7'")):
        with pytest.raises(InputError, match=f"^{message}$"):
            Simulation(world, seed=bad)
    with pytest.raises(InputError, match="^world: expected a World, a world name or a file path, got int$"):
        maps_for(3)


def test_bad_start_poses_and_feature_log_arguments_name_themselves(tmp_path):
    from testbed.driving import simulate_trial
    from testbed.errors import InputError
    from testbed.featurelog import write_feature_log
    from testbed.maps import maps_for
    from testbed.observe import observe

    with pytest.raises(InputError, match=r"^start_pose: expected \(x, y, yaw\), got \[25, 5\]$"):
        simulate_trial("scenario1", "p1", 1, start_pose=(25, 5))
    observed = observe(simulate_trial("scenario1", "p1", 3, lidar=False), maps_for("scenario1"))
    labels = ["a"] * len(observed.steps)
    for precision in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match=r"^precision: expected significant digits from 1 to 17"):
            write_feature_log(tmp_path / "x.csv", observed.steps, labels, precision=precision)
    with pytest.raises(InputError, match=r"^\.: is a folder; expected a file name$"):
        write_feature_log(".", observed.steps, labels)
    assert not list(tmp_path.iterdir())
