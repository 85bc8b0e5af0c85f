"""PyBullet for the whole package: imported without its build-time banner, plus a way to keep
its C-level chatter (URDF importer warnings) off the terminal and out of --json output."""

from __future__ import annotations

import ctypes
import os
import sys
from contextlib import contextmanager
from typing import Iterator

_LIBC = ctypes.CDLL(None)


@contextmanager
def quiet_fd(fd: int) -> Iterator[None]:
    """Send C-level writes to file descriptor `fd` (1 or 2) to /dev/null while inside (C stdio
    is flushed first and last, so nothing buffered leaks out later)."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    _LIBC.fflush(None)
    saved = os.dup(fd)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)
        os.close(null)


with quiet_fd(2):
    import pybullet as p  # noqa: E402 - prints "pybullet build time" on import
import pybullet_data  # noqa: E402

__all__ = ["p", "pybullet_data", "quiet_fd"]
