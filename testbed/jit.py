"""Compile a function with numba, its machine code cached on disk where numba finds a writable
place (else kept in memory for the process). Imported only where compiled code runs: numba
takes about half a second to import."""

from __future__ import annotations

from typing import Callable


def compiled(fn: Callable) -> Callable:
    """`fn` as a numba function (nopython, GIL released), compiled at its first call for each
    kind of arguments given (e.g. writable or read-only arrays)."""
    from numba import njit

    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(nogil=True)(fn)
