"""Writing files so that nothing is ever left half-written, checking output folders and files,
and one writer at a time for a shared file."""

from __future__ import annotations

import errno
import glob
import os
import secrets
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator

from testbed.errors import InputError


def cache_folder(*parts: str) -> Path:
    """A folder under the user cache, `platformdirs.user_cache_dir("testbed")` (on Linux
    `$XDG_CACHE_HOME/testbed`), which maps, models and the Husky's URDF share."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("testbed")).joinpath(*parts)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# The files the running command reads as its input (real paths), inside `inputs_protected`:
# no output may replace one. Off (None) outside the CLI, so a library user may rewrite a file.
_inputs: set[str] | None = None


@contextmanager
def inputs_protected() -> Iterator[None]:
    """Within the block (a CLI command), refuse to write over a file it read as input."""
    global _inputs
    saved, _inputs = _inputs, set()
    try:
        yield
    finally:
        _inputs = saved


def read_input(path: str | Path, what: str, limit: int) -> bytes:
    """The bytes of the input file `path` (`what` it is, for the messages), noted as an input
    (`inputs_protected`); InputError naming it when it cannot be read or holds more than `limit`
    bytes (/dev/zero would fill the memory)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except (FileNotFoundError, NotADirectoryError):  # worded as for bags and model files
        raise InputError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a {what}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise InputError(f"{path}: larger than {limit / 2**20:g} MiB, no {what}")
    note_input(path)
    return data


def note_input(path: str | Path) -> None:
    """Note `path` as an input of the running command (`inputs_protected`)."""
    if _inputs is not None:
        _inputs.add(os.path.realpath(path))


def _refuse_input(path: Path) -> None:
    if _inputs is not None and os.path.realpath(path) in _inputs:
        raise InputError(f"{path}: is an input of this command too; writing it would destroy that input "
                         "(give another output path)")


def is_file(path: Path) -> bool:
    """`path.is_file()`, but a name the system cannot look up (one too long, say), which
    `Path.is_file` raises for, is an InputError naming it."""
    try:
        return path.is_file()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _refuse_special(path: Path) -> None:
    """InputError if `path` is a device, pipe or socket: a rename would replace it (/dev/null
    itself, when run as root) with a regular file."""
    if path.exists() and not path.is_file() and not path.is_dir():
        raise InputError(f"{path}: is a device, pipe or socket, not a file; expected a file name")


# How much longer than its file's name the temporary name `atomic_path` writes it under can be:
# "." + name + "." + a process id (pid_max is at most 2**22) + "." + 8 hex digits + ".partial".
TEMPORARY_EXTRA = len(f"..{2**22}.{'0' * 8}.partial")


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A hidden temporary path beside `path` (not yet created) for the block to write; renamed
    onto `path` with the usual permissions (0666 less the umask) when the block ends cleanly,
    removed when it raises or is interrupted. The folder is created if needed; a device, pipe
    or socket at `path` is refused (InputError) before the block runs."""
    path = Path(path)
    if not path.name:  # "." or "/": the name of no file
        raise InputError(f"{path}: is a folder; expected a file name")
    _refuse_special(path)
    _refuse_input(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")  # TEMPORARY_EXTRA more
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        # a write into an open file (e.g. disk full) names no file, opening the temporary names
        # that hidden stand-in: name the target
        if exc.filename is None or str(exc.filename) == str(tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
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
    except (FileExistsError, NotADirectoryError):  # mkdir's words for a file, or a link to nowhere, in the way
        blocked = next(p for p in (path, *path.parents) if os.path.lexists(p) and not p.is_dir())
        what = "a link to nothing" if blocked.is_symlink() and not blocked.exists() else "a file"
        where = "it" if blocked == path else str(blocked)
        raise InputError(f"{folder}: output folder cannot be made: {where} is {what}") from None
    except OSError as exc:
        raise InputError(f"{folder}: output folder cannot be written ({exc.strerror or exc})") from None
    return path


@contextmanager
def output_folders(*folders: str | Path | None) -> Iterator[None]:
    """`output_folder` for each folder given (None: none); should the block raise, the folders
    this made that are still empty are removed again, so a run that fails (bad input found in
    prepare, Ctrl-C) leaves nothing behind."""
    made: list[Path] = []
    try:
        for folder in filter(None, folders):
            path = Path(folder).absolute()
            missing = [p for p in (path, *path.parents) if not os.path.lexists(p)]  # deepest first
            output_folder(folder)
            made += missing
        yield
    except BaseException:
        for path in sorted(made, key=lambda p: len(p.parts), reverse=True):  # deepest first, across the folders
            try:
                path.rmdir()
            except OSError:  # not empty (a bag the run completed stays), or gone
                continue
        raise


def output_file(path: str | Path) -> Path:
    """Check, before any work is done, that a file can be written at `path` (its folder is
    created if needed); InputError naming it if not."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; expected a file name")
    _refuse_special(path)
    _refuse_input(path)
    output_folder(path.parent)
    return path


def silence_closed_terminal() -> None:
    """After SIGHUP: point standard output and error at /dev/null where they are a terminal (a
    character device), which has gone and fails every write with EIO; files and pipes stay."""
    import stat

    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            try:
                if stat.S_ISCHR(os.fstat(fd).st_mode):
                    os.dup2(devnull, fd)
            except OSError:  # closed already
                continue
    finally:
        os.close(devnull)


INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold off Ctrl-C (SIGINT), SIGTERM and SIGHUP for the block and deliver them afterwards: for steps
    that must not stop halfway. Outside the main thread the block just runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: received.append(signum)) for sig in INTERRUPTS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for signum in dict.fromkeys(received):
            signal.raise_signal(signum)


def check_output_names(folder: str | Path, names: Iterable[str]) -> None:
    """InputError unless files `names` can replace their namesakes in `folder`: no folder, pipe
    or device in the way, and none of them an input of the command. Commands check the names
    they will write before the work, and `staged_output` again before it replaces them."""
    longest = _name_max(Path(folder)) - TEMPORARY_EXTRA
    for name in names:
        path = Path(folder) / name
        if len(os.fsencode(name)) > longest:
            raise InputError(f"{path}: file name too long for this file system ({len(os.fsencode(name))} bytes, "
                             f"at most {longest}, as it is written under a temporary name first); nothing was "
                             "written")
        if path.is_dir():
            raise InputError(f"{path}: a folder is in the way of this output file; nothing was written")
        _refuse_special(path)
        _refuse_input(path)


def _name_max(folder: Path) -> int:
    """The longest file name, in bytes, the file system of `folder` (or of its nearest existing
    parent) takes."""
    existing = next((p for p in (folder, *folder.absolute().parents) if p.is_dir()), Path("/"))
    try:
        return os.pathconf(existing, "PC_NAME_MAX")
    except (OSError, ValueError):  # no such limit to ask for
        return 255


STAGE_MARKER = ".testbed-stage"


@contextmanager
def staged_output(folder: str | Path) -> Iterator[Path]:
    """A hidden staging folder in `folder` for the block to write a set of files into. When the
    block ends cleanly the files replace their namesakes in `folder` all together (Ctrl-C,
    SIGTERM and SIGHUP are held off for those renames); when it fails or is interrupted `folder` is left as it was."""
    out = output_folder(folder)
    stage: Path | None = None
    try:
        # held off while the stage is made: a signal between making it and this block's
        # cleanup taking charge of it left it behind (it comes once `stage` is set)
        with interrupts_deferred():
            stage = Path(tempfile.mkdtemp(prefix=".testbed-staging-", dir=out))
            marker = stage / STAGE_MARKER  # gone if the folder is removed, and made again by a write (atomic_path makes folders)
            marker.touch()
        yield stage
        if not marker.exists():
            raise OSError(errno.ENOENT, "the output folder was removed or replaced while the results were written; "
                                        "nothing was kept", str(out))
        names = sorted(p.name for p in stage.iterdir() if p.name != STAGE_MARKER)
        check_output_names(out, names)
        with interrupts_deferred():
            for name in names:
                os.replace(stage / name, out / name)
    except OSError as exc:  # e.g. disk full: name the output file, not its hidden stand-in
        if stage is None or exc.filename is None or not Path(exc.filename).is_relative_to(stage):
            raise  # (making the stage itself failed: the error names it, in the output folder)
        raise OSError(exc.errno, exc.strerror or str(exc), str(out / Path(exc.filename).relative_to(stage))) from exc
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)


@contextmanager
def exclusive(path: str | Path, on_wait: Callable[[], None] | None = None) -> Iterator[None]:
    """Hold an exclusive lock on the file `path` (created if needed) for the block, so that
    processes making the same file take turns; `on_wait` is called once if another holds it.
    The lock goes with the process, however it ends, so none is ever left stale. Without POSIX
    locks (or where the file cannot be opened) the block just runs."""
    try:
        import fcntl
        handle = open(path, "a")
    except (ImportError, OSError):
        yield
        return
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(handle, fcntl.LOCK_EX)
        yield
