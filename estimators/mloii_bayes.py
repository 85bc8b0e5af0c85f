"""mloii-bayes: one forest scores every goal from that goal's own features; a recursive filter
with BOIR's transition model accumulates the scores over time.

Each update: the per-goal rows of `testbed.goal_features` go through the forest in one call,
giving s_g = P(g is intended | g's features). The filter predicts with BOIR's transition
(switching probability D) and weighs with

    log L_g = alpha * log(s_g / (1 - s_g)) - path_weight * P_g - angle_weight * A_g

(s clipped to [score_clip, 1 - score_clip], P_g the path length in metres, A_g the angle in
radians), then normalises. alpha, path_weight, angle_weight and D are fitted in training on
out-of-fold scores (`testbed.goal_training`), so the same model and filter serve any number of
goals in any layout. The model is trained in the training worlds only, never in the world it
runs in. See docs/estimators.md.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.estimator import Context, Estimator
from testbed.features import Step
from testbed.goal_training import DEFAULT_TREES, DEFAULT_TRIALS, MAX_SWITCH_PROB
from testbed.hookspecs import RegisterEstimator, hookimpl
from testbed.intent_filter import update as filter_update

if TYPE_CHECKING:
    from testbed.forest import ForestModel
    from testbed.world import World

FILTER_KEYS = ("alpha", "path_weight", "angle_weight", "switch_prob", "score_clip")
# The smallest score clip: at 0 a score of 0 has no log-odds, and below about 1e-16 1 - score_clip
# rounds to 1, so a score of 1 divides by zero.
MIN_SCORE_CLIP = 1e-15


def cache_path(*, trials: int, seed: int, n_estimators: int, operators: Sequence[str] | None = None) -> Path:
    """The cached model for these training parameters (user_cache_dir("testbed")/models)."""
    from testbed.model_cache import cache_dir
    from testbed import __version__
    from testbed.forest import FORMAT_VERSION
    from testbed.goal_features import FEATURES
    from testbed.goal_training import DEFAULT_OPERATORS, DEFAULT_RATE, FOREST_PARAMS, TRAINING_WORLDS
    from testbed.world import load_world

    digests = ",".join(load_world(w).digest for w in TRAINING_WORLDS)
    key = (f"v{FORMAT_VERSION}|{__version__}|{digests}|{trials}|{seed}|{n_estimators}|{sorted(FOREST_PARAMS.items())}|"
           f"{','.join(operators or DEFAULT_OPERATORS)}|{DEFAULT_RATE!r}|{','.join(FEATURES)}")
    return cache_dir() / f"mloii-bayes-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"


def check_goal_model(model: ForestModel, where: str) -> dict[str, float]:
    """The model must be an mloii-bayes model with this feature layout and a valid filter;
    returns the filter parameters."""
    from testbed.forest import metadata_number
    from testbed.goal_features import FEATURES

    meta = model.metadata
    if meta.get("estimator") != "mloii-bayes":
        raise InputError(f"{where}: metadata.estimator: expected 'mloii-bayes', got {meta.get('estimator')!r}")
    if model.classes != ["other", "goal"]:
        raise InputError(f"{where}: metadata.classes: expected ['other', 'goal'], got {model.classes}")
    if list(meta["features"]) != list(FEATURES):
        raise InputError(f"{where}: metadata.features: not this testbed's per-goal feature layout")
    params = meta.get("filter")
    if not isinstance(params, dict):
        raise InputError(f"{where}: metadata.filter: expected an object with {', '.join(FILTER_KEYS)}")
    values = {key: metadata_number(where, f"metadata.filter.{key}", params.get(key), minimum=0.0)
              for key in FILTER_KEYS}
    # Training fits both > 0; a path weight of 0 would weigh an unreachable goal's infinite path
    # length as 0 * inf.
    if not values["path_weight"] > 0.0:
        raise InputError(f"{where}: metadata.filter.path_weight: expected a number > 0, got {params['path_weight']!r}")
    if not 0.0 < values["switch_prob"] <= MAX_SWITCH_PROB:
        raise InputError(f"{where}: metadata.filter.switch_prob: expected a number in (0, {MAX_SWITCH_PROB}], "
                         f"got {params['switch_prob']!r}")
    if not MIN_SCORE_CLIP <= values["score_clip"] < 0.5:
        raise InputError(f"{where}: metadata.filter.score_clip: expected a number in [{MIN_SCORE_CLIP:g}, 0.5), "
                         f"got {params['score_clip']!r}")
    return values


def train_bayes_model(*, trials: int, seed: int, n_estimators: int, operators: Sequence[str] | None = None,
                      quiet: bool = False) -> ForestModel:
    """Train the model in the training worlds, with progress bars on stderr unless `quiet`."""
    from testbed.model_cache import TrainingProgress
    from testbed.goal_training import DEFAULT_OPERATORS, train_goal_model

    with TrainingProgress(quiet, "mloii-bayes") as progress:
        return train_goal_model(trials=trials, seed=seed, n_estimators=n_estimators,
                                operators=operators or DEFAULT_OPERATORS, progress=progress)


class MLOIIBayes(Estimator):
    """Per-goal random forest scores fed to a recursive Bayesian filter; any goal count, any layout."""

    uses_scan = False

    def __init__(self, trials: int = DEFAULT_TRIALS, seed: int = 0, n_estimators: int = DEFAULT_TREES):
        self.trials = trials
        self.seed = seed
        self.n_estimators = n_estimators

    def check_params(self) -> None:
        from testbed.model_cache import check_training_params

        check_training_params(self)

    def prepare(self, world: World | None, *, model_path: str | Path | None = None, retrain: bool = False,
                quiet: bool = False) -> None:
        """Load the model (given file, or the cached one), training it in the training worlds
        when needed; `world` is not used: the model is the same for every world."""
        from testbed.forest import load_model
        from testbed.goal_training import goal_model_summary
        from testbed.model_cache import cached_or_trained

        path = Path(model_path) if model_path is not None else cache_path(
            trials=self.trials, seed=self.seed, n_estimators=self.n_estimators)
        if model_path is not None and not retrain:
            model = load_model(path)  # checked by _use: a wrong file is refused, not replaced
        else:
            model = cached_or_trained(
                path, "mloii-bayes",
                lambda: train_bayes_model(trials=self.trials, seed=self.seed, n_estimators=self.n_estimators, quiet=quiet),
                goal_model_summary, retrain=retrain, quiet=quiet,
                check=lambda m: check_goal_model(m, str(path)), duration="about 14 minutes on 2 cores",
                cached=model_path is None)
        self._use(model, path)

    def _use(self, model: ForestModel, where) -> None:
        from testbed.forest import CompiledForest
        from testbed.goal_features import compile_rows

        self.filter_ = check_goal_model(model, str(where))
        self.model_path_ = where
        self.forest_ = CompiledForest(model)
        compile_rows()  # now, not in a first update
        self._goal_column = model.classes.index("goal")

    def reset(self, goals: Sequence[str], context: Context) -> None:
        from testbed.goal_features import GoalFeatures

        if not hasattr(self, "forest_"):
            raise RuntimeError("mloii-bayes: prepare() was not called (no model loaded)")
        n = len(goals)
        self.belief_ = np.full(n, 1.0 / n)
        self.features_ = GoalFeatures()
        self.features_.reset(goals, context.positions, context.maps)
        f = self.filter_
        self._low, self._high = f["score_clip"], 1.0 - f["score_clip"]

    def scores(self, step: Step) -> np.ndarray:
        """The forest's P(goal is intended) for every goal, from this step's rows."""
        rows = self.features_.rows(step)
        return self.forest_.predict_proba(rows)[:, self._goal_column]

    def update(self, step: Step) -> np.ndarray:
        return self.weigh(self.scores(step), step)

    def weigh(self, scores: np.ndarray, step: Step) -> np.ndarray:
        """The filter step: predict, weigh with the log-likelihood of `scores` and `step`'s path
        lengths and angles, normalise; returns the new belief."""
        f = self.filter_
        alpha, path_weight, angle_weight = f["alpha"], f["path_weight"], f["angle_weight"]
        low, high = self._low, self._high
        clipped = [low if s < low else high if s > high else s for s in scores.tolist()]
        log_l = [alpha * math.log(s / (1.0 - s)) - path_weight * path - angle_weight * angle
                 for s, path, angle in zip(clipped, step.path_length.tolist(), step.angle.tolist())]
        self.belief_ = filter_update(self.belief_, log_l, f["switch_prob"])
        return self.belief_.copy()


@hookimpl
def register_estimators(register: RegisterEstimator) -> None:
    register("mloii-bayes", MLOIIBayes)
