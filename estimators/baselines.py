"""Baseline estimators: uniform, nearest, min-angle and dragan."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from testbed.intent_filter import update as filter_update
from testbed.estimator import Context, Estimator, check_number
from testbed.features import Step
from testbed.hookspecs import RegisterEstimator, hookimpl


def softmax(logits: np.ndarray) -> np.ndarray:
    """exp(logits) normalised, shifted by the maximum so it cannot overflow."""
    e = np.exp(logits - logits.max())
    return e / e.sum()


class Uniform(Estimator):
    """Probability 1/n for every goal: the floor every method must beat."""

    uses_scan = False

    def reset(self, goals: Sequence[str], context: Context) -> None:
        self.probs_ = np.full(len(goals), 1.0 / len(goals))

    def update(self, step: Step) -> np.ndarray:
        return self.probs_.copy()


class Nearest(Estimator):
    """Proximity only: BOIR's transition model with likelihood exp(-c * distance)."""

    uses_scan = False

    def __init__(self, switch_prob: float = 0.2, c: float = 5.5):
        self.switch_prob = switch_prob
        self.c = c

    def check_params(self) -> None:
        check_number("switch_prob", self.switch_prob, 0.0, 1.0)
        check_number("c", self.c, 0.0)

    def reset(self, goals: Sequence[str], context: Context) -> None:
        self.belief_ = np.full(len(goals), 1.0 / len(goals))

    def update(self, step: Step) -> np.ndarray:
        self.belief_ = filter_update(self.belief_, -self.c * step.distance, self.switch_prob)
        return self.belief_.copy()


class MinAngle(Estimator):
    """The goal straight ahead: softmax(-angle / tau), angle in radians."""

    uses_scan = False

    def __init__(self, tau: float = 1.0):
        self.tau = tau

    def check_params(self) -> None:
        check_number("tau", self.tau, 0.0, above=True)

    def reset(self, goals: Sequence[str], context: Context) -> None:
        pass

    def update(self, step: Step) -> np.ndarray:
        return softmax(-step.angle / self.tau)


class Dragan(Estimator):
    """Maximum-entropy goal prediction (Dragan & Srinivasa 2013), path length as cost.

    P(g | path so far) ~ P(g) exp(-beta (C + V_g(now) - V_g(start))), uniform P(g), C the length
    travelled, V_g the geodesic path length to g. C is the same for every goal, so it cancels
    when normalising over goals and is not tracked: P(g) ~ exp(-beta (V_g(now) - V_g(start))).
    """

    uses_scan = False

    def __init__(self, beta: float = 1.0):
        self.beta = beta

    def check_params(self) -> None:
        check_number("beta", self.beta, 0.0)

    def reset(self, goals: Sequence[str], context: Context) -> None:
        self.start_: np.ndarray | None = None

    def update(self, step: Step) -> np.ndarray:
        if self.start_ is None:
            self.start_ = step.path_length.copy()
        # Unreachable goals (infinite path length, now or at the start) get probability 0,
        # unless all are.
        finite = np.isfinite(step.path_length) & np.isfinite(self.start_)
        if not finite.any():
            return np.full(finite.shape, 1.0 / finite.size)
        progress = np.zeros(finite.shape)
        np.subtract(step.path_length, self.start_, out=progress, where=finite)
        return softmax(np.where(finite, -self.beta * progress, -np.inf))


@hookimpl
def register_estimators(register: RegisterEstimator) -> None:
    register("uniform", Uniform)
    register("nearest", Nearest)
    register("min-angle", MinAngle)
    register("dragan", Dragan)
