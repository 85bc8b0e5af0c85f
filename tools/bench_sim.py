"""Simulation speed and physics-step accuracy, measured side by side (docs/benchmarks.md).

Drives the same 60 s scripted drive (varied v and omega, arcs, spins in place, a stop) with
the 1/240 s physics step and with the default step (PHYSICS_DT), each with the lidar at
10 Hz and without it, and prints the real-time factor of each run (simulated time over
wall-clock time, and over process CPU time, on one core) and how far the default-step
trajectory strays from the 1/240 s one. Usage:

    python tools/bench_sim.py [--duration 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from testbed.lidar import LidarConfig
from testbed.sim import CONTROL_DT, PHYSICS_DT, Simulation
from testbed.world import parse_world

REFERENCE_DT = 1.0 / 240.0
COMMAND_EVERY = 5
"""Ticks between commands (10 Hz, like a joystick)."""


def bench_world():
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


def drive(world, physics_dt: float, lidar: bool, duration: float) -> tuple[np.ndarray, float, float]:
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


def main() -> None:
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


if __name__ == "__main__":
    main()
