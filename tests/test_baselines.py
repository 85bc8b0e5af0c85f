"""The baselines: uniform, nearest, min-angle and dragan, against hand-computed values."""

import math

import numpy as np
import pytest

from estimators.baselines import Dragan, MinAngle, Nearest, Uniform
from testbed.estimator import Context
from testbed.features import Step

GOALS = ("a", "b", "c")


def step(distance=(1.0, 2.0, 3.0), angle=(0.0, 0.5, 1.0), path=None):
    d = np.asarray(distance, dtype=float)
    a = np.asarray(angle, dtype=float)
    p = d if path is None else np.asarray(path, dtype=float)
    return Step(0.0, GOALS, d, a, a, np.zeros(3), p)


def started(est):
    est.reset(GOALS, Context())
    return est


def test_uniform_is_one_over_n_always():
    est = started(Uniform())
    for _ in range(3):
        np.testing.assert_array_equal(est.update(step()), [1 / 3] * 3)
    assert Uniform().get_params() == {}


def test_nearest_uses_boir_transition_and_exp_minus_c_distance():
    est = started(Nearest())
    # Step 1 from the uniform prior: exp(-5.5 d) normalised.
    # exp(-5.5) = 4.08677e-3, exp(-11) = 1.67017e-5, exp(-16.5) = 6.82560e-8.
    p1 = est.update(step())
    np.testing.assert_allclose(p1, np.array([4.08677e-3, 1.67017e-5, 6.82560e-8]) / 4.10354e-3, rtol=1e-4)
    # Step 2, equal distances: just the transition, 0.8 b + 0.1 (1 - b).
    p2 = est.update(step(distance=(2.0, 2.0, 2.0)))
    np.testing.assert_allclose(p2, 0.8 * p1 + 0.1 * (1 - p1))


def test_nearest_reads_the_distance_and_min_angle_the_unsigned_angle():
    """Neither reads the path length or the signed bearing instead."""
    p = started(Nearest()).update(step(path=(30.0, 20.0, 10.0)))
    np.testing.assert_allclose(p, np.array([4.08677e-3, 1.67017e-5, 6.82560e-8]) / 4.10354e-3, rtol=1e-4)
    angle = np.array([0.0, 0.5, 1.0])
    s = Step(0.0, GOALS, np.ones(3), -angle, angle, np.zeros(3), np.ones(3))
    e = np.exp(-angle)
    np.testing.assert_allclose(started(MinAngle()).update(s), e / e.sum())


def test_nearest_does_not_underflow_far_from_every_goal():
    p = started(Nearest()).update(step(distance=(300.0, 301.0, 500.0)))
    assert np.isfinite(p).all() and p.sum() == pytest.approx(1.0) and p[0] > p[1] > 0


def test_min_angle_is_softmax_of_minus_angle_over_tau():
    p = started(MinAngle()).update(step(angle=(0.0, 1.0, 2.0)))
    e = np.array([1.0, math.exp(-1.0), math.exp(-2.0)])
    np.testing.assert_allclose(p, e / e.sum())
    p = started(MinAngle(tau=0.5)).update(step(angle=(0.0, 1.0, 2.0)))
    e = np.array([1.0, math.exp(-2.0), math.exp(-4.0)])
    np.testing.assert_allclose(p, e / e.sum())


def test_dragan_scores_progress_along_each_goals_geodesic():
    est = started(Dragan(beta=2.0))
    np.testing.assert_allclose(est.update(step(path=(5.0, 6.0, 9.0))), [1 / 3] * 3)  # no progress yet
    # Moved 1 m: a got 1 m nearer (V now - V start = -1), b no nearer (0), c 1 m farther (+1).
    p = est.update(step(path=(4.0, 6.0, 10.0)))
    e = np.exp(-2.0 * np.array([-1.0, 0.0, 1.0]))
    np.testing.assert_allclose(p, e / e.sum())


def test_dragan_gives_unreachable_goals_zero():
    est = started(Dragan())
    est.update(step(path=(5.0, math.inf, 9.0)))
    p = est.update(step(path=(4.0, math.inf, 9.0)))
    assert p[1] == 0.0 and p.sum() == pytest.approx(1.0) and p[0] > p[2]
    est = started(Dragan())
    np.testing.assert_allclose(est.update(step(path=(math.inf,) * 3)), [1 / 3] * 3)


def test_dragan_with_beta_zero_is_uniform_over_the_reachable_goals():
    """beta = 0 weighs no progress: the reachable goals share alike, an unreachable one gets 0
    (-0 * inf gave NaN)."""
    est = started(Dragan(beta=0.0))
    est.update(step(path=(5.0, math.inf, 9.0)))
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(est.update(step(path=(4.0, math.inf, 10.0))), [0.5, 0.0, 0.5])


def test_baselines_expose_their_parameters():
    assert Nearest().get_params() == {"switch_prob": 0.2, "c": 5.5}
    assert MinAngle().get_params() == {"tau": 1.0}
    assert Dragan(beta=0.3).get_params() == {"beta": 0.3}
