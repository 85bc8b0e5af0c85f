"""Benchmark: one mloii-bayes online update (budget: under 100 us), side by side with BOIR.

For 3, 4 and 5 goals (scenario1, unseen4, scenario4) it drives one trial, then replays its
update steps through the estimators several times, timing every `update` call round-robin so
that load from other processes falls on all alike. The mloii-bayes figure is the whole update:
the per-goal feature rows, the forest over all goals in one call and the filter. It also times
the three parts on their own. The model is the cached one (trained on first use); `--trials` and `--trees` time a smaller one.

Shared machines slow down as a whole for seconds at a time (BOIR then takes twice as long as
well), so the whole measurement is repeated in rounds and each figure is the fastest round's
median, as `timeit` advises; the ratio to BOIR, taken within that round, is the cost with
the machine's speed divided out. The slowest round's mloii-bayes median is printed too.

    python tools/bench_mloii_bayes.py [--passes N] [--rounds N] [--trials N] [--trees N]
"""

from __future__ import annotations

import argparse
import statistics
import time


from estimators.boir import BOIR
from estimators.mloii_bayes import MLOIIBayes
from testbed.driving import simulate_trial
from testbed.estimator import Context
from testbed.goal_training import DEFAULT_TREES, DEFAULT_TRIALS
from testbed.maps import maps_for
from testbed.observe import observe
from testbed.world import load_world

BUDGET_US = 100.0
WORLDS = ("scenario1", "unseen4", "scenario4")


def timed_passes(estimators: dict, steps: list, goals: list, context: Context, passes: int) -> dict[str, float]:
    """Median microseconds per update of each estimator over `passes` replays of `steps`."""
    clock = time.perf_counter_ns
    times: dict[str, list[int]] = {name: [] for name in estimators}
    for _ in range(passes):
        for est in estimators.values():
            est.reset(goals, context)
        for step in steps:
            for name, est in estimators.items():
                t0 = clock()
                est.update(step)
                times[name].append(clock() - t0)
    return {name: statistics.median(ts) / 1000.0 for name, ts in times.items()}


def part_medians(est: MLOIIBayes, steps: list, goals: list, context: Context) -> dict[str, float]:
    """Median microseconds of the feature rows, the forest call and the filter, one at a time."""
    clock = time.perf_counter_ns
    est.reset(goals, context)
    rows, forest, filt = [], [], []
    for step in steps:
        t0 = clock()
        r = est.features_.rows(step)
        t1 = clock()
        scores = est.forest_.predict_proba(r)[:, est._goal_column]
        t2 = clock()
        est.weigh(scores, step)
        t3 = clock()
        rows.append(t1 - t0), forest.append(t2 - t1), filt.append(t3 - t2)
    return {k: statistics.median(v) / 1000.0 for k, v in (("rows", rows), ("forest", forest), ("filter", filt))}


def main() -> None:
    """Time the updates of every world in rounds and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=5, help="replays of each trial's steps")
    parser.add_argument("--rounds", type=int, default=5, help="repeats of the whole measurement")
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help="the model's training trials per world")
    parser.add_argument("--trees", type=int, default=DEFAULT_TREES, help="the model's trees")
    args = parser.parse_args()
    bayes = MLOIIBayes(trials=args.trials, n_estimators=args.trees)
    bayes.prepare(None, quiet=True)
    print(f"model: {bayes.model_path_} ({bayes.forest_.n_trees} trees)")
    cases = {}
    for name in WORLDS:
        world = load_world(name)
        maps = maps_for(world)
        trial = simulate_trial(world, "p1", 1, lidar=False)
        goals = list(trial.goals)
        cases[name] = (observe(trial, maps, 10.0).steps, goals,
                       Context(positions=dict(trial.goals), world=world, maps=maps))
    rounds: dict[str, list[tuple[dict, dict]]] = {name: [] for name in WORLDS}
    for _ in range(args.rounds):
        for name, (steps, goals, context) in cases.items():
            medians = timed_passes({"mloii-bayes": bayes, "boir": BOIR()}, steps, goals, context, args.passes)
            rounds[name].append((medians, part_medians(bayes, steps, goals, context)))
    print(f"{'world':10} {'goals':>5} {'steps':>6} {'mloii-bayes us':>15} {'boir us':>8} {'x boir':>7} "
          f"{'rows us':>8} {'forest us':>10} {'filter us':>10} {'slowest us':>11} {'budget / mloii-bayes':>21}")
    for name, results in rounds.items():
        steps, goals, _ = cases[name]
        medians = min((res[0] for res in results), key=lambda m: m["mloii-bayes"])
        slowest = max(res[0]["mloii-bayes"] for res in results)
        best = {part: min(res[1][part] for res in results) for part in ("rows", "forest", "filter")}
        print(f"{name:10} {len(goals):5d} {len(steps):6d} {medians['mloii-bayes']:15.1f} {medians['boir']:8.1f} "
              f"{medians['mloii-bayes'] / medians['boir']:6.1f}x "
              f"{best['rows']:8.1f} {best['forest']:10.1f} {best['filter']:10.1f} {slowest:11.1f} "
              f"{BUDGET_US / medians['mloii-bayes']:20.2f}x")


if __name__ == "__main__":
    main()
