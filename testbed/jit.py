"""Compile a function with numba, its machine code cached on disk where numba finds a writable
place (else kept in memory for the process). Imported only where compiled code runs: numba
takes about half a second to import."""

from __future__ import annotations

import glob
from pathlib import Path
from typing import Any, Callable


def compiled(fn: Callable) -> Callable:
    """`fn` as a numba function (nopython, GIL released), compiled at its first call for each
    kind of arguments given (e.g. writable or read-only arrays)."""
    from numba import njit

    try:
        dispatcher = njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(nogil=True)(fn)
    _tolerate_damaged_cache(dispatcher._cache)  # type: ignore[attr-defined]
    return dispatcher


def _tolerate_damaged_cache(cache: Any) -> None:
    """Make the function's cache files a cache miss when they no longer unpickle (cut short,
    overwritten): the index is emptied and the function compiled and cached again, or, where
    that cannot be written, compiled in memory. A pipe or folder among its files turns the
    cache off (opening a pipe blocks). numba raised the unpickling error at every first call,
    so a damaged file stopped every later run."""
    load, save = cache.load_overload, cache.save_overload
    index_path = getattr(getattr(cache, "_cache_file", None), "_index_path", None)  # numba's layout, where known
    index = Path(index_path) if index_path else None

    def load_or_miss(sig: Any, target_context: Any) -> Any:
        if index is not None and any(not p.is_file() for p in index.parent.glob(glob.escape(index.stem) + ".*")):
            cache.disable()
            return None
        try:
            return load(sig, target_context)
        except Exception:  # noqa: BLE001 - UnpicklingError, EOFError, ...: the file is unreadable, not the code
            try:
                cache.flush()  # an empty index, so the next save writes a fresh entry
            except OSError:
                cache.disable()  # not writable: compiled in memory, as without a cache
            return None

    def save_or_skip(sig: Any, data: Any) -> None:
        try:
            save(sig, data)
        except Exception:  # noqa: BLE001 - a file in the way that cannot be replaced: not cached
            cache.disable()

    cache.load_overload, cache.save_overload = load_or_miss, save_or_skip
