"""Run one function over many items with joblib, results in item order, as they finish."""

from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator


def ordered_map(fn: Callable[..., Any], calls: Iterable[tuple], n_jobs: int = 1,
                backend: str | None = None) -> Iterator[Any]:
    """`fn(*args)` for each `args` in `calls`, in order: in this process when n_jobs is 1, else
    through joblib (-1: all cores; `backend` None is joblib's active one, e.g. a Dask cluster)."""
    if n_jobs == 1:
        return (fn(*args) for args in calls)
    from joblib import Parallel, delayed

    return Parallel(n_jobs=n_jobs, backend=backend, return_as="generator")(delayed(fn)(*args) for args in calls)
