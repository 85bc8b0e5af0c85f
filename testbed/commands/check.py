"""`testbed check`: run the conformance checks on an estimator (docs/plugins.md)."""

from __future__ import annotations

import sys

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator, complete_world
from testbed.commands.options import check_timeout_option, param_option, timeout_option


@click.command(cls=Command)
@click.argument("name", metavar="ESTIMATOR", shell_complete=complete_estimator)
@param_option
@click.option("--world", "world_name", default="scenario1", show_default=True,
              help="The world whose simulated trials the estimator runs on (name or YAML file).",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@timeout_option
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bars (of a model's training).")
def check(name: str, param_values: tuple[str, ...], world_name: str, timeout: float | None, as_json: bool,
          quiet: bool) -> None:
    """Check that an estimator behaves as testbed needs: parameters, pickling, valid output,
    determinism and a reset that starts afresh. Exit 1 if a check fails."""
    from testbed.checks import check_estimator
    from testbed.protocol import DEFAULT_RATE
    from testbed.estimator_params import parse_params
    from testbed.plugins import is_known_estimator, unknown_estimator
    from testbed.report import to_json

    check_timeout_option(timeout)
    if not is_known_estimator(name):
        raise unknown_estimator(name, "ESTIMATOR")
    params = parse_params(param_values, [name], verb="checked").get(name, {})
    report = check_estimator(name, params, world_name, quiet=quiet, timeout=timeout)
    if as_json:
        click.echo(to_json(report.as_dict()).rstrip())
    else:
        failed = sum(not c.ok for c in report.checks)
        click.echo(f"{name} in {report.world}: " + (f"{failed} of {len(report.checks)} checks failed" if failed
                                                     else f"{len(report.checks)} checks passed"))
        for c in report.checks:
            click.echo(f"  {'ok  ' if c.ok else 'FAIL'}  {c.name}" + (f": {c.detail}" if c.detail else ""))
        if report.update_us is not None:
            slow = (f" (slower than the {DEFAULT_RATE:g} Hz steps: run and the bridge would fall behind)"
                    if report.update_us > 1e6 / DEFAULT_RATE else "")
            click.echo(f"  update: {report.update_us:.1f} us on average over the first trial{slow}")
    if not report.ok:
        sys.exit(1)
