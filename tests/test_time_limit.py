"""The time limit on estimator calls (`--timeout`)."""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest

from testbed.estimator import Estimator
from testbed.features import Step
from testbed.plugins import EstimatorFailure, run_reset, run_update
from testbed.time_limit import MAX_SECONDS, TimedOut, check_timeout, time_limit


def test_a_block_within_its_limit_runs_and_leaves_no_alarm_behind():
    before = signal.getsignal(signal.SIGALRM)
    with time_limit(5.0):
        total = sum(range(1000))
    assert total == 499500
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is before


def test_an_overrun_is_raised_past_except_exception_and_cleaned_up():
    before = signal.getsignal(signal.SIGALRM)
    started = time.monotonic()
    with pytest.raises(TimedOut):
        with time_limit(0.2):
            while True:
                try:
                    time.sleep(10)
                except Exception:  # noqa: BLE001 - what a careless plugin does
                    pass
    assert time.monotonic() - started < 5
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is before


def test_no_limit_is_no_signal():
    with time_limit(None):
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


@pytest.mark.parametrize("seconds", [0.0, -1.0, float("nan"), float("inf"), 1e12])
def test_a_limit_must_be_a_positive_number_of_seconds_the_timer_can_take(seconds):
    with pytest.raises(ValueError, match="expected a positive number of seconds up to 1e"):
        check_timeout(seconds)


def test_the_longest_limit_can_be_armed():
    with time_limit(MAX_SECONDS):
        assert signal.getitimer(signal.ITIMER_REAL)[0] > MAX_SECONDS - 10


def test_a_limit_needs_the_main_thread():
    errors = []

    def attempt():
        try:
            check_timeout(1.0)
        except ValueError as exc:
            errors.append(str(exc))

    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    assert errors == ["a time limit is kept with SIGALRM, which needs the main thread"]


class Slow(Estimator):
    """Takes `delay` seconds in each update."""

    def __init__(self, delay: float = 0.0):
        self.delay = delay

    def reset(self, goals, context):
        self.n_ = len(goals)

    def update(self, step):
        time.sleep(self.delay)
        return np.full(self.n_, 1.0 / self.n_)


def _step(t: float) -> Step:
    return Step(t, ("a", "b"), *[np.ones(2)] * 5)


def test_run_update_names_the_estimator_the_call_and_the_limit():
    est = Slow(delay=0.3)
    run_reset("slow", est, ("a", "b"), None, timeout=1.0)
    assert run_update("slow", est, _step(0.0), timeout=1.0).tolist() == [0.5, 0.5]
    with pytest.raises(EstimatorFailure) as failure:
        run_update("slow", est, _step(2.5), timeout=0.1)
    assert str(failure.value) == "estimator 'slow' ran over its 0.1 s time limit in update at t=2.5"


def test_run_reset_names_the_limit_it_ran_over():
    class SlowReset(Slow):
        def reset(self, goals, context):
            time.sleep(10)

    with pytest.raises(EstimatorFailure) as failure:
        run_reset("slow-reset", SlowReset(), ("a", "b"), None, timeout=0.1)
    assert str(failure.value) == "estimator 'slow-reset' ran over its 0.1 s time limit in reset"
