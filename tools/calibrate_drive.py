"""Calibrate the effective track width W of the skid-steer controller (docs/simulation.md).

Drives steady (v, omega) pairs on flat open ground with the geometric track, measures the
settled body twist, fits W so the measured yaw rates match the commands (least squares),
then drives the pairs again with the fitted W and prints the errors. Usage:

    python tools/calibrate_drive.py [--physics-dt 0.02]
"""

from __future__ import annotations

import argparse

import numpy as np

from testbed.robot import WHEEL_Y
from testbed.sim import PHYSICS_DT, Simulation, settled_twist
from testbed.world import World, parse_world

PAIRS = [(0.5, 0.0), (1.0, 0.0), (0.5, 0.5), (0.3, -1.0), (0.0, 1.0), (0.8, 0.4), (0.0, -2.0), (1.0, 1.0),
         (0.48, 0.25), (0.2, 0.6)]
DRIVE_TIME, SETTLED_AFTER = 6.0, 3.0


def open_ground() -> World:
    """A large world without walls or obstacles (the ground plane is unbounded)."""
    return parse_world({"name": "open", "arena": {"min": [-40, -40], "max": [40, 40], "walls": False},
                        "goals": {"a": [1, 0], "b": [0, 1]}, "start": {"pose": [0, 0, 0]}}, "open ground")


def measure(track: float, physics_dt: float) -> np.ndarray:
    """The settled twist (v, omega) of each of PAIRS, driven with the controller's track set to `track`."""
    with Simulation(open_ground(), lidar=None, physics_dt=physics_dt) as sim:
        sim.controller.track = track
        return np.array([settled_twist(sim, v, w, DRIVE_TIME, SETTLED_AFTER) for v, w in PAIRS])


def main() -> None:
    """Fit the effective track and print the errors left with it."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--physics-dt", type=float, default=PHYSICS_DT)
    args = ap.parse_args()
    cmd = np.array(PAIRS)
    geometric = 2 * WHEEL_Y
    raw = measure(geometric, args.physics_dt)
    turning = cmd[:, 1] != 0
    # with track W the yaw rate is ~ omega_cmd * W / W_eff: fit W_eff over the turning pairs
    ratio = (raw[turning, 1] @ cmd[turning, 1]) / (cmd[turning, 1] @ cmd[turning, 1])
    fitted = geometric / ratio
    print(f"physics dt {args.physics_dt:.5f} s; geometric track {geometric:.4f} m; yaw-rate ratio with it "
          f"{ratio:.4f}; fitted effective track W = {fitted:.4f} m")
    got = measure(fitted, args.physics_dt)
    print(f"{'v cmd':>6} {'w cmd':>6} | {'v meas':>7} {'w meas':>7} | {'v err %':>7} {'w err %':>7}")
    worst = 0.0
    for (v, w), (vm, wm) in zip(PAIRS, got):
        ev = 100 * (vm - v) / v if v else float("nan")
        ew = 100 * (wm - w) / w if w else float("nan")
        worst = max(worst, abs(ev) if v else 0, abs(ew) if w else 0)
        print(f"{v:6.2f} {w:6.2f} | {vm:7.4f} {wm:7.4f} | {ev:7.2f} {ew:7.2f}")
    print(f"worst relative error {worst:.2f} %")


if __name__ == "__main__":
    main()
