"""Benchmark MLOII's online inference against scikit-learn, side by side in one run.

Trains a forest for a world with the training pipeline (`--trials` trials), then times on the
steps of one evaluation trial of that world:

* single row: scikit-learn `predict_proba` on one row (the forest's default n_jobs) vs
  `CompiledForest.predict_proba_row`, and vs a whole `MLOII.update(step)` (features included);
* batch: `predict_proba` on the whole trial vs `CompiledForest.predict_proba` (and on 5,000
  training rows, for scale).

Calls are interleaved in rounds and the medians compared, so load from other processes hits
both sides alike. Usage: python tools/bench_mloii.py [--world scenario1] [--trials N (default: the training default)] [--rounds N]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Collection

import numpy as np

from testbed.training import DEFAULT_TRIALS


def per_call(fn: Callable[[Any], object], args: Collection[Any], repeat: int) -> float:
    """Median seconds per call of fn over `args`, `repeat` passes."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        for a in args:
            fn(a)
        times.append((time.perf_counter() - started) / len(args))
    return statistics.median(times)


def main() -> None:
    """Train the forest, time both sides on one evaluation trial and print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="scenario1")
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()

    from estimators.mloii import MLOII
    from testbed.driving import simulate_trial
    from testbed.estimator import Context
    from testbed.forest import CompiledForest, export_forest, save_model
    from testbed.maps import maps_for
    from testbed.observe import observe
    from testbed.runner import trial_seed
    from testbed.training import feature_names, feature_rows, fit, generate, plan_training, world_metadata
    from testbed.world import load_world

    world = load_world(args.world)
    maps = maps_for(world)
    goals = list(world.goals)
    started = time.perf_counter()
    data = generate(world, plan_training(world, maps, args.trials, ["p1", "p2", "p3", "p4"], 0), n_jobs=2)
    result = fit(data, len(goals), seed=0, n_jobs=2)
    forest = result.forest
    forest.set_params(n_jobs=None)  # scikit-learn's default for prediction
    print(f"trained on {args.trials} trials of {world.name} in {time.perf_counter() - started:.1f} s")
    model = export_forest(forest, goals, feature_names(goals), {"estimator": "mloii", "world": world_metadata(world)})
    compiled = CompiledForest(model)
    nodes = int(model.tree_offsets[-1])
    print(f"forest: {model.n_trees} trees, {nodes} nodes, deepest {max(e.tree_.max_depth for e in forest.estimators_)} levels")

    trial = simulate_trial(world, "p1", trial_seed(0, "p1", 0), lidar=False)
    steps = observe(trial, maps).steps
    X = feature_rows(steps)
    print(f"evaluation trial: {len(steps)} steps")
    assert np.abs(compiled.predict_proba(X) - forest.predict_proba(X)).max() <= 1e-12

    with tempfile.TemporaryDirectory() as tmp:
        estimator = MLOII()
        estimator.prepare(world, model_path=save_model(model, Path(tmp) / "bench.npz"), quiet=True)
    estimator.reset(goals, Context(positions=dict(world.goals), world=world, maps=maps))

    rows = [x.reshape(1, -1) for x in X[:100]]
    sk_row, our_row, our_update = [], [], []
    sk_batch, our_batch, sk_big, our_big = [], [], [], []
    big = data.X[:5000]
    for _ in range(args.rounds):
        sk_row.append(per_call(forest.predict_proba, rows[:20], 1))
        our_row.append(per_call(compiled.predict_proba_row, X[:100], 3))
        our_update.append(per_call(estimator.update, steps[:100], 3))
        sk_batch.append(per_call(forest.predict_proba, [X], 1))
        our_batch.append(per_call(compiled.predict_proba, [X], 1))
        sk_big.append(per_call(forest.predict_proba, [big], 1))
        our_big.append(per_call(compiled.predict_proba, [big], 1))
    m = {k: statistics.median(v) for k, v in
         dict(sk_row=sk_row, our_row=our_row, our_update=our_update, sk_batch=sk_batch, our_batch=our_batch,
              sk_big=sk_big, our_big=our_big).items()}
    print(f"single row: scikit-learn predict_proba {m['sk_row'] * 1e3:.3f} ms, "
          f"CompiledForest {m['our_row'] * 1e6:.1f} us -> ratio {m['sk_row'] / m['our_row']:.1f}x")
    print(f"one MLOII update (features + forest): {m['our_update'] * 1e6:.1f} us -> ratio {m['sk_row'] / m['our_update']:.1f}x")
    print(f"batch of {len(X)} rows (one trial): scikit-learn {m['sk_batch'] * 1e3:.2f} ms, "
          f"CompiledForest {m['our_batch'] * 1e3:.2f} ms -> ratio {m['sk_batch'] / m['our_batch']:.2f}x")
    print(f"batch of {len(big)} training rows: scikit-learn {m['sk_big'] * 1e3:.2f} ms, "
          f"CompiledForest {m['our_big'] * 1e3:.2f} ms -> ratio {m['sk_big'] / m['our_big']:.2f}x")


if __name__ == "__main__":
    main()
