"""Accuracy, log-loss and the mean / sample SD over trials."""

import math
import re

import numpy as np
import pytest

from testbed.metrics import accuracy, log_loss, mean_sd, score_trial, summarise

PROBS = np.array([[0.7, 0.2, 0.1], [0.1, 0.8, 0.1], [0.3, 0.3, 0.4], [0.5, 0.25, 0.25]])
LABELS = np.array([0, 1, 0, 2])


def test_accuracy_is_fraction_of_steps_with_the_true_goal_on_top():
    assert accuracy(PROBS, LABELS) == pytest.approx(0.5)


def test_accuracy_splits_ties_so_uniform_scores_one_over_n():
    uniform = np.full((4, 3), 1 / 3)
    assert accuracy(uniform, LABELS) == pytest.approx(1 / 3)
    assert accuracy(np.array([[0.5, 0.5, 0.0]]), np.array([1])) == pytest.approx(0.5)


def test_log_loss_is_mean_negative_log10_of_the_true_goal():
    expected = -(math.log10(0.7) + math.log10(0.8) + math.log10(0.3) + math.log10(0.25)) / 4
    assert log_loss(PROBS, LABELS) == pytest.approx(expected)


def test_log_loss_clips_at_1e_15():
    assert log_loss(np.array([[1.0, 0.0]]), np.array([1])) == pytest.approx(15.0)


def test_mean_sd_uses_the_sample_sd_and_nan_for_one_trial():
    mean, sd = mean_sd([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5 and sd == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    mean, sd = mean_sd([0.7])
    assert mean == 0.7 and math.isnan(sd)
    with pytest.raises(ValueError):
        mean_sd([])


@pytest.mark.parametrize("probs, labels, message", [
    (np.where(PROBS == 0.8, np.nan, PROBS), LABELS, "finite and in"),
    (PROBS * 0.5, LABELS, "sum to 1 at every step; step 0 sums to 0.5"),
    (np.array([[1.5, -0.5, 0.0]]), np.array([0]), "finite and in"),
    (PROBS, LABELS + 0.7, "integer goal indices, got float64"),
    (PROBS, np.array([True, False, True, False]), "integer goal indices, got bool"),
    (np.array([[0.5 + 1j, 0.5, 0.0]]), np.array([0]), "real numbers, got complex ones"),  # was read as 0.5
])
def test_what_is_not_a_distribution_over_goal_indices_is_refused(probs, labels, message):
    for metric in (accuracy, log_loss):
        with pytest.raises(ValueError, match=re.escape(message)):
            metric(probs, labels)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError):
        accuracy(PROBS, LABELS[:2])
    with pytest.raises(ValueError):
        log_loss(PROBS, np.array([0, 1, 0, 3]))


def test_summarise_gives_percent_and_null_sd_for_one_trial():
    one = summarise([score_trial(PROBS, LABELS)])
    assert one["accuracy"] == {"mean": 50.0, "sd": None}
    two = summarise([score_trial(PROBS, LABELS), score_trial(PROBS[:1], LABELS[:1])])
    assert two["accuracy"]["mean"] == pytest.approx(75.0)
    assert two["accuracy"]["sd"] == pytest.approx(np.std([50.0, 100.0], ddof=1))
    assert two["log_loss"]["sd"] is not None


def test_summarise_of_no_trials_is_null_means():
    """An estimator that scored no trial (run) or log (score): every mean and SD is null."""
    nothing = {"mean": None, "sd": None}
    assert summarise([]) == {"accuracy": nothing, "log_loss": nothing}


def test_score_labelled_names_a_shape_mismatch():
    """The label mask met the probabilities first: numpy's "boolean index did not match"."""
    from testbed.metrics import score_labelled

    with pytest.raises(ValueError, match=r"^need probs \(N, n\) and labels \(N,\), got \(5, 3\) and \(4,\)$"):
        score_labelled(np.full((5, 3), 1 / 3), np.zeros(4, int))
