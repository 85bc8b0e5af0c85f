"""Regenerate docs/examples/scenario1-example.csv: a synthetic drive through scenario1's task.

A unicycle steers at 10 Hz towards goal b, switches its intent to a once it has driven half
the straight-line distance to b (the world's task: switch 0.5), and stops at a. Features come
from the shared FeatureStage with the world's maps, so the log is what the runner would
export. Deterministic (seeded).

    python tools/make_example_feature_log.py [OUTPUT.csv]
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from testbed.featurelog import write_feature_log
from testbed.features import FeatureStage
from testbed.maps import maps_for
from testbed.world import load_world

RATE = 10.0
SPEED = 0.6
GAIN = 1.5
MAX_TURN = 0.8
REACHED = 0.6


def drive(seed: int = 1) -> tuple[list, list[str]]:
    """Steps and true goal names of one drive in scenario1."""
    world = load_world("scenario1")
    maps = maps_for(world)
    stage = FeatureStage(dict(world.goals), maps)
    rng = np.random.default_rng(seed)
    x, y, yaw = world.start.pose
    first, second = world.task.goals
    # Straight-line distance, so that only the path_length columns depend on the maps.
    switch_at = float(world.task.switch) * math.dist((x, y), world.goals[first])
    travelled, intent = 0.0, first
    steps, labels = [], []
    dt = 1.0 / RATE
    for tick in range(2000):
        gx, gy = world.goals[intent]
        error = (math.atan2(gy - y, gx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
        omega = max(-MAX_TURN, min(MAX_TURN, GAIN * error + rng.normal(0.0, 0.05)))
        v = SPEED * max(0.2, math.cos(error)) * (1.0 + rng.normal(0.0, 0.03))
        steps.append(stage.step(tick * dt, (x, y, yaw), (v * math.cos(yaw), v * math.sin(yaw), omega)))
        labels.append(intent)
        if intent == second and math.hypot(gx - x, gy - y) < REACHED:
            break
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + omega * dt
        travelled += v * dt
        if intent == first and travelled >= switch_at:
            intent = second
    return steps, labels


def main() -> None:
    """Write the example log (to OUTPUT.csv when given)."""
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent.parent / "docs/examples/scenario1-example.csv"
    steps, labels = drive()
    write_feature_log(out, steps, labels, precision=6)
    print(f"wrote {out}: {len(steps)} rows")


if __name__ == "__main__":
    main()
