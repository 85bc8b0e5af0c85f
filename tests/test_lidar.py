"""The lidar: geometry, ranges against known obstacles, REP 117 infinities, seeded noise, rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed import lidar as L
from testbed.lidar import LidarConfig
from testbed.sim import CONTROL_DT, Simulation
from testbed.world import parse_world

EXACT = LidarConfig(noise=0.0)


def world(obstacles=(), walls=False, size=40.0):
    return parse_world({"name": "t", "arena": {"min": [-size, -size], "max": [size, size], "walls": walls},
                        "obstacles": list(obstacles), "goals": {"a": [1, 0], "b": [0, 1]},
                        "start": {"pose": [0, 0, 0]}}, "test world")


def beam_of(angle: float) -> int:
    return int(round((angle - L.ANGLE_MIN) / L.ANGLE_INCREMENT))


def sensor_x(sim: Simulation) -> float:
    """World x of the sensor origin for a robot at the origin facing +x."""
    return sim.pose[0] + L.LASER_OFFSET[0]


def test_geometry_follows_the_laserscan_convention():
    assert L.BEAMS == 720 <= L.MAX_RAYS_PER_BATCH
    assert L.ANGLE_MIN == pytest.approx(-3 * math.pi / 4)
    assert L.ANGLE_INCREMENT == pytest.approx(math.radians(270) / 720)
    assert L.ANGLE_MAX == pytest.approx(L.ANGLE_MIN + 719 * L.ANGLE_INCREMENT)
    assert (L.RANGE_MIN, L.RANGE_MAX) == (0.1, 30.0)
    # mounted above the chassis top (0.405 m) at 0.5 m over the ground
    from testbed.robot import BASE_LINK_HEIGHT, CHASSIS_TOP
    assert L.LASER_OFFSET[2] + BASE_LINK_HEIGHT == pytest.approx(0.5)
    assert L.LASER_OFFSET[2] + BASE_LINK_HEIGHT > CHASSIS_TOP + 0.05
    with Simulation(world(), lidar=EXACT) as sim:
        g = sim.lidar.geometry()
        assert g["frame_id"] == "base_laser" and g["scan_time"] == pytest.approx(0.1)
        assert g["angle_max"] == L.ANGLE_MAX and g["offset"] == list(L.LASER_OFFSET)


@pytest.mark.parametrize("distance", [1.0, 3.7, 12.5])
def test_wall_at_a_known_distance_reads_within_1_cm(distance):
    wall_x = 0.2206 + distance  # wall face `distance` ahead of the sensor when the robot is at the origin
    box = {"type": "box", "center": [wall_x + 0.5, 0.0], "size": [1.0, 40.0], "height": 2.0}
    with Simulation(world([box]), lidar=EXACT) as sim:
        sim.reset((0.0, 0.0, 0.0))
        scan = sim.scan()
        d = wall_x - sensor_x(sim)
        assert scan[beam_of(0.0)] == pytest.approx(d, abs=0.01)
        # every forward beam sees the plane face at d / cos(angle)
        for angle in np.radians([-40, -25, -10, 10, 25, 40]):
            assert scan[beam_of(angle)] == pytest.approx(d / math.cos(L.ANGLE_MIN + beam_of(angle) * L.ANGLE_INCREMENT),
                                                         abs=0.01)
        # nothing behind the robot in an open world: +inf (REP 117)
        assert np.isposinf(scan[0]) and np.isposinf(scan[-1])


def test_rays_start_at_the_sensor_origin_of_the_current_pose():
    # The rays are given in Bullet's base frame (the merged base's centre of mass, 7 mm ahead
    # of base_footprint and 0.16 m up): a wall reads its distance from the sensor's actual
    # origin within 0.1 mm, and the beams sweep 0.5 m above the ground (not at the centre of
    # mass's height, nor above 0.5 m).
    wall = {"type": "box", "center": [6.0, 0.0], "size": [1.0, 40.0], "height": 2.0}
    low = {"type": "box", "center": [0.0, 4.0], "size": [2.0, 1.0], "height": 0.45}
    high = {"type": "box", "center": [0.0, -4.0], "size": [2.0, 1.0], "height": 0.55}
    with Simulation(world([wall, low, high]), lidar=EXACT) as sim:
        sim.reset((0.0, 0.0, 0.0))
        for _ in range(30):  # moving on: cast from the pose at the lidar tick
            sim.command(0.8, 0.0)
            sim.step()
        assert sim.scan_due()
        r = sim.robot
        qx, qy, qz, qw = r.orientation
        ex = (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + qw * qz), 2 * (qx * qz - qw * qy))
        ez = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
        ox, _, oz = sim.lidar.origin
        origin_x = r.position[0] + ox * ex[0] + oz * ez[0]
        scan = sim.scan()
        assert scan[beam_of(0.0)] == pytest.approx(5.5 - origin_x, abs=1e-4)
        assert np.isposinf(scan[beam_of(math.pi / 2)])  # the 0.45 m box is below the beams
        assert np.isfinite(scan[beam_of(-math.pi / 2)])  # the 0.55 m one is not


def test_rotated_box_and_cylinder_read_their_geometric_distance():
    box = {"type": "box", "center": [4.0, 0.0], "size": [1.0, 1.0], "yaw": math.pi / 4}  # corner points at the robot
    cyl = {"type": "cylinder", "center": [0.2206, 5.0], "radius": 0.5}  # straight left of the sensor
    with Simulation(world([box, cyl]), lidar=EXACT) as sim:
        sim.reset((0.0, 0.0, 0.0))
        scan = sim.scan()
        x = sensor_x(sim)
        assert scan[beam_of(0.0)] == pytest.approx(4.0 - math.sqrt(0.5) - x, abs=0.01)
        assert scan[beam_of(math.pi / 2)] == pytest.approx(5.0 - 0.5 - sim.pose[1], abs=0.01)


def test_scan_follows_the_robot_pose():
    box = {"type": "box", "center": [0.0, 6.0], "size": [8.0, 1.0]}
    with Simulation(world([box]), lidar=EXACT) as sim:
        sim.reset((0.0, 0.0, math.pi / 2))  # facing the wall
        ahead = sim.scan()[beam_of(0.0)]
        assert ahead == pytest.approx(5.5 - sim.pose[1] - L.LASER_OFFSET[0], abs=0.01)


def test_open_world_reads_inf_and_walls_close_it():
    with Simulation(world(), lidar=EXACT) as sim:
        assert np.isposinf(sim.scan()).all()  # neither the ground nor the robot itself is ever hit
    with Simulation(world(walls=True, size=10.0), lidar=EXACT) as sim:
        scan = sim.scan()
        assert np.isfinite(scan).all() and scan.max() < 10 * math.sqrt(2) + 0.5


def test_noise_is_seeded_gaussian_and_reading_scans_changes_nothing():
    box = {"type": "box", "center": [5.5, 0.0], "size": [1.0, 40.0]}
    exact = Simulation(world([box]), lidar=EXACT)
    noisy = Simulation(world([box]), seed=4, lidar=LidarConfig(noise=0.01))
    again = Simulation(world([box]), seed=4, lidar=LidarConfig(noise=0.01))
    other = Simulation(world([box]), seed=5, lidar=LidarConfig(noise=0.01))
    try:
        for sim in (exact, noisy, again, other):
            sim.reset((0.0, 0.0, 0.0))
        seen = np.isfinite(exact.scan())
        err = noisy.scan()[seen] - exact.scan()[seen]
        assert err.std() == pytest.approx(0.01, rel=0.2) and abs(err.mean()) < 0.003
        for _ in range(10):  # `again` skips these scans: later scans must still match
            noisy.step()
            again.step()
            other.step()
            if noisy.scan_due():
                noisy.scan()
        assert np.array_equal(noisy.scan(), again.scan())
        assert not np.array_equal(noisy.scan(), other.scan())
        assert not noisy.scan().flags.writeable
    finally:
        for sim in (exact, noisy, again, other):
            sim.close()


def test_rate_sets_the_scan_ticks():
    with Simulation(world(), lidar=LidarConfig(rate=10.0, noise=0.0)) as sim:
        due = []
        for _ in range(20):
            sim.step()
            due.append(sim.scan_due())
            assert sim.scan_tick == sim.tick - sim.tick % 5
        assert sim.scan_every == 5 and due == [(t + 1) % 5 == 0 for t in range(20)]
    with Simulation(world(), lidar=LidarConfig(rate=25.0)) as sim:
        assert sim.scan_every == 2 and sim.scan_every * CONTROL_DT == pytest.approx(0.04)
    with pytest.raises(ValueError, match="rate"):
        Simulation(world(), lidar=LidarConfig(rate=7.0))
    with pytest.raises(ValueError):
        LidarConfig(noise=-1.0)


def test_no_lidar():
    with Simulation(world(), lidar=None) as sim:
        sim.step()
        assert sim.lidar is None and not sim.scan_due()
        with pytest.raises(RuntimeError):
            sim.scan()


def test_urdf_obstacles_are_placed_scaled_and_seen():
    cube = {"type": "urdf", "path": "cube.urdf", "pose": [4.0, 0.0, 0.0], "scale": 2.0}  # pybullet_data, 1 m cube
    with Simulation(world([cube]), lidar=EXACT) as sim:
        sim.reset((0.0, 0.0, 0.0))
        assert sim.scan()[beam_of(0.0)] == pytest.approx(3.0 - sensor_x(sim), abs=0.01)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, -5.5, 2.3), (-6.0, 6.5, -0.7)])
def test_arena_walls_read_like_the_same_walls_as_obstacles(pose):
    """The lidar intersects the arena walls in closed form; the same walls built as ordinary
    box obstacles, which Bullet's rays hit, read the same ranges."""
    size, t, h = 8.0, 0.2, 1.0
    boxes = [{"type": "box", "center": c, "size": s, "height": h} for c, s in (
        ([0.0, -size - t / 2], [2 * size + 2 * t, t]), ([0.0, size + t / 2], [2 * size + 2 * t, t]),
        ([-size - t / 2, 0.0], [t, 2 * size + 2 * t]), ([size + t / 2, 0.0], [t, 2 * size + 2 * t]))]
    inner = [{"type": "cylinder", "center": [2.0, 3.0], "radius": 0.5}, {"type": "box", "center": [-3, -2], "size": [1, 2]}]
    with Simulation(world(inner, walls=True, size=size), lidar=EXACT) as a, \
            Simulation(world(inner + boxes, walls=False, size=size + 1.0), lidar=EXACT) as b:
        a.reset(pose)
        b.reset(pose)
        assert a.pose == b.pose
        ra, rb = a.scan(), b.scan()
    assert np.isfinite(ra).all() and np.array_equal(np.isfinite(ra), np.isfinite(rb))
    assert np.max(np.abs(ra - rb)) < 1e-6


@pytest.mark.parametrize("path, why", [("no/such/model.urdf", "no such file beside the world file, as given or in "
                                                              "pybullet_data"), ("/tmp", "a folder, not a file")])
def test_a_missing_urdf_or_a_folder_names_the_field_and_where_it_was_looked_for(path, why):
    """PyBullet aborts the whole process, without a word, when asked to load a folder; a missing
    file said "not a file", not where it was looked for."""
    from testbed.errors import InputError

    bad = {"type": "urdf", "path": path, "pose": [4.0, 0.0, 0.0]}
    with pytest.raises(InputError) as err:
        Simulation(world([bad]))
    assert str(err.value).endswith(f"obstacles[0].path: cannot load URDF {path!r}: {why}")


def test_an_empty_urdf_is_one_line_and_pybullets_chatter_stays_off_stdout(tmp_path):
    """PyBullet printed "Error: InMemoryFile::~InMemoryFileIO ..." on stdout when it freed the
    empty file, after our one-line error."""
    import subprocess
    import sys

    (tmp_path / "empty.urdf").write_text("")
    (tmp_path / "w.yaml").write_text(
        "name: w\narena: {min: [0, 0], max: [10, 10]}\nobstacles:\n  - {type: urdf, path: empty.urdf, pose: [5, 5, 0]}\n"
        "goals: {a: [1, 1], b: [8, 8]}\nstart: {pose: [2, 8, 0]}\ntask: {goals: [a]}\n")
    r = subprocess.run([sys.executable, "-m", "testbed", "show", "--world", "w.yaml", "--out", "w.png"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == ("testbed: error: w.yaml: obstacles[0].path: cannot load URDF 'empty.urdf': PyBullet cannot "
                        "read it as a URDF\n")
