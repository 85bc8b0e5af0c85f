"""MLOII's offline phase: drive training trials, label every update step, fit the forest.

As in the original work's offline phase, trials drive from randomised start poses and headings
to one randomly chosen goal, and every update step of the trial is labelled with that goal; here
the drivers are the synthetic operators (by default the profiles that also drive the evaluation
trials) and the world is the one the model is for, where the paper trained on one human
operator in two environments of its own (docs/mloii.md). Per goal, in the world's goal order, the features are the Euclidean distance, the signed
bearing and the approach speed: [d_a, bearing_a, v_a, d_b, ...].

Start poses: a world whose start has a jitter (the training worlds) draws from it
(`sim.sample_start`); a world with a fixed start (the evaluation scenarios) draws uniformly over
the free space from which every goal is reachable, with a uniform heading. Starts closer than
`training_plan.MIN_START_PATH` (geodesic) to the chosen goal are drawn again.

Seeds: training trial k of `--seed S` uses a seed hashed from ("training", S, k) with the top
bit of 32 set, so it lies in [2**31, 2**32); evaluation trials (`testbed.runner.trial_seed`) lie
in [0, 2**31). The two namespaces never meet, whatever the seeds asked for.

The data are balanced by downsampling every class to the smallest one, then split 70/30 at
random (the published protocol); the forest fitted on the 70 % is the model. Consecutive steps
of a trial are nearly identical, so a random split puts near-copies of test rows in the
training set: the test accuracy is also measured with a split by trial (no trial on both
sides), with a second forest fitted on the training trials only, to show that leakage.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.protocol import DEFAULT_RATE, PROTOCOL_OPERATORS
from testbed.training_plan import check_plan, jittered_start, namespace_seed, uniform_start

if TYPE_CHECKING:
    from sklearn.ensemble import RandomForestClassifier

    from testbed.features import Step
    from testbed.forest import ForestModel
    from testbed.maps import WorldMaps
    from testbed.trial import Trial
    from testbed.world import World

FEATURE_KINDS = ("distance", "bearing", "approach_speed")
DEFAULT_TREES = 50
# The published classifier's settings besides the number of trees and the seed.
FOREST_PARAMS = {"criterion": "gini", "max_features": "sqrt", "bootstrap": True}
DEFAULT_OPERATORS = PROTOCOL_OPERATORS
DEFAULT_TRIALS = 160
TEST_FRACTION = 0.3


def feature_names(goals: Sequence[str]) -> list[str]:
    """The feature layout: [a.distance, a.bearing, a.approach_speed, b.distance, ...]."""
    return [f"{g}.{kind}" for g in goals for kind in FEATURE_KINDS]


def step_features(step: Step) -> np.ndarray:
    """A step's features per goal (n_goals, 3), FEATURE_KINDS in columns; raveled, the row."""
    return np.column_stack((step.distance, step.bearing, step.approach_speed))


def feature_rows(steps: Sequence) -> np.ndarray:
    """Feature rows (n_steps, 3 * n_goals) of steps, in their goal order."""
    if not steps:
        return np.zeros((0, 0))
    return np.stack([step_features(s).ravel() for s in steps])


def training_seed(seed: int, index: int) -> int:
    """The simulation seed of training trial `index`: in [2**31, 2**32), never an evaluation seed."""
    return namespace_seed(f"training:{seed}:{index}")


@dataclass(frozen=True)
class TrainingTrial:
    """One training trial: who drives, from where, to which goal, with which seed."""

    index: int
    seed: int
    operator: str
    goal: str
    start: tuple[float, float, float]


def plan_training(world: World, maps: WorldMaps, trials: int, operators: Sequence[str],
                  seed: int) -> list[TrainingTrial]:
    """The training trials: operators in turn, goals in shuffled rounds (each goal equally often
    up to one round), start poses as the module docstring says."""
    check_plan(trials, operators, seed)
    goals = list(world.goals)
    order_rng = np.random.default_rng(training_seed(seed, -1))
    rounds = [order_rng.permutation(len(goals)) for _ in range(-(-trials // len(goals)))]
    picks = np.concatenate(rounds)[:trials]
    jitter = any(v != 0.0 for v in world.start.jitter)
    plan = []
    for k in range(trials):
        s = training_seed(seed, k)
        rng = np.random.default_rng(s)
        g = int(picks[k])
        start = jittered_start(world, maps, g, rng) if jitter else uniform_start(world, maps, g, rng)
        plan.append(TrainingTrial(k, s, operators[k % len(operators)], goals[g], start))
    return plan


def drive_trial(world: World, trial: TrainingTrial) -> Trial:
    """Drive one planned training trial (no lidar) to its goal."""
    from testbed.driving import simulate_trial

    return simulate_trial(world, trial.operator, trial.seed, lidar=False, start_pose=trial.start,
                          goal_sequence=(trial.goal,), trial_index=trial.index)


def drive(world: World, trial: TrainingTrial, rate: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Drive one training trial: its feature rows, their labels (the goal's index) and the
    simulated duration."""
    from testbed.maps import maps_for
    from testbed.observe import observe

    driven = drive_trial(world, trial)
    obs = observe(driven, maps_for(world), rate)
    X = feature_rows(obs.steps)
    y = np.full(len(X), list(world.goals).index(trial.goal), dtype=np.int64)
    return X, y, driven.duration


@dataclass
class TrainingData:
    """Every labelled step of the training trials, with the trial each came from."""

    X: np.ndarray
    y: np.ndarray
    trial: np.ndarray
    simulated_seconds: float
    plan: list[TrainingTrial] = field(default_factory=list)


def generate(world: World, plan: list[TrainingTrial], *, rate: float = DEFAULT_RATE, n_jobs: int = 1,
             progress: Callable[[int], None] | None = None) -> TrainingData:
    """Drive every planned trial (in parallel with joblib unless n_jobs is 1; -1: all cores)."""
    from testbed.maps import maps_for
    from testbed.parallel import ordered_map

    maps_for(world)  # build and cache the maps once, before the workers need them
    results = []
    for r in ordered_map(drive, ((world, t, rate) for t in plan), n_jobs):
        results.append(r)
        if progress:
            progress(1)
    X = np.concatenate([r[0] for r in results]) if results else np.zeros((0, 3 * len(world.goals)))
    y = np.concatenate([r[1] for r in results]) if results else np.zeros(0, dtype=np.int64)
    trial = np.concatenate([np.full(len(r[1]), t.index) for r, t in zip(results, plan)])
    return TrainingData(X, y, trial, float(sum(r[2] for r in results)), plan)


def balance(y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices (sorted) keeping an equal number of rows of every class: the smallest class's count."""
    classes, counts = np.unique(y, return_counts=True)
    keep = [rng.choice(np.flatnonzero(y == c), size=counts.min(), replace=False) for c in classes]
    return np.sort(np.concatenate(keep))


def make_forest(n_estimators: int, seed: int, n_jobs: int) -> RandomForestClassifier:
    """The published classifier (FOREST_PARAMS: gini, sqrt max features, bootstrap), seeded."""
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(n_estimators=n_estimators, random_state=seed, n_jobs=n_jobs, **FOREST_PARAMS)


@dataclass
class FitResult:
    """The fitted forest (on the random 70 %) and what the training run measured."""

    forest: Any
    summary: dict[str, Any]


def fit(data: TrainingData, n_goals: int, *, n_estimators: int = DEFAULT_TREES, seed: int = 0,
        n_jobs: int = 1) -> FitResult:
    """Balance, split 70/30 at random and by trial, fit, and measure both test accuracies."""
    from sklearn.model_selection import train_test_split

    present = np.unique(data.y)
    if len(present) != n_goals:
        raise InputError(f"the {len(data.plan)} training trials reached only {len(present)} of {n_goals} goals; "
                         "use more trials")
    rng = np.random.default_rng(training_seed(seed, -2))
    kept = balance(data.y, rng)
    X, y, groups = data.X[kept], data.y[kept], data.trial[kept]
    split_seed = int(rng.integers(2**31))
    X_train, X_test, y_train, y_test = train_test_split(
        X, y, test_size=TEST_FRACTION, random_state=split_seed, stratify=y)
    started = time.perf_counter()
    forest = make_forest(n_estimators, seed, n_jobs).fit(X_train, y_train)
    fit_seconds = time.perf_counter() - started
    random_accuracy = float(forest.score(X_test, y_test))

    # By trial: every trial wholly on one side, test trials drawn per goal so both sides see every goal.
    test_trials: list[np.integer] = []
    for c in range(n_goals):
        trials_c = np.unique(groups[y == c])
        n_test = int(round(TEST_FRACTION * len(trials_c)))
        if len(trials_c) >= 2:
            test_trials.extend(rng.choice(trials_c, size=max(1, min(n_test, len(trials_c) - 1)), replace=False))
    by_trial_accuracy = None
    if test_trials:
        on_test = np.isin(groups, test_trials)
        check = make_forest(n_estimators, seed, n_jobs).fit(X[~on_test], y[~on_test])
        by_trial_accuracy = float(check.score(X[on_test], y[on_test]))
    summary = {
        "trials": len(data.plan),
        "operators": sorted({t.operator for t in data.plan}),
        "rows": int(len(data.y)),
        "rows_per_goal": np.bincount(data.y, minlength=n_goals).tolist(),
        "rows_balanced": int(len(y)),
        "rows_train": int(len(y_train)),
        "rows_test": int(len(y_test)),
        "simulated_seconds": round(data.simulated_seconds, 3),
        "test_accuracy_random_split": random_accuracy,
        "test_accuracy_by_trial": by_trial_accuracy,
        "fit_seconds": round(fit_seconds, 3),
    }
    return FitResult(forest, summary)


def world_metadata(world: World) -> dict:
    """What an MLOII model records of the world it was trained in (`metadata.world`): its name,
    digest and goal positions, which `MLOII.prepare` checks against the world it runs in."""
    return {"name": world.name, "digest": world.digest, "goals": {g: list(xy) for g, xy in world.goals.items()}}


def train_model(world: World, *, trials: int = DEFAULT_TRIALS, operators: Sequence[str] = DEFAULT_OPERATORS,
                seed: int = 0, rate: float = DEFAULT_RATE, n_estimators: int = DEFAULT_TREES, n_jobs: int = -1,
                progress: Callable[[str, int, int], None] | None = None) -> ForestModel:
    """The whole offline phase for `world`: plan, drive, fit; returns a `ForestModel` whose
    metadata records the world, the goals, the feature layout, the data and the accuracies.

    `progress(stage, done, total)` is called as trials finish ("drive") and around the fits ("fit").
    """
    import sklearn

    from testbed import __version__
    from testbed.forest import export_forest
    from testbed.maps import maps_for

    started = time.perf_counter()
    maps = maps_for(world)
    plan = plan_training(world, maps, trials, list(operators), seed)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress:
            progress("drive", done[0], len(plan))

    if progress:
        progress("drive", 0, len(plan))
    data = generate(world, plan, rate=rate, n_jobs=n_jobs, progress=tick)
    drive_seconds = time.perf_counter() - started
    if progress:
        progress("fit", 0, 1)
    result = fit(data, len(world.goals), n_estimators=n_estimators, seed=seed, n_jobs=n_jobs)
    if progress:
        progress("fit", 1, 1)
    goals = list(world.goals)
    metadata = {
        "estimator": "mloii",
        "world": world_metadata(world),
        "training": {
            **result.summary,
            "seed": seed,
            "rate": rate,
            "n_estimators": n_estimators,
            "forest": {**FOREST_PARAMS, "random_state": seed},
            "seed_namespace": "training:{seed}:{index} hashed, in [2**31, 2**32)",
            "drive_seconds": round(drive_seconds, 3),
            "total_seconds": round(time.perf_counter() - started, 3),
        },
        "sklearn_version": sklearn.__version__,
        "testbed_version": __version__,
    }
    return export_forest(result.forest, goals, feature_names(goals), metadata)
