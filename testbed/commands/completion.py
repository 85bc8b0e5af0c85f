"""Shell completion of world, estimator and operator names (click's `shell_complete` callbacks;
README: `eval "$(_TESTBED_COMPLETE=bash_source testbed)"`)."""

from __future__ import annotations

from typing import Iterable

import click
from click.shell_completion import CompletionItem


def _starting(incomplete: str, names: Iterable[str], prefix: str = "") -> list[CompletionItem]:
    return [CompletionItem(prefix + name) for name in sorted(names) if name.startswith(incomplete)]


def complete_world(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The packaged and plugin worlds' names; anything else completes as a path to a YAML file."""
    from testbed.world import world_files

    return _starting(incomplete, world_files()) or [CompletionItem(incomplete, type="file")]


def complete_estimator(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The registered estimators' names (none is built to find them)."""
    from testbed.plugins import registry

    return _starting(incomplete, registry().estimators)


def complete_estimator_or_all(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """The registered estimators' names and `all`."""
    from testbed.plugins import registry

    return _starting(incomplete, [*registry().estimators, "all"])


def complete_operators(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """Operator profiles; in a comma-separated list, the one being typed after the last comma
    (a profile already listed is not offered again: it would be refused)."""
    from testbed.operators import PROFILES

    done, comma, typing = incomplete.rpartition(",")
    listed = set(done.split(","))
    return _starting(typing, [name for name in PROFILES if name not in listed], done + comma)
