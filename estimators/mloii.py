"""MLOII: a 50-tree random forest over per-goal distance, bearing and approach speed.

Every update step is classified on its own: the probabilities are the forest's class
probabilities (scikit-learn's `predict_proba` semantics), evaluated from the model file by
`testbed.forest.CompiledForest`. The features, per goal in the model's goal order, are
[d_a, bearing_a, v_a, d_b, ...] (see `testbed.training`).

`prepare(world)` loads the world's model from the cache (user_cache_dir("testbed")/models,
which honours XDG_CACHE_HOME, keyed by the world digest and the training parameters) or trains
it there on first use; `model_path` uses that file instead (or writes it, with `retrain`).
See docs/mloii.md.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.estimator import Context, Estimator
from testbed.features import Step
from testbed.hookspecs import RegisterEstimator, hookimpl
from testbed.model_cache import TrainingProgress, cache_dir, cached_or_trained, check_training_params
from testbed.training import (DEFAULT_OPERATORS, DEFAULT_RATE, DEFAULT_TREES, DEFAULT_TRIALS, feature_names,
                              step_features)
from testbed.world import misplaced_goal

if TYPE_CHECKING:
    from testbed.forest import ForestModel
    from testbed.world import World


def cache_path(world: World, *, trials: int, seed: int, n_estimators: int,
               operators: Sequence[str] = DEFAULT_OPERATORS) -> Path:
    """The cached model file of `world` for these training parameters."""
    from testbed import __version__
    from testbed.forest import FORMAT_VERSION

    # The software version is in the key: the operators that make the training data may drive
    # differently in another release, so its models are trained anew.
    # The digest hashes the sorted document, so the goal order, which the model's classes
    # follow, is in the key too.
    key = (f"v{FORMAT_VERSION}|{__version__}|{world.digest}|{','.join(world.goals)}|{trials}|{seed}|{n_estimators}|"
           f"{','.join(operators)}|{DEFAULT_RATE!r}")
    return cache_dir() / f"mloii-{world.name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"


@dataclass(frozen=True)
class TrainedGoals:
    """Where a model file's goals were when it was trained (`metadata.world`): `positions` by
    goal, None when the file records none; `world` names the model's world for messages."""

    where: str
    positions: dict[str, tuple[float, float]] | None
    world: str

    @classmethod
    def of(cls, model: ForestModel, where: str) -> "TrainedGoals":
        """Read from the model's metadata; InputError naming `where` when malformed."""
        from testbed.forest import metadata_number

        record = model.metadata.get("world")
        record = record if isinstance(record, dict) else {}
        name = record.get("name")
        world = f"the model's world {name}" if isinstance(name, str) and name else "the model"
        goals = record.get("goals")
        if goals is None:
            return cls(where, None, world)
        if not isinstance(goals, dict):
            raise InputError(f"{where}: metadata.world.goals: expected each goal's position, {{name: [x, y]}}")
        positions: dict[str, tuple[float, float]] = {}
        for goal, xy in goals.items():
            if not isinstance(xy, list) or len(xy) != 2:
                raise InputError(f"{where}: metadata.world.goals.{goal}: expected [x, y]")
            x, y = (metadata_number(where, f"metadata.world.goals.{goal}", v) for v in xy)
            positions[goal] = (x, y)
        return cls(where, positions, world)

    def check(self, goals: Mapping[str, tuple[float, float]], place: str) -> None:
        """InputError unless every goal of `goals` (from `place`) is within GOAL_TOLERANCE
        (testbed.world) of where the model was trained for it, whatever world that was."""
        if self.positions is None:
            raise InputError(f"{self.where}: metadata.world.goals: missing, so the model's goal positions "
                             f"cannot be checked against {place}")
        missing = [goal for goal in goals if goal not in self.positions]
        if missing:
            raise InputError(f"{self.where}: metadata.world.goals: no position for goal {', '.join(missing)}")
        goal = misplaced_goal(self.positions, goals)
        if goal is not None:
            (x, y), (mx, my) = goals[goal], self.positions[goal]
            raise InputError(f"{self.where}: metadata.world.goals: goal {goal} is at ({mx:.4g}, {my:.4g}) in "
                             f"{self.world}, ({x:.4g}, {y:.4g}) in {place}")


def accuracy_summary(model: ForestModel) -> str:
    """The model's two test accuracies, in words."""
    t = model.metadata.get("training", {})
    by_trial = t.get("test_accuracy_by_trial")
    by_trial_text = "n/a" if by_trial is None else f"{100 * by_trial:.1f} %"
    return (f"test accuracy {100 * t.get('test_accuracy_random_split', float('nan')):.1f} % "
            f"(random 70/30 split), {by_trial_text} (split by trial)")


def describe(model: ForestModel, path: Path) -> str:
    """One line: where the model is and its two test accuracies."""
    return f"model {path}: {accuracy_summary(model)}"


def train_world_model(world: World, *, trials: int, seed: int, n_estimators: int,
                      operators: Sequence[str] = DEFAULT_OPERATORS, quiet: bool = False) -> ForestModel:
    """Train the model of `world`, with progress bars on stderr unless `quiet`."""
    from testbed.training import train_model

    with TrainingProgress(quiet, f"mloii {world.name}") as progress:
        return train_model(world, trials=trials, operators=operators, seed=seed, n_estimators=n_estimators,
                           progress=progress)


class MLOII(Estimator):
    """Random forest over per-goal distance, bearing and approach speed (MLOII), trained per world."""

    uses_scan = False

    def __init__(self, trials: int = DEFAULT_TRIALS, seed: int = 0, n_estimators: int = DEFAULT_TREES):
        self.trials = trials
        self.seed = seed
        self.n_estimators = n_estimators

    def check_params(self) -> None:
        check_training_params(self)

    def prepare(self, world: World | None, *, model_path: str | Path | None = None, retrain: bool = False,
                quiet: bool = False) -> None:
        """Load the model (given file, or the world's cached one), training it when needed; a
        cached model for another goal order or layout is trained again, a given one refused."""
        from testbed.forest import check_model_for, load_model

        if world is None and model_path is None:
            raise InputError("needs a world (--world) or a model file (--model)")
        if world is None and retrain:
            raise InputError("--retrain trains in a world: give it with --world")

        def check(model: ForestModel) -> None:
            if model.metadata.get("estimator") != "mloii":
                raise InputError(f"{path}: metadata.estimator: expected 'mloii', got {model.metadata.get('estimator')!r}")
            goals = list(world.goals) if world is not None else model.classes  # a log's are checked in reset
            check_model_for(model, str(path), goals, feature_names(goals))
            if world is not None:
                TrainedGoals.of(model, str(path)).check(dict(world.goals), f"world {world.name}")

        if model_path is not None and not retrain:
            path = Path(model_path)
            model = load_model(path)
            check(model)
        else:
            assert world is not None  # no model file, or --retrain: both refused above without a world
            path = Path(model_path) if model_path is not None else cache_path(
                world, trials=self.trials, seed=self.seed, n_estimators=self.n_estimators)
            model = cached_or_trained(
                path, "mloii",
                lambda: train_world_model(world, trials=self.trials, seed=self.seed,
                                          n_estimators=self.n_estimators, quiet=quiet),
                accuracy_summary, retrain=retrain, quiet=quiet, check=check, cached=model_path is None)
        self._use(model, path, TrainedGoals.of(model, str(path)))

    def fit(self, X: np.ndarray, y: np.ndarray, goals: Sequence[str]) -> "MLOII":
        """Fit the forest on feature rows `X` (layout `feature_names(goals)`) labelled with goal
        indices `y`, in memory (`testbed train` is the full offline phase)."""
        from testbed.forest import export_forest
        from testbed.training import make_forest

        forest = make_forest(self.n_estimators, self.seed, n_jobs=1).fit(X, y)
        self._use(export_forest(forest, list(goals), feature_names(list(goals)), {"estimator": "mloii"}),
                  "<fitted in memory>")
        return self

    def _use(self, model: ForestModel, where, trained: TrainedGoals | None = None) -> None:
        """Evaluate `model` from now on; `trained` (a model file's) is checked in every reset."""
        from testbed.forest import CompiledForest

        self.model_path_ = where
        self.trained_goals_ = trained
        self.classes_ = model.classes
        self.forest_ = CompiledForest(model)

    def reset(self, goals: Sequence[str], context: Context) -> None:
        """Start a trial; InputError unless `goals` (and their places, when known) are the model's."""
        if not hasattr(self, "forest_"):
            raise RuntimeError("mloii: prepare() was not called (no model loaded)")
        goals = list(goals)
        if sorted(goals) != sorted(self.classes_):
            raise InputError(f"{self.model_path_}: metadata.classes: the model is for goals {', '.join(self.classes_)}, "
                             f"not {', '.join(goals)}")
        if self.trained_goals_ is not None and context.positions is not None:
            # without a world (a feature log), its goals as its poses place them
            place = f"world {context.world.name}" if context.world is not None else "this trial"
            self.trained_goals_.check(context.positions, place)
        # The model's goal order may differ from the trial's: features in the model's order,
        # probabilities back in the trial's.
        self.to_model_ = np.array([goals.index(g) for g in self.classes_])
        self.to_trial_ = np.array([self.classes_.index(g) for g in goals])
        self.identity_ = bool(np.array_equal(self.to_model_, np.arange(len(goals))))

    def update(self, step: Step) -> np.ndarray:
        x = step_features(step)
        if self.identity_:
            return self.forest_.predict_proba_row(x.ravel())
        return self.forest_.predict_proba_row(x[self.to_model_].ravel())[self.to_trial_]


@hookimpl
def register_estimators(register: RegisterEstimator) -> None:
    register("mloii", MLOII)
