"""The recursive filter the Bayesian estimators share (testbed/intent_filter.py)."""

import math

import numpy as np
import pytest
from click.testing import CliRunner

from testbed.cli import cli
from testbed.intent_filter import update

EXAMPLE = "docs/examples/scenario1-example.csv"


def test_products_that_underflow_are_taken_in_logarithms():
    """With D = 0 a belief can reach 0 for good; a likelihood favouring that goal by more than
    e^745 then made every product 0: a ZeroDivisionError."""
    assert update([1.0, 0.0], [-800.0, 0.0], 0.0).tolist() == [1.0, 0.0]
    assert update([0.5, 0.5, 0.0], [-800.0, -800.0, 0.0], 0.0).tolist() == [0.5, 0.5, 0.0]


def test_products_that_underflow_beside_others_that_do_not_are_taken_in_logarithms_too():
    """Only where every product underflowed were logarithms taken: a goal whose exact posterior
    is a normal float got 0, and with D = 0 three steps picked the wrong goal for good."""
    np.testing.assert_allclose(update([1e-300, 1.0], [0.0, -750.0], 0.0), [1.0, math.exp(-750.0 - math.log(1e-300))],
                               rtol=1e-12)
    belief = [0.5, 0.5]
    for log_l in ([-700.0, 0.0], [0.0, -746.0], [-800.0, 0.0]):
        belief = update(belief, log_l, 0.0)
        if log_l[1] == -746.0:
            np.testing.assert_allclose(belief, [1.0, math.exp(-46.0)], rtol=1e-12)  # it gave [1, 0]
    assert belief.tolist() == [0.0, 1.0]  # e^-754 : 1; it gave [1, 0]


def test_a_goal_only_the_likelihood_allows_takes_the_whole_belief():
    assert update([1.0, 0.0], [-math.inf, 0.0], 0.0).tolist() == [0.0, 1.0]


def test_an_infinite_log_likelihood_makes_its_goals_certain():
    np.testing.assert_array_equal(update([0.2, 0.3, 0.5], [math.inf, 0.0, math.inf], 0.0), [0.2 / 0.7, 0.0, 0.5 / 0.7])
    np.testing.assert_array_equal(update([0.2, 0.3, 0.5], [-math.inf] * 3, 0.0), [0.2, 0.3, 0.5])


@pytest.mark.parametrize("log_l", [[math.nan, -1.0], [-1.0, math.nan], [math.nan, -math.inf], [-math.inf, math.nan]])
def test_a_nan_log_likelihood_is_refused_whatever_its_place(log_l):
    """NaN first gave [0.5, 0.5] (max kept it, so 'no information'), later gave [nan, nan]."""
    with pytest.raises(ValueError, match=r"log-likelihood of goal [01] is NaN"):
        update([0.5, 0.5], log_l, 0.2)


@pytest.mark.parametrize("args", [["-e", "nearest", "--param", "nearest.switch_prob=0", "--param", "nearest.c=1000"],
                                  ["-e", "boir", "--param", "boir.switch_prob=0", "--param", "boir.airm_belief=1",
                                   "--param", "boir.w_path=0.0001"]])
def test_no_switching_is_a_model_the_filter_runs(args):
    """switch_prob 0, which check_params accepts, failed mid-run with a ZeroDivisionError."""
    result = CliRunner().invoke(cli, ["score", "--features", EXAMPLE, *args])
    assert result.exit_code == 0, result.output
