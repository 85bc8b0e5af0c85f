"""Count the operators' back-ups in the learned estimators' training trials (docs/operators.md).

The training plans start the robot anywhere free, facing anywhere, so their trials meet
obstacles more often than the evaluation scenarios' fixed starts do. For MLOII's plan (its
`trials` per scenario, drawn by `testbed.training.plan_training`) and mloii-bayes's (its
`trials` per training world, by `testbed.goal_training.plan_goal_training`), this drives every
trial without the lidar and prints, per world, how many back up at all and twice or more
(`Trial.meta["backups"]`), and the trials that back up most.

    /work/venv/bin/python tools/training_backups.py [--estimator mloii|mloii-bayes] [--trials N]
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from typing import Any

from testbed.parallel import ordered_map
from testbed.world import load_world

SCENARIOS = ("scenario1", "scenario2", "scenario3", "scenario4")


def mloii_trial(world: Any, planned: Any) -> tuple[str, int, str, int, float]:
    """Drive one of MLOII's training trials: (world, index, operator, back-ups, duration)."""
    from testbed.training import drive_trial

    driven = drive_trial(world, planned)
    return world.name, planned.index, planned.operator, driven.meta["backups"], driven.duration


def bayes_trial(planned: Any) -> tuple[str, int, str, int, float]:
    """Drive one of mloii-bayes's training trials, as its training does."""
    from testbed.goal_training import drive_trial

    driven = drive_trial(load_world(planned.world), planned)
    return planned.world, planned.index, planned.operator, driven.meta["backups"], driven.duration


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--estimator", choices=("mloii", "mloii-bayes"), default="mloii-bayes")
    parser.add_argument("--trials", type=int, help="trials per world (default: the estimator's own)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    if args.estimator == "mloii":
        from testbed.maps import maps_for
        from testbed.training import DEFAULT_OPERATORS, DEFAULT_TRIALS, plan_training

        worlds = [load_world(name) for name in SCENARIOS]
        calls: list[tuple] = [(world, planned) for world in worlds for planned in
                              plan_training(world, maps_for(world), args.trials or DEFAULT_TRIALS, DEFAULT_OPERATORS, 0)]
        drive: Any = mloii_trial
    else:
        from testbed import goal_training

        calls = [(planned,) for planned in goal_training.plan_goal_training(
            args.trials or goal_training.DEFAULT_TRIALS, goal_training.DEFAULT_OPERATORS, 0)]
        drive = bayes_trial
    by_world: dict[str, list[tuple[str, int, str, int, float]]] = defaultdict(list)
    for row in ordered_map(drive, calls, args.jobs):
        by_world[row[0]].append(row)
    print(f"| {args.estimator}, seed 0 | trials | backing up | twice or more | most (trial, operator, times, s) |")
    print("|---|---|---|---|---|")
    for world, rows in by_world.items():
        worst = sorted((r for r in rows if r[3]), key=lambda r: -r[3])[:3]
        shown = "; ".join(f"{index} {operator} {times}x {seconds:.0f} s" for _, index, operator, times, seconds in worst)
        print(f"| {world} | {len(rows)} | {sum(r[3] > 0 for r in rows)} | {sum(r[3] >= 2 for r in rows)} | "
              f"{shown or '-'} |")


if __name__ == "__main__":
    main()
