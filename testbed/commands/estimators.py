"""`testbed estimators`: list every estimator the plugins provide, and any plugin that failed."""

from __future__ import annotations

import click

from testbed.commands.command import Command


@click.command(cls=Command)
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
def estimators(as_json: bool) -> None:
    """List estimators: name, distribution and version, summary, parameters, status."""
    from testbed.plugins import BUILTIN_DISTRIBUTION, estimator_infos
    from testbed.report import to_json

    infos = sorted(estimator_infos().values(), key=lambda i: (i.distribution != BUILTIN_DISTRIBUTION, i.distribution, i.name))
    if as_json:
        click.echo(to_json({"estimators": [i.as_dict() for i in infos]}).rstrip())
        return
    for info in infos:
        click.echo(f"{info.name}  ({info.distribution} {info.version})  {info.status}")
        if info.summary:
            click.echo(f"  {info.summary}")
        if info.parameters:
            click.echo("  parameters: " + ", ".join(f"{k}={v!r}" for k, v in info.parameters.items()))
