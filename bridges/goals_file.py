"""The goals file of ``testbed bridge --no-sim --goals FILE.yaml``: ``goals: {a: [x, y], ...}``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from testbed.errors import InputError
from testbed.world import parse_goals, read_yaml


def load_goals_file(path: str | Path) -> dict[str, tuple[float, float]]:
    """Read and validate a goals file; raise InputError naming the file and field."""
    return parse_goals_document(read_yaml(path, "goals file"), str(path))


def parse_goals_document(document: Any, source: str) -> dict[str, tuple[float, float]]:
    """Validate a parsed goals document: only a `goals` field, checked as a world's goals are
    (at least two, identifier names, finite [x, y])."""
    if not isinstance(document, dict):
        raise InputError(f"{source}: document: expected a mapping with a 'goals' field")
    extra = sorted(str(k) for k in document if k != "goals")
    if extra:
        raise InputError(f"{source}: {extra[0]}: unknown field (expected goals)")
    return parse_goals(document.get("goals"), source)
