"""Benchmark: one BOIR update with five goals, features included (budget: 50 us median).

Times, per update step, on scenario4 (five goals) at poses spread over the arena:
the shared FeatureStage (with the world's geodesic maps, and without), BOIR.update alone, and
the two together (the budgeted figure). For comparison it also times a plain-Python (math
module) version of the same feature computation, side by side in the same run.

    python tools/bench_boir.py [--updates N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Sequence

import numpy as np

from estimators.boir import BOIR
from testbed.estimator import Context
from testbed.features import FeatureStage, Step
from testbed.maps import WorldMaps, maps_for
from testbed.world import load_world

BUDGET_US = 50.0
ORIGINAL_S = (0.5, 0.9)  # the original system: a planner query per goal per update


def plain_python_step(goals: Sequence[tuple[float, float]], names: tuple[str, ...], maps: WorldMaps, t: float,
                      pose: tuple[float, float, float], velocity: tuple[float, float, float]) -> Step:
    """The feature stage written with the math module, for comparison only."""
    x, y, yaw = pose
    vx, vy = velocity[0], velocity[1]
    d, b, a, s = [], [], [], []
    for gx, gy in goals:
        dx, dy = gx - x, gy - y
        r = math.hypot(dx, dy)
        br = (math.atan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi
        d.append(r), b.append(br), a.append(abs(br)), s.append((dx * vx + dy * vy) / r if r > 0 else 0.0)
    return Step(t, names, np.array(d), np.array(b), np.array(a), np.array(s), maps.path_lengths(x, y),
                pose, velocity)


def interleaved_medians(variants: dict, arguments: list, repeat: int) -> dict[str, float]:
    """Median microseconds per call of each variant, timed round-robin (each variant once per
    argument in turn), so that load from other processes falls on all of them alike."""
    clock = time.perf_counter_ns
    times: dict[str, list[int]] = {label: [] for label in variants}
    for _ in range(repeat):
        for args in arguments:
            for label, (fn, adapt) in variants.items():
                call_args = adapt(args)
                t0 = clock()
                fn(*call_args)
                times[label].append(clock() - t0)
    return {label: statistics.median(ts) / 1000.0 for label, ts in times.items()}


def main() -> None:
    """Time every variant and print the medians against the budget."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=20000, help="timed updates per variant")
    args = parser.parse_args()

    world = load_world("scenario4")
    maps = maps_for(world)
    goals = dict(world.goals)
    rng = np.random.default_rng(0)
    (x0, y0), (x1, y1) = world.arena_min, world.arena_max
    poses = []
    while len(poses) < 1000:
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if maps.grid.is_free(x, y):
            poses.append(((float(x), float(y), float(rng.uniform(-math.pi, math.pi))),
                          (float(rng.normal(0, 0.5)), float(rng.normal(0, 0.5)), 0.1)))
    repeat = max(1, args.updates // len(poses))
    stage, bare = FeatureStage(goals, maps), FeatureStage(goals)
    boir = BOIR()
    boir.reset(tuple(goals), Context(positions=goals, world=world, maps=maps))
    steps = [(stage.step(0.0, p, v),) for p, v in poses]
    names, xy = tuple(goals), list(goals.values())

    def features_and_boir(p, v):
        return boir.update(stage.step(0.0, p, v))

    def plain_features_and_boir(p, v):
        return boir.update(plain_python_step(xy, names, maps, 0.0, p, v))

    same = lambda a: a  # noqa: E731
    step_for = {id(a): (s,) for a, (s,) in zip(poses, steps)}
    variants = {
        "FeatureStage.step (numpy, geodesic maps)": (stage.step, lambda a: (0.0, *a)),
        "FeatureStage.step (numpy, no maps)": (bare.step, lambda a: (0.0, *a)),
        "maps.path_lengths alone": (maps.path_lengths, lambda a: a[0][:2]),
        "plain-Python features (math, geodesic maps)":
            (lambda p, v: plain_python_step(xy, names, maps, 0.0, p, v), same),
        "BOIR.update alone": (boir.update, lambda a: step_for[id(a)]),
        "features + BOIR.update (budgeted)": (features_and_boir, same),
        "plain-Python features + BOIR.update": (plain_features_and_boir, same),
    }
    medians = interleaved_medians(variants, poses, repeat)
    rows = list(medians.items())
    print(f"scenario4, {len(goals)} goals, {repeat * len(poses)} updates per row, median per call "
          f"(rows timed round-robin)")
    for label, us in rows:
        print(f"  {label:<46} {us:7.2f} us")
    total = rows[5][1]
    print(f"budget {BUDGET_US:g} us: features + BOIR.update uses {total / BUDGET_US:.0%} of it "
          f"({'PASS' if total <= BUDGET_US else 'FAIL'})")
    print(f"numpy / plain-Python features: {rows[0][1] / rows[3][1]:.2f}")
    print(f"speed-up over the original 0.5-0.9 s per update: "
          f"{ORIGINAL_S[0] / (total * 1e-6):,.0f}x - {ORIGINAL_S[1] / (total * 1e-6):,.0f}x")


if __name__ == "__main__":
    main()
