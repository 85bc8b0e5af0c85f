"""Simulation speed and physics-step accuracy, measured side by side (docs/benchmarks.md).

Drives the same 60 s scripted drive (varied v and omega, arcs, spins in place, a stop) with
the 1/240 s physics step and with the default step (PHYSICS_DT), each with the lidar at
10 Hz and without it, and prints the real-time factor of each run (simulated time over
wall-clock time, and over process CPU time, on one core) and how far the default-step
trajectory strays from the 1/240 s one. It also times the scans of one drive side by side: the
lidar's rays given in the robot base's frame (`Lidar.cast`, what the simulation does) against
the same rays carried into the world in numpy first (the former method), in the bench world
without its walls, and checks that both read the same ranges; and it times the physics ticks of the drive side by side with the ground
plane built as a fixed multibody (as before) and as a fixed rigid body (what the simulation
does), checking that the robot's poses are bit-identical. Usage:

    python tools/bench_sim.py [--duration 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from contextlib import contextmanager
from typing import Iterator

import numpy as np
import pybullet as p

import testbed.sim
from testbed.lidar import BEAMS, RANGE_MAX, RANGE_MIN, LidarConfig
from testbed.robot import OBSTACLE_GROUP
from testbed.sim import CONTROL_DT, PHYSICS_DT, Simulation
from testbed.world import World, parse_world

REFERENCE_DT = 1.0 / 240.0
COMMAND_EVERY = 5
"""Ticks between commands (10 Hz, like a joystick)."""


def bench_world() -> World:
    """A 60 m walled arena with a ring of boxes and cylinders for the lidar to see."""
    obstacles = []
    for i in range(12):
        a = 2 * math.pi * i / 12
        x, y = 22 * math.cos(a), 22 * math.sin(a)
        if i % 3:
            obstacles.append({"type": "box", "center": [x, y], "size": [2.0, 0.6], "yaw": a})
        else:
            obstacles.append({"type": "cylinder", "center": [x, y], "radius": 0.6})
    return parse_world({"name": "bench", "arena": {"min": [-30, -30], "max": [30, 30], "walls": True},
                        "obstacles": obstacles, "goals": {"a": [5, 0], "b": [0, 5]},
                        "start": {"pose": [0, 0, 0]}}, "bench world")


def script(t: float) -> tuple[float, float]:
    """The scripted twist at time t: arcs of varying speed and curvature, two spins, a stop."""
    if 20.0 <= t < 22.0:
        return 0.0, 1.5
    if 45.0 <= t < 47.5:
        return 0.0, -1.2
    if 30.0 <= t < 31.0:
        return 0.0, 0.0
    v = 0.55 + 0.4 * math.sin(2 * math.pi * t / 17.0)
    w = 0.9 * math.sin(2 * math.pi * t / 11.0) + 0.5 * math.sin(2 * math.pi * t / 4.3)
    return v, w


def drive(world: World, physics_dt: float, lidar: bool, duration: float) -> tuple[np.ndarray, float, float]:
    """Poses (N, 3) of one scripted drive, and its wall and CPU seconds (stepping only)."""
    with Simulation(world, seed=0, lidar=LidarConfig() if lidar else None, physics_dt=physics_dt) as sim:
        sim.reset((0.0, 0.0, 0.0))
        poses = [sim.pose]
        wall, cpu = time.perf_counter(), time.process_time()
        for tick in range(int(round(duration / CONTROL_DT))):
            if tick % COMMAND_EVERY == 0:
                sim.command(*script(tick * CONTROL_DT))
            sim.step()
            poses.append(sim.pose)
            if lidar and sim.scan_due():
                sim.scan()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return np.array(poses), wall, cpu


def world_frame_cast(sim: Simulation) -> np.ndarray:
    """The former scan, for comparison: the base_laser rays carried into the world in numpy
    with the base pose, one rayTestBatch without a parent body, results read per tuple."""
    lidar, robot = sim.lidar, sim.robot
    x, y, z, w = robot.orientation
    ex = np.array((1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)))
    ey = np.array((2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)))
    ez = np.array((2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)))
    ox, oy, oz = lidar.origin
    start = np.array(robot.position) + ox * ex + oy * ey + oz * ez
    ends = start + RANGE_MAX * lidar.directions[:, :1] * ex + RANGE_MAX * lidar.directions[:, 1:2] * ey
    hits = p.rayTestBatch(np.tile(start, (BEAMS, 1)), ends, collisionFilterMask=OBSTACLE_GROUP, numThreads=1,
                          physicsClientId=lidar.client)
    ranges = np.array([h[2] if h[0] >= 0 else np.inf for h in hits]) * RANGE_MAX
    ranges[ranges < RANGE_MIN] = -np.inf
    return ranges


def scan_costs(world: World, duration: float, repeat: int) -> tuple[float, float, float, int]:
    """CPU microseconds per scan, world-frame rays vs sensor-frame rays (best of `repeat`
    alternating runs at every lidar tick of the drive), the largest range difference between
    the two (m) and the number of scans compared."""
    with Simulation(world, seed=0, lidar=LidarConfig(noise=0.0)) as sim:
        sim.reset((0.0, 0.0, 0.0))
        old, new, gap, scans = [], [], 0.0, 0
        for tick in range(int(round(duration / CONTROL_DT))):
            if tick % COMMAND_EVERY == 0:
                sim.command(*script(tick * CONTROL_DT))
            sim.step()
            if not sim.scan_due():
                continue
            a, b = world_frame_cast(sim), sim.lidar.cast()
            hit = np.isfinite(a)
            if not (np.array_equal(hit, np.isfinite(b)) and np.array_equal(a[~hit], b[~hit])):
                raise AssertionError(f"tick {tick}: the two ray frames disagree on which beams hit")
            gap, scans = max(gap, float(np.abs(a[hit] - b[hit]).max(initial=0.0))), scans + 1
            for cast, times in ((world_frame_cast, old), (lambda s: s.lidar.cast(), new)):
                best = math.inf
                for _ in range(repeat):
                    t = time.process_time()
                    cast(sim)
                    best = min(best, time.process_time() - t)
                times.append(best)
    return 1e6 * float(np.mean(old)), 1e6 * float(np.mean(new)), gap, scans


class _MultibodyOnly:
    """pybullet, except that createMultiBody ignores useMaximalCoordinates."""

    def __getattr__(self, name: str):
        return getattr(p, name)

    @staticmethod
    def createMultiBody(*args, **kwargs):  # noqa: N802 (pybullet's name)
        kwargs.pop("useMaximalCoordinates", None)
        return p.createMultiBody(*args, **kwargs)


@contextmanager
def multibody_plane() -> Iterator[None]:
    """Simulations built inside get the ground plane as a fixed multibody (the former build)."""
    testbed.sim.p = _MultibodyOnly()
    try:
        yield
    finally:
        testbed.sim.p = p


def tick_costs(world: World, duration: float, repeat: int) -> tuple[float, float, bool]:
    """CPU microseconds per control tick without lidar (best of `repeat` alternating drives)
    with the ground plane as a fixed multibody and as a fixed rigid body, and whether the two
    drives gave bit-identical poses."""
    with multibody_plane():
        before = Simulation(world, seed=0, lidar=None)
    now = Simulation(world, seed=0, lidar=None)
    best, poses = {}, {}
    try:
        for _ in range(repeat):
            for name, sim in (("before", before), ("now", now)):
                sim.reset((0.0, 0.0, 0.0))
                run = []
                t = time.process_time()
                for tick in range(int(round(duration / CONTROL_DT))):
                    if tick % COMMAND_EVERY == 0:
                        sim.command(*script(tick * CONTROL_DT))
                    sim.step()
                    run.append(sim.pose)
                t = time.process_time() - t
                best[name], poses[name] = min(best.get(name, math.inf), t), run
    finally:
        before.close()
        now.close()
    ticks = int(round(duration / CONTROL_DT))
    return 1e6 * best["before"] / ticks, 1e6 * best["now"] / ticks, poses["before"] == poses["now"]


def main() -> None:
    """Run every measurement and print it."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3, help="timing runs per case (the best is kept)")
    args = ap.parse_args()
    world = bench_world()
    cases = [(REFERENCE_DT, True), (PHYSICS_DT, True), (REFERENCE_DT, False), (PHYSICS_DT, False)]
    rows, poses = [], {}
    for dt, lidar in cases:
        best_wall, best_cpu = math.inf, math.inf
        for _ in range(args.repeat):
            traj, wall, cpu = drive(world, dt, lidar, args.duration)
            best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
        poses[(dt, lidar)] = traj
        rows.append((dt, lidar, args.duration / best_wall, args.duration / best_cpu))
    print(f"{args.duration:g} s scripted drive, control tick {CONTROL_DT:g} s, best of {args.repeat}")
    print(f"{'physics step':>14} {'lidar':>9} {'x real time (wall)':>19} {'(CPU)':>7}")
    for dt, lidar, rtf_wall, rtf_cpu in rows:
        print(f"{'1/%d s' % round(1 / dt):>14} {'10 Hz' if lidar else 'off':>9} {rtf_wall:19.0f} {rtf_cpu:7.0f}")
    ref, got = poses[(REFERENCE_DT, True)], poses[(PHYSICS_DT, True)]
    gap = np.hypot(*(got[:, :2] - ref[:, :2]).T)
    dyaw = np.abs(np.angle(np.exp(1j * (got[:, 2] - ref[:, 2]))))
    travelled = np.hypot(*np.diff(ref[:, :2], axis=0).T).sum()
    print(f"speed-up of 1/{round(1 / PHYSICS_DT)} s over 1/240 s with lidar: {rows[1][2] / rows[0][2]:.1f}x (wall)")
    print(f"trajectory 1/{round(1 / PHYSICS_DT)} s vs 1/240 s over {travelled:.1f} m driven: max position gap "
          f"{100 * gap.max():.1f} cm (final {100 * gap[-1]:.1f} cm), max heading gap {math.degrees(dyaw.max()):.2f} deg")
    # Without the walls: the lidar intersects them itself, in closed form (Lidar.cast), where the
    # former method cast them as meshes; the comparison is of the two ways to give the rays.
    old, new, diff, scans = scan_costs(dataclasses.replace(world, walls=False), args.duration, args.repeat)
    print(f"one scan (720 rays, CPU, mean over the {scans} scans of the drive, best of {args.repeat} each): rays in "
          f"the world frame {old:.0f} us, in the sensor frame {new:.0f} us ({old / new:.2f}x); "
          f"ranges agree within {diff:.1e} m")
    before, now, same = tick_costs(world, args.duration, args.repeat)
    print(f"one control tick without lidar (CPU, best of {args.repeat}): ground plane as a fixed multibody "
          f"{before:.1f} us, as a fixed rigid body {now:.1f} us ({before / now:.2f}x); poses "
          f"{'bit-identical' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
