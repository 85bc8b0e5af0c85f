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
import dataclasses
from collections import defaultdict
from typing import Any

from joblib import Parallel, delayed

from testbed.driving import simulate_trial
from testbed.world import load_world

SCENARIOS = ("scenario1", "scenario2", "scenario3", "scenario4")


def mloii_trial(world_name: str, planned: Any) -> tuple[str, int, str, int, float]:
    """Drive one of MLOII's training trials: (world, index, operator, back-ups, duration)."""
    driven = simulate_trial(load_world(world_name), planned.operator, planned.seed, lidar=False, start_pose=planned.start,
                            goal_sequence=(planned.goal,), trial_index=planned.index)
    return world_name, planned.index, planned.operator, driven.meta["backups"], driven.duration


def bayes_trial(planned: Any) -> tuple[str, int, str, int, float]:
    """Drive one of mloii-bayes's training trials, with its own switching rule, as training does."""
    world = load_world(planned.world)
    world = dataclasses.replace(world, task=dataclasses.replace(world.task, switch=planned.switch))
    driven = simulate_trial(world, planned.operator, planned.seed, lidar=False, start_pose=planned.start,
                            goal_sequence=planned.sequence, trial_index=planned.index)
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

        work = [delayed(mloii_trial)(name, planned) for name in SCENARIOS
                for planned in plan_training(load_world(name), maps_for(load_world(name)),
                                             args.trials or DEFAULT_TRIALS, DEFAULT_OPERATORS, 0)]
    else:
        from testbed import goal_training

        plan = goal_training.plan_goal_training(args.trials or goal_training.DEFAULT_TRIALS,
                                                goal_training.DEFAULT_OPERATORS, 0)
        work = [delayed(bayes_trial)(planned) for planned in plan]
    by_world: dict[str, list[tuple[str, int, str, int, float]]] = defaultdict(list)
    for row in Parallel(n_jobs=args.jobs)(work):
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
