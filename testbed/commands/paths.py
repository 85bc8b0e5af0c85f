"""The click type of the commands' file and folder options."""

from __future__ import annotations

import os

import click


class PathOption(click.Path):
    """click.Path that refuses an empty value, which would silently mean the current folder."""

    def convert(self, value: str | os.PathLike[str], param: click.Parameter | None,
                ctx: click.Context | None) -> str | bytes | os.PathLike[str]:
        """Fail on '', else convert as click.Path does."""
        if value == "":
            self.fail("expected a path, got ''", param, ctx)
        return super().convert(value, param, ctx)
