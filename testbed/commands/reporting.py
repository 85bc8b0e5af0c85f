"""What the commands that run estimators say on stderr about a run: estimators left out or
failed, grouped over the trials, and notes on trials worth a look."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Iterable

import click

if TYPE_CHECKING:
    from tqdm import tqdm

    from testbed.runner import RunResult


PRESSED_BACKUPS = 2  # back-ups from an obstacle that make a trial worth a note


def progress_bar(total: int, desc: str, quiet: bool) -> tqdm:
    """A tqdm bar over `total` trials on stderr, gone when done; nothing with `quiet`."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="trial", disable=quiet, leave=False, dynamic_ncols=True)


def first_five(items: list[str]) -> str:
    """The first five of `items`, comma-separated, with "..." when there are more."""
    return ", ".join(items[:5]) + (", ..." if len(items) > 5 else "")


def report_trial_notes(result: RunResult) -> None:
    """Warnings about the trials themselves: what reading a bag left out, drives that ended at
    the time limit (an operator stuck, e.g. at a gap too narrow for the robot) and runs where
    no step has a true goal."""
    for tr in result.trials:
        for note in tr.notes:
            click.echo(f"testbed: {tr.bag}: {note}", err=True)
    pressed = sorted((tr for tr in result.trials if tr.backups >= PRESSED_BACKUPS), key=lambda tr: -tr.backups)
    if pressed:
        shown = first_five([f"{tr.label} {tr.backups}x" for tr in pressed])
        click.echo(f"testbed: {result.world}: in {len(pressed)} of {len(result.trials)} trials the operator backed "
                   f"up from an obstacle it was pressed against {PRESSED_BACKUPS} or more times ({shown}); see "
                   "docs/operators.md", err=True)
    stuck = [tr.label for tr in result.trials if tr.end == "max_time"]
    if stuck:
        shown = first_five(stuck)
        click.echo(f"testbed: {result.world}: {len(stuck)} of {len(result.trials)} trials ended at the time limit "
                   f"before the operator reached its goal ({shown}): stuck, e.g. at a gap too narrow for the "
                   "robot?", err=True)
    if not any((tr.labels >= 0).any() for tr in result.trials):
        click.echo("testbed: no step of any trial has a true goal (a bag without /intent/true_goal?), so "
                   "nothing was scored", err=True)


def report_left_out(left_out: list[str]) -> None:
    """Say which estimators `--estimator all` leaves out, as their status is not ok."""
    if left_out:
        click.echo(f"testbed: --estimator all leaves out {', '.join(left_out)}, whose status is not ok "
                   "(see 'testbed estimators')", err=True)


def report_failures(result: RunResult, name_world: bool = False) -> None:
    """One line per estimator and error (`report_grouped_failures`) over the run's trials,
    naming the world when several are run (compare)."""
    report_grouped_failures(result.failures(), len(result.trials), "trial",
                            f" in {result.world}" if name_world else "")


def report_grouped_failures(failures: Iterable[tuple[str, str, str]], total: int, unit: str, scope: str = "") -> None:
    """One line per estimator and error, from (estimator, trial or file, error): the same failure
    in several of the `total` trials or files (`unit`; the same message but for its time) is
    listed once, as in its first, followed by `scope` (where they ran); the other estimators' results
    stand."""
    runs: dict[tuple[str, str], list[tuple[str, str]]] = {}  # (where, error) by (estimator, error less time)
    for name, where, error in failures:
        runs.setdefault((name, re.sub(r" at t=[^: ]+", "", error, count=1)), []).append((where, error))
    for (name, _), failed in runs.items():
        places = [w for w, _ in failed]
        error = failed[0][1]
        if len(places) == 1:
            which = f"{unit} {places[0]}"
        elif len(places) == total:
            which = f"all {total} {unit}s"
        else:
            which = f"{len(places)} of {total} {unit}s, first {places[0]}"
        click.echo(f"testbed: estimator {name!r} {error} ({which}{scope})", err=True)
