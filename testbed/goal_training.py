"""The offline phase of `mloii-bayes`: drive trials in the training worlds only, fit one
per-goal forest, then fit the filter's parameters on predictions for trials it did not see.

Trials: in each training world (`TRAINING_WORLDS`), operators p1-p4 in turn drive from a start
drawn from the world's start and jitter (`training_plan.jittered_start`: at least MIN_START_PATH of
path from the first goal) through a task drawn per trial: one goal (40 %), or two (35 %) or
three (25 %) distinct goals, the intent moving on when a goal is reached (half of the
multi-goal trials) or once a fraction uniform in [0.3, 0.7] of the path is covered. Every
update step gives one row per goal (`testbed.goal_features`), labelled 1 for the goal intended
at that step and 0 for the others.

Seeds: trial k of world W with `--seed S` uses a seed hashed from ("mloii-bayes", S, W, k) with
the top bit of 32 set, in [2**31, 2**32): never an evaluation seed (`testbed.runner.trial_seed`,
below 2**31).

Fitting: a binary random forest on every row (`make_goal_forest`). The filter (see
`estimators.mloii_bayes`) has four parameters: the weight `alpha` of the forest's log-odds,
`path_weight` per metre of path length, `angle_weight` per radian of angle and the switching
probability `switch_prob` (at most MAX_SWITCH_PROB). They are fitted by minimising the
filter's log-loss on out-of-fold scores: the trials are split in two by operator
(`out_of_fold_halves`: p1 and p3 against p2 and p4 by default), a forest fitted on each half
scores the other, so every score is for drivers that forest never saw, and Nelder-Mead searches
the four parameters. The model
is then the forest fitted on every trial. Nothing from the evaluation worlds is used.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.metrics import CLIP
from testbed.protocol import DEFAULT_RATE, PROTOCOL_OPERATORS

if TYPE_CHECKING:
    from sklearn.ensemble import RandomForestClassifier

    from testbed.forest import ForestModel
    from testbed.maps import WorldMaps
    from testbed.trial import Trial
    from testbed.world import World

TRAINING_WORLDS = ("training1", "training2", "training3")
DEFAULT_OPERATORS = PROTOCOL_OPERATORS
DEFAULT_TRIALS = 300
DEFAULT_TREES = 25
SEQUENCE_LENGTHS = (1, 2, 3)
SEQUENCE_WEIGHTS = (0.40, 0.35, 0.25)
SCORE_CLIP = 1e-3
# Leaves of at least 5 rows, depth 16: bigger forests (40-50 trees, depth 20-24) did no better on the tuning seed.
FOREST_PARAMS = {"criterion": "gini", "max_features": "sqrt", "min_samples_leaf": 5, "max_depth": 16}
# Above 1/2 the transition would keep less of the belief on a goal than it moves to another
# with two goals: it would push the belief away from what the evidence said.
MAX_SWITCH_PROB = 0.5
FILTER_START = {"alpha": 0.5, "path_weight": 0.02, "angle_weight": 0.1, "switch_prob": 0.2}


def goal_training_seed(seed: int, world: str, index: int) -> int:
    """The simulation seed of training trial `index` in `world`: in [2**31, 2**32)."""
    from testbed.training_plan import namespace_seed

    return namespace_seed(f"mloii-bayes:{seed}:{world}:{index}")


@dataclass(frozen=True)
class GoalTrial:
    """One training trial: where, who, with which seed, from where, which goals, how they switch."""

    world: str
    index: int
    seed: int
    operator: str
    start: tuple[float, float, float]
    sequence: tuple[str, ...]
    switch: str | float


def plan_goal_training(trials: int, operators: Sequence[str], seed: int,
                       worlds: Sequence[str] = TRAINING_WORLDS) -> list[GoalTrial]:
    """`trials` trials per training world, as the module docstring says."""
    from testbed.maps import maps_for
    from testbed.training_plan import check_plan, jittered_start
    from testbed.world import load_world

    check_plan(trials, operators, seed)
    plan = []
    for name in worlds:
        world = load_world(name)
        maps = maps_for(world)
        goals = list(world.goals)
        for k in range(trials):
            s = goal_training_seed(seed, world.name, k)
            rng = np.random.default_rng(s)
            length = min(len(goals), int(rng.choice(SEQUENCE_LENGTHS, p=SEQUENCE_WEIGHTS)))
            sequence = tuple(goals[int(i)] for i in rng.choice(len(goals), size=length, replace=False))
            switch: str | float = "reach" if rng.random() < 0.5 else float(rng.uniform(0.3, 0.7))
            start = jittered_start(world, maps, goals.index(sequence[0]), rng)
            plan.append(GoalTrial(world.name, k, s, operators[k % len(operators)], start, sequence, switch))
    return plan


def out_of_fold_halves(plan: Sequence[GoalTrial]) -> list[list[int]]:
    """The plan's trial positions in the filter fit's two halves: by operator, those at even and
    at odd places in order of first appearance (p1 and p3, p2 and p4 for p1-p4), so that each
    half's forest scores drivers it never saw; with a single operator (as with one trial per
    world, which the first operator drives), alternately in plan order."""
    operators = list(dict.fromkeys(t.operator for t in plan))
    side = [operators.index(t.operator) % 2 if len(operators) > 1 else i % 2 for i, t in enumerate(plan)]
    return [[i for i, s in enumerate(side) if s == half] for half in (0, 1)]


def trial_rows(trial: Trial, maps: WorldMaps, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The per-goal rows (steps, n_goals, n_features) of a driven trial and the intended goal
    index of each step, exactly as the estimator computes them online."""
    from testbed.goal_features import GoalFeatures
    from testbed.observe import observe

    obs = observe(trial, maps, rate)
    features = GoalFeatures()
    features.reset(list(trial.goals), dict(trial.goals), maps)
    rows = np.stack([features.rows(step) for step in obs.steps]).astype(np.float32)
    return rows, obs.labels.astype(np.int64)


def drive_trial(world: World, item: GoalTrial) -> Trial:
    """Drive one planned training trial in its `world` (loaded), with the trial's own
    switching rule and no lidar."""
    from testbed.driving import simulate_trial

    world = dataclasses.replace(world, task=dataclasses.replace(world.task, switch=item.switch))
    return simulate_trial(world, item.operator, item.seed, lidar=False, start_pose=item.start,
                          goal_sequence=item.sequence, trial_index=item.index)


def drive(item: GoalTrial, rate: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Drive one training trial: its rows, its labels and the simulated duration."""
    from testbed.maps import maps_for
    from testbed.world import load_world

    world = load_world(item.world)
    driven = drive_trial(world, item)
    rows, labels = trial_rows(driven, maps_for(world), rate)
    return rows, labels, driven.duration


def generate(plan: list[GoalTrial], *, rate: float = DEFAULT_RATE, n_jobs: int = -1,
             progress: Callable[[int, int], None] | None = None) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Drive every planned trial, in parallel with joblib unless n_jobs is 1."""
    from testbed.parallel import ordered_map

    results = []
    for result in ordered_map(drive, ((item, rate) for item in plan), n_jobs):
        results.append(result)
        if progress:
            progress(len(results), len(plan))
    return results


def flatten(trials: Sequence[tuple[np.ndarray, np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray]:
    """All rows of some trials (n_rows, n_features) with their 0/1 labels."""
    X = np.concatenate([rows.reshape(-1, rows.shape[2]) for rows, _, _ in trials])
    y = np.concatenate([(labels[:, None] == np.arange(rows.shape[1])[None, :]).ravel()
                        for rows, labels, _ in trials]).astype(np.int64)
    return X, y


def make_goal_forest(n_estimators: int, seed: int, n_jobs: int) -> RandomForestClassifier:
    """The per-goal forest: bootstrapped trees with FOREST_PARAMS."""
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(n_estimators=n_estimators, bootstrap=True, random_state=seed, n_jobs=n_jobs,
                                  **FOREST_PARAMS)


def log_odds(scores: np.ndarray) -> np.ndarray:
    """log(s / (1 - s)) of forest scores clipped to [SCORE_CLIP, 1 - SCORE_CLIP]."""
    s = np.clip(scores, SCORE_CLIP, 1.0 - SCORE_CLIP)
    return np.log(s / (1.0 - s))


def filtered_log_loss(params: dict[str, float], groups: list[dict[str, np.ndarray]]) -> float:
    """Mean over trials of the filter's mean -log10 p(intended goal), every trial of a group
    (same goal count, padded to the same length) filtered at once: the online filter
    (`intent_filter.update`) in arrays, without its branches for infinite log-likelihoods (every
    goal of the training worlds is reachable) and underflowing products; the tests check that
    the two agree on a trial."""
    losses = []
    for g in groups:
        z, P, A, labels, valid = g["z"], g["P"], g["A"], g["labels"], g["valid"]
        n_trials, n_steps, n = z.shape
        log_l = params["alpha"] * z - params["path_weight"] * P - params["angle_weight"] * A
        belief = np.full((n_trials, n), 1.0 / n)
        D = params["switch_prob"]
        move = D / (n - 1) if n > 1 else 0.0
        loss = np.zeros(n_trials)
        for t in range(n_steps):
            if n > 1:
                belief = (1.0 - D - move) * belief + move * belief.sum(axis=1, keepdims=True)
            w = belief * np.exp(log_l[:, t] - log_l[:, t].max(axis=1, keepdims=True))
            belief = w / w.sum(axis=1, keepdims=True)
            p = np.take_along_axis(belief, labels[:, t:t + 1], axis=1)[:, 0]
            loss += np.where(valid[:, t], -np.log10(np.clip(p, CLIP, 1.0)), 0.0)
        losses.append(loss / valid.sum(axis=1))
    return float(np.concatenate(losses).mean())


def filter_groups(trials: Sequence[tuple[np.ndarray, np.ndarray, float]], scores: Sequence[np.ndarray]) -> list[dict]:
    """Trials grouped by goal count and padded, with their log-odds, path lengths and angles."""
    from testbed.goal_features import FEATURES

    iP, iA = FEATURES.index("path_length"), FEATURES.index("angle")
    by_n: dict[int, list[int]] = {}
    for i, (rows, _, _) in enumerate(trials):
        by_n.setdefault(rows.shape[1], []).append(i)
    groups = []
    for n, members in sorted(by_n.items()):
        steps = max(len(trials[i][1]) for i in members)
        shape = (len(members), steps, n)
        g = {"z": np.zeros(shape), "P": np.zeros(shape), "A": np.zeros(shape),
             "labels": np.zeros(shape[:2], dtype=np.int64), "valid": np.zeros(shape[:2], dtype=bool)}
        for j, i in enumerate(members):
            rows, labels, _ = trials[i]
            m = len(labels)
            g["z"][j, :m] = log_odds(scores[i])
            g["P"][j, :m] = rows[:, :, iP]
            g["A"][j, :m] = rows[:, :, iA]
            g["labels"][j, :m] = labels
            g["valid"][j, :m] = True
        groups.append(g)
    return groups


def fit_filter(groups: list[dict]) -> tuple[dict[str, float], float]:
    """The filter parameters minimising `filtered_log_loss` (Nelder-Mead over log weights and
    the logit of switch_prob / MAX_SWITCH_PROB), and that loss."""
    from scipy.optimize import minimize

    def unpack(theta: np.ndarray) -> dict[str, float]:
        return {"alpha": math.exp(theta[0]), "path_weight": math.exp(theta[1]),
                "angle_weight": math.exp(theta[2]), "switch_prob": MAX_SWITCH_PROB / (1.0 + math.exp(-theta[3]))}

    s = FILTER_START
    x0 = np.array([math.log(s["alpha"]), math.log(s["path_weight"]), math.log(s["angle_weight"]),
                   math.log(s["switch_prob"] / (MAX_SWITCH_PROB - s["switch_prob"]))])
    result = minimize(lambda theta: filtered_log_loss(unpack(theta), groups), x0, method="Nelder-Mead",
                      options={"maxiter": 200, "xatol": 0.01, "fatol": 1e-5})
    return unpack(result.x), float(result.fun)


def train_goal_model(*, trials: int = DEFAULT_TRIALS, operators: Sequence[str] = DEFAULT_OPERATORS,
                     seed: int = 0, rate: float = DEFAULT_RATE, n_estimators: int = DEFAULT_TREES, n_jobs: int = -1,
                     worlds: Sequence[str] = TRAINING_WORLDS,
                     progress: Callable[[str, int, int], None] | None = None) -> ForestModel:
    """The whole offline phase: plan, drive, fit the forest and the filter; returns a
    `ForestModel` (classes "other", "goal") whose metadata holds the filter parameters, the
    training worlds and what the fit measured."""
    import sklearn

    from testbed import __version__
    from testbed.forest import export_forest
    from testbed.goal_features import FEATURES
    from testbed.world import load_world

    started = time.perf_counter()
    plan = plan_goal_training(trials, list(operators), seed, worlds)
    halves = out_of_fold_halves(plan)
    if not all(halves):
        raise InputError("the filter is fitted on half of the training trials as scored by a forest fitted on the "
                         "other half, and one trial cannot be split; use more trials or training worlds")
    data = generate(plan, rate=rate, n_jobs=n_jobs,
                    progress=(lambda done, total: progress("drive", done, total)) if progress else None)
    drive_seconds = time.perf_counter() - started
    # Fitting progress in halves of the data: one per half's forest, two for the final one.
    if progress:
        progress("fit", 0, 4)
    scores: list[np.ndarray] = [np.empty(0)] * len(data)
    for k, held_out in enumerate(halves):
        fitted_on = halves[1 - k]
        X, y = flatten([data[i] for i in fitted_on])
        forest = make_goal_forest(n_estimators, seed, n_jobs).fit(X, y)
        for i in held_out:
            rows = data[i][0]
            scores[i] = _goal_scores(forest, rows.reshape(-1, rows.shape[2])).reshape(rows.shape[:2])
        if progress:
            progress("fit", k + 1, 4)
    params, loss = fit_filter(filter_groups(data, scores))
    X, y = flatten(data)
    forest = make_goal_forest(n_estimators, seed, n_jobs).fit(X, y)
    if progress:
        progress("fit", 4, 4)
    metadata = {
        "estimator": "mloii-bayes",
        "filter": {**params, "score_clip": SCORE_CLIP},
        "training": {
            "worlds": {name: load_world(name).digest for name in worlds},
            "trials_per_world": trials,
            "trials": len(plan),
            "operators": list(operators),
            "seed": seed,
            "seed_namespace": "mloii-bayes:{seed}:{world}:{index} hashed, in [2**31, 2**32)",
            "rate": rate,
            "n_estimators": n_estimators,
            "forest": FOREST_PARAMS,
            "rows": int(len(y)),
            "steps": int(sum(len(labels) for _, labels, _ in data)),
            "simulated_seconds": round(float(sum(d for _, _, d in data)), 3),
            "out_of_fold_filter_log_loss": loss,
            "drive_seconds": round(drive_seconds, 3),
            "total_seconds": round(time.perf_counter() - started, 3),
        },
        "sklearn_version": sklearn.__version__,
        "testbed_version": __version__,
    }
    return export_forest(forest, ["other", "goal"], list(FEATURES), metadata)


def _goal_scores(forest, X: np.ndarray) -> np.ndarray:
    """P(goal) of each row from a fitted binary forest."""
    proba = forest.predict_proba(X)
    return proba[:, list(forest.classes_).index(1)] if 1 in forest.classes_ else np.zeros(len(X))


def describe_goal_model(model: ForestModel, path: Any) -> str:
    """One line: where the model is, what it was trained on and its filter parameters."""
    return f"model {path}: {goal_model_summary(model)}"


def goal_model_summary(model: ForestModel) -> str:
    """What the model was trained on and its filter parameters, in words."""
    t, f = model.metadata.get("training", {}), model.metadata.get("filter", {})
    worlds = ", ".join(t.get("worlds", {}))
    return (f"{t.get('trials', '?')} trials in {worlds}; filter alpha {f.get('alpha', float('nan')):.3f}, "
            f"path weight {f.get('path_weight', float('nan')):.4f}/m, angle weight {f.get('angle_weight', float('nan')):.3f}/rad, "
            f"switch probability {f.get('switch_prob', float('nan')):.3f}; out-of-fold log-loss "
            f"{t.get('out_of_fold_filter_log_loss', float('nan')):.3f}")
