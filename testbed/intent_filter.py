"""The recursive intent filter shared by the Bayesian estimators: BOIR's transition model and a
normalised, underflow-free Bayes update.

The state is the intended goal among n goals. One update predicts with the transition
T[i][i] = 1 - D, T[i][j] = D / (n - 1) (D the switching probability per update), weighs the
prediction with a likelihood given as logarithms and normalises. The goals are few, so the
arithmetic is done with Python floats (numpy's per-call overhead would cost more).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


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

    When every goal has zero likelihood (e.g. all unreachable) the prediction is returned.
    """
    predicted = predict(belief, switch_prob)
    log_l = _floats(log_likelihood)
    if len(log_l) != len(predicted):
        raise ValueError(f"{len(log_l)} likelihoods for a belief over {len(predicted)} goals "
                         "(a step of another trial than the one reset?)")
    top = max(log_l)
    if not math.isfinite(top):
        total = sum(predicted)
        return np.array([v / total for v in predicted])
    weighted = [v * math.exp(l - top) for v, l in zip(predicted, log_l)]
    total = sum(weighted)
    return np.array([v / total for v in weighted])
