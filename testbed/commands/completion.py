"""Shell completion of world, estimator and operator names (click's `shell_complete` callbacks;
README: `eval "$(_TESTBED_COMPLETE=bash_source testbed)"`)."""

from __future__ import annotations

import contextlib
import glob
import io
from typing import Iterable, Iterator

import click
from click.shell_completion import CompletionItem


def _starting(incomplete: str, names: Iterable[str], prefix: str = "") -> list[CompletionItem]:
    return [CompletionItem(prefix + name) for name in sorted(names) if name.startswith(incomplete)]


@contextlib.contextmanager
def _silenced() -> Iterator[None]:
    """What plugins print while they load stays off the terminal the user is typing in."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def _estimator_names() -> list[str]:
    """The registered estimators (none is built to find them)."""
    from testbed.plugins import registry

    with _silenced():
        return list(registry().estimators)


def complete_world(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The packaged and plugin worlds' names and the YAML files here that start so; a path
    (with a `/`) completes as a file."""
    from testbed.world import world_files

    if "/" in incomplete:
        return [CompletionItem(incomplete, type="file")]
    with _silenced():
        names = world_files()
    files = [f for f in glob.glob(glob.escape(incomplete) + "*") if f.endswith((".yaml", ".yml"))]
    return _starting(incomplete, [*names, *files])


def complete_estimator(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The registered estimators' names."""
    return _starting(incomplete, _estimator_names())


def complete_estimator_or_all(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The registered estimators' names and `all`."""
    from testbed.plugins import ALL

    return _starting(incomplete, [*_estimator_names(), ALL])


def complete_operator(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """One operator profile."""
    from testbed.operators import PROFILES

    return _starting(incomplete, PROFILES)


def complete_operators(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """Operator profiles; in a comma-separated list, the one being typed after the last comma
    (a profile already listed is not offered again: it would be refused)."""
    from testbed.operators import PROFILES

    done, comma, typing = incomplete.rpartition(",")
    listed = set(done.split(","))
    return _starting(typing, [name for name in PROFILES if name not in listed], done + comma)
