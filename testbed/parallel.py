"""Run one function over many items with joblib, results in item order, as they finish."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator


def leave_interrupts_to_the_parent() -> None:
    """Worker start-up: ignore Ctrl-C, which the terminal sends to the workers too. The parent
    stops them and says "testbed: interrupted"; a worker would print a KeyboardInterrupt
    traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def interrupts_ignored_while_workers_start() -> Iterator[None]:
    """Ctrl-C ignored while Parallel starts its workers (about 20 ms), so that they start with
    it ignored: Python then installs no KeyboardInterrupt handler in them, and one still importing
    when Ctrl-C comes prints no traceback (`leave_interrupts_to_the_parent` runs only after the
    imports). A Ctrl-C in that window is lost. Outside the main thread, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def ordered_map(fn: Callable[..., Any], calls: Iterable[tuple], n_jobs: int = 1,
                backend: str | None = "loky") -> Iterator[Any]:
    """`fn(*args)` for each `args` in `calls`, in order: in this process when n_jobs is 1, else
    through joblib (-1: all cores) in local worker processes (`loky`), or with `backend` None
    through joblib's active backend (e.g. a Dask cluster's)."""
    if n_jobs == 1:
        return (fn(*args) for args in calls)
    from joblib import Parallel, delayed, parallel_config

    tasks = (delayed(fn)(*args) for args in calls)
    if backend != "loky":
        return Parallel(n_jobs=n_jobs, backend=backend, return_as="generator")(tasks)
    with parallel_config(backend="loky", initializer=leave_interrupts_to_the_parent), \
            interrupts_ignored_while_workers_start():
        return Parallel(n_jobs=n_jobs, return_as="generator")(tasks)
