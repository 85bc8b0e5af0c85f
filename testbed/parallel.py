"""Run one function over many items with joblib, results in item order, as they finish."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator


# The signals a terminal sends its whole process group, workers too: Ctrl-C and, when it closes,
# SIGHUP. The parent stops the workers and says "testbed: interrupted" (or "hung up").
GROUP_SIGNALS = (signal.SIGINT, signal.SIGHUP)


def leave_interrupts_to_the_parent() -> None:
    """Worker start-up: ignore Ctrl-C and SIGHUP, which the terminal sends to the workers too.
    A worker would print a KeyboardInterrupt traceback of its own, and loky's resource tracker
    killed by SIGHUP makes the parent print pages of warnings as it relaunches it."""
    for signum in GROUP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


@contextmanager
def interrupts_ignored_while_workers_start() -> Iterator[None]:
    """Ctrl-C and SIGHUP ignored while Parallel starts its workers and loky's resource tracker
    (about 20 ms), so that they start with them ignored: Python then installs no
    KeyboardInterrupt handler in them, and one still importing when Ctrl-C comes prints no
    traceback (`leave_interrupts_to_the_parent` runs only after the imports). A signal in that
    window is lost. Outside the main thread, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in GROUP_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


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
