"""The recursive intent filter shared by the Bayesian estimators: BOIR's transition model and a
normalised, underflow-free Bayes update.

The state is the intended goal among n goals. `predict` applies the transition
T[i][i] = 1 - D, T[i][j] = D / (n - 1) (D the switching probability per update); `posterior`
weighs the prediction with a likelihood given as logarithms and normalises.
"""

from __future__ import annotations

import math

import numpy as np


def predict(belief: np.ndarray, switch_prob: float) -> np.ndarray:
    """T b for T[i][i] = 1 - D, T[i][j] = D / (n - 1): the chance the intent moved on.

    (T b)_i = (1 - D) b_i + D / (n - 1) (sum(b) - b_i).
    """
    n = belief.shape[0]
    if n == 1:
        return belief.copy()
    move = switch_prob / (n - 1)
    return (1.0 - switch_prob - move) * belief + move * belief.sum()


def posterior(predicted: np.ndarray, log_likelihood: np.ndarray) -> np.ndarray:
    """Normalised predicted * exp(log_likelihood), computed without underflow.

    When every goal has zero likelihood (e.g. all unreachable) the prediction is returned.
    """
    top = log_likelihood.max()
    if not math.isfinite(top):
        return predicted / predicted.sum()
    weighted = predicted * np.exp(log_likelihood - top)
    return weighted / weighted.sum()
