"""Scores shared by every command: accuracy and log-loss per trial, mean and SD over trials.

`probs` is an (N, n_goals) array of the probabilities an estimator gave at each of N update
steps; `labels` the (N,) true goal indices. Both are checked (finite probabilities in [0, 1],
every row summing to 1 within SUM_TOLERANCE, integer indices in range): a ValueError says what
is wrong, rather than a score of something that is no distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

CLIP = 1e-15
TIE_TOLERANCE = 1e-12
SUM_TOLERANCE = 1e-6  # how far from 1 a distribution may sum (estimator outputs are checked with it too)


def _check(probs: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities (finite, in [0, 1], each row summing to 1) and integer goal indices."""
    if np.iscomplexobj(probs):  # converting would drop the imaginary parts, with a warning only
        raise ValueError("probs must be real numbers, got complex ones")
    probs = np.asarray(probs, dtype=float)
    labels = np.asarray(labels)
    if probs.ndim != 2 or labels.shape != (probs.shape[0],) or probs.shape[0] == 0:
        raise ValueError(f"need probs (N, n) and labels (N,) with N > 0, got {probs.shape} and {labels.shape}")
    if labels.dtype.kind not in "iu":
        raise ValueError(f"labels must be integer goal indices, got {labels.dtype}")
    if labels.min() < 0 or labels.max() >= probs.shape[1]:
        raise ValueError("labels must be goal indices in [0, n_goals)")
    if not np.isfinite(probs).all() or probs.min() < 0.0 or probs.max() > 1.0 + SUM_TOLERANCE:
        raise ValueError("probs must be finite and in [0, 1]")
    sums = probs.sum(axis=1)
    if np.abs(sums - 1.0).max() > SUM_TOLERANCE:
        step = int(np.abs(sums - 1.0).argmax())
        raise ValueError(f"probs must sum to 1 at every step; step {step} sums to {sums[step]:.12g}")
    return probs, labels


def accuracy(probs: np.ndarray, labels: np.ndarray) -> float:
    """Fraction of steps whose most probable goal is the true goal (0..1).

    A tie for the maximum (within 1e-12) counts 1/k when the true goal is one of the k tied
    goals: the expected score of breaking the tie at random, so `uniform` scores exactly 1/n
    whatever the goal order.
    """
    probs, labels = _check(probs, labels)
    top = probs >= probs.max(axis=1, keepdims=True) - TIE_TOLERANCE
    hit = top[np.arange(len(labels)), labels]
    return float(np.mean(hit / top.sum(axis=1)))


def log_loss(probs: np.ndarray, labels: np.ndarray) -> float:
    """Mean over steps of -log10 p(true goal), p clipped to [1e-15, 1]: the papers' log-loss as this
    testbed's contract reads it (the MLOII paper names no base; docs/runner.md)."""
    probs, labels = _check(probs, labels)
    p = np.clip(probs[np.arange(len(labels)), labels], CLIP, 1.0)
    return float(np.mean(-np.log10(p)))


def mean_sd(values: Iterable[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) over trials.

    With a single trial the SD is undefined and returned as NaN (JSON writers emit null).
    """
    data = np.asarray(list(values), dtype=float)
    if data.size == 0:
        raise ValueError("mean_sd needs at least one value")
    sd = float(np.std(data, ddof=1)) if data.size > 1 else math.nan
    return float(np.mean(data)), sd


@dataclass(frozen=True)
class TrialScore:
    """One trial's scores: accuracy as a fraction 0..1, log-loss in log10 units."""

    accuracy: float
    log_loss: float
    steps: int


def score_trial(probs: np.ndarray, labels: np.ndarray) -> TrialScore:
    """Accuracy and log-loss of one trial."""
    return TrialScore(accuracy(probs, labels), log_loss(probs, labels), int(len(labels)))


def score_labelled(probs: np.ndarray, labels: np.ndarray) -> TrialScore | None:
    """`score_trial` over the steps whose true goal is known (label >= 0; -1 is unknown), or
    None when no step's is."""
    labels = np.asarray(labels)
    if np.shape(probs)[:1] != labels.shape:  # before the mask, which would say less
        raise ValueError(f"need probs (N, n) and labels (N,), got {np.shape(probs)} and {labels.shape}")
    known = labels >= 0
    return score_trial(np.asarray(probs)[known], labels[known]) if known.any() else None


def json_number(value: float) -> float | None:
    """A float for JSON: NaN (an undefined SD) becomes None."""
    return None if math.isnan(value) else value


def summarise(scores: Iterable[TrialScore]) -> dict:
    """Mean and SD over trials, accuracy in percent: {"accuracy": {"mean", "sd"}, "log_loss": ...};
    with no trials scored, every mean and SD is None."""
    scores = list(scores)
    if not scores:
        return {"accuracy": {"mean": None, "sd": None}, "log_loss": {"mean": None, "sd": None}}
    acc = mean_sd(100.0 * s.accuracy for s in scores)
    loss = mean_sd(s.log_loss for s in scores)
    return {
        "accuracy": {"mean": acc[0], "sd": json_number(acc[1])},
        "log_loss": {"mean": loss[0], "sd": json_number(loss[1])},
    }
