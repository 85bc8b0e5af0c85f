"""A time limit on a block of code, for estimator calls that may hang (`--timeout`)."""

from __future__ import annotations

import math
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


MAX_SECONDS = 1e6  # about 11.6 days; the timer takes far less than the 1e12 s it overflows at


class TimedOut(BaseException):
    """Raised into code that ran past its time limit. Not an Exception, so that a plugin's own
    `except Exception` does not swallow it."""


def check_timeout(seconds: float | None) -> None:
    """ValueError unless `seconds` is None or a positive number up to MAX_SECONDS, and a limit
    can be kept here: SIGALRM exists and this is the main thread (a Dask worker runs tasks in
    threads)."""
    if seconds is None:
        return
    if not (math.isfinite(seconds) and 0 < seconds <= MAX_SECONDS):
        raise ValueError(f"expected a positive number of seconds up to {MAX_SECONDS:g}, got {seconds:.10g}")
    if not hasattr(signal, "setitimer"):
        raise ValueError("this platform has no SIGALRM timer")
    if threading.current_thread() is not threading.main_thread():
        raise ValueError("a time limit is kept with SIGALRM, which needs the main thread")


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise TimedOut in the block if it runs longer than `seconds` (None: no limit). Python code
    is interrupted between bytecodes, and blocking calls (sleep, lock, socket) at once; a call
    into C that never returns to Python cannot be."""
    if seconds is None:
        yield
        return
    check_timeout(seconds)

    def expire(signum, frame):
        raise TimedOut(seconds)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
