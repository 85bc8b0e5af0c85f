"""Compile a function with numba, its machine code cached on disk where numba finds a writable
place (else kept in memory for the process). Imported only where compiled code runs: numba
takes about half a second to import."""

from __future__ import annotations

from typing import Any, Callable


def compiled(fn: Callable) -> Callable:
    """`fn` as a numba function (nopython, GIL released), compiled at its first call for each
    kind of arguments given (e.g. writable or read-only arrays)."""
    from numba import njit

    try:
        dispatcher = njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(nogil=True)(fn)
    _rebuild_damaged_cache(dispatcher._cache)  # type: ignore[attr-defined]
    return dispatcher


def _rebuild_damaged_cache(cache: Any) -> None:
    """Make a cache file that no longer unpickles (cut short, overwritten) a cache miss: its
    index is emptied and the function compiled and cached again. numba raised the unpickling
    error at every first call instead, so a damaged file stopped every later run."""
    load = cache.load_overload

    def load_or_miss(sig: Any, target_context: Any) -> Any:
        try:
            return load(sig, target_context)
        except Exception:  # noqa: BLE001 - UnpicklingError, EOFError, ...: the file is unreadable, not the code
            try:
                cache.flush()  # an empty index, so the next save writes a fresh entry
            except OSError:
                pass  # not writable: compiled in memory, as without a cache
            return None

    cache.load_overload = load_or_miss
