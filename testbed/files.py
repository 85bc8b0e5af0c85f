"""Writing files so that nothing is ever left half-written, and checking output folders."""

from __future__ import annotations

import glob
import os
import secrets
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from testbed.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A hidden temporary path beside `path` (not yet created) for the block to write; renamed
    onto `path` with the usual permissions (0666 less the umask) when the block ends cleanly,
    removed when it raises or is interrupted. The folder is created if needed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def remove_temporaries(path: str | Path, suffix: str = ".tmp") -> None:
    """Remove the temporary files `atomic_path(path, suffix)` left beside `path` in any process
    that was killed before its cleanup could run."""
    path = Path(path)
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*{suffix}"):
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write `data` to `path` through `atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def output_folder(folder: str | Path) -> Path:
    """Create `folder` if needed and check that files can be written there, before any work
    is done; InputError naming the folder if not."""
    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".testbed-check-"):
            pass
    except OSError as exc:
        raise InputError(f"{folder}: output folder cannot be written ({exc.strerror or exc})") from None
    return path
