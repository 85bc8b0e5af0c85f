"""The click type of the commands' file and folder options."""

from __future__ import annotations

import click


class PathOption(click.Path):
    """click.Path that refuses an empty value, which would silently mean the current folder."""

    def convert(self, value, param, ctx):
        if value == "":
            self.fail("expected a path, got ''", param, ctx)
        return super().convert(value, param, ctx)
