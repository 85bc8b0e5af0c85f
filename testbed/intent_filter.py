"""The recursive intent filter shared by the Bayesian estimators: BOIR's transition model and a
normalised, underflow-free Bayes update.

The state is the intended goal among n goals. One update predicts with the transition
T[i][i] = 1 - D, T[i][j] = D / (n - 1) (D the switching probability per update), weighs the
prediction with a likelihood given as logarithms and normalises. The goals are few, so the
arithmetic is done with Python floats (numpy's per-call overhead would cost more).
"""

from __future__ import annotations

import math
import sys
from typing import Sequence

import numpy as np


TINY = sys.float_info.min  # the smallest normal float: below it a product has lost precision or underflowed


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    """Python floats to compute with: an array's as a list; a list is used as it is."""
    if isinstance(values, np.ndarray):
        return values.tolist()
    return values if isinstance(values, list) else [float(v) for v in values]


def predict(belief: Sequence[float] | np.ndarray, switch_prob: float) -> list[float]:
    """T b for T[i][i] = 1 - D, T[i][j] = D / (n - 1): the chance the intent moved on.

    (T b)_i = (1 - D) b_i + D / (n - 1) (sum(b) - b_i).
    """
    b = _floats(belief)
    n = len(b)
    if n == 1:
        return b
    move = switch_prob / (n - 1)
    keep = 1.0 - switch_prob - move
    total = move * sum(b)
    return [keep * v + total for v in b]


def update(belief: Sequence[float] | np.ndarray, log_likelihood: Sequence[float] | np.ndarray,
           switch_prob: float) -> np.ndarray:
    """One filter step: normalised (T belief) * exp(log_likelihood), computed without underflow.

    A log-likelihood of +inf makes its goals certain (shared by the prediction); when every goal
    has -inf (e.g. all unreachable) the prediction is returned. Where the products underflow,
    they are taken in logarithms; when the prediction gives 0 to every goal the likelihood allows
    (with D = 0 a belief can reach 0 for good), the likelihood alone is returned. A NaN
    log-likelihood is a ValueError.
    """
    predicted = predict(belief, switch_prob)
    log_l = _floats(log_likelihood)
    if len(log_l) != len(predicted):
        raise ValueError(f"{len(log_l)} likelihoods for a belief over {len(predicted)} goals "
                         "(a step of another trial than the one reset?)")
    for k, value in enumerate(log_l):
        if value != value:
            raise ValueError(f"log-likelihood of goal {k} is NaN (log-likelihoods: {log_l})")
    top = max(log_l)
    if top == math.inf:
        likelihood = [1.0 if value == top else 0.0 for value in log_l]
    elif top == -math.inf:
        likelihood = [1.0] * len(log_l)
    else:
        likelihood = [math.exp(value - top) for value in log_l]
    weighted = [v * w for v, w in zip(predicted, likelihood)]
    if math.isfinite(top) and any(p < TINY and v > 0.0 and value > -math.inf
                                  for p, v, value in zip(weighted, predicted, log_l)):
        weighted = _weighted_in_logs(predicted, log_l)  # a product of two possible values underflowed
    total = sum(weighted)
    if not total > 0.0:
        weighted, total = likelihood, sum(likelihood)
    return np.array([v / total for v in weighted])


def _weighted_in_logs(predicted: list[float], log_l: list[float]) -> list[float]:
    """prediction * likelihood, scaled by its largest term, from log(prediction) + log-likelihood:
    the products of a small prediction and a small likelihood underflow to 0 where their
    logarithms do not. All 0 when no goal has both."""
    logs = [math.log(v) + value if v > 0.0 else -math.inf for v, value in zip(predicted, log_l)]
    top = max(logs)
    return [0.0] * len(logs) if top == -math.inf else [math.exp(value - top) for value in logs]
