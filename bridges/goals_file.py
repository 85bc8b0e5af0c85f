"""The goals file of ``testbed bridge --no-sim --goals FILE.yaml``: ``goals: {a: [x, y], ...}``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from testbed.errors import InputError


def load_goals_file(path: str | Path) -> dict[str, tuple[float, float]]:
    """Read and validate a goals file; raise InputError naming the file and field."""
    try:
        document = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read goals file ({exc.__class__.__name__}: {exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "document"
        raise InputError(f"{path}: {where}: invalid YAML") from None
    return parse_goals(document, str(path))


def parse_goals(document: Any, source: str) -> dict[str, tuple[float, float]]:
    """Validate a parsed goals document: at least two goals, identifier names, finite [x, y]."""
    if not isinstance(document, dict):
        raise InputError(f"{source}: document: expected a mapping with a 'goals' field")
    extra = sorted(str(k) for k in document if k != "goals")
    if extra:
        raise InputError(f"{source}: {extra[0]}: unknown field (expected goals)")
    goals_doc = document.get("goals")
    if not isinstance(goals_doc, dict):
        raise InputError(f"{source}: goals: expected a mapping of goal name to [x, y]")
    if len(goals_doc) < 2:
        raise InputError(f"{source}: goals: expected at least 2 goals, got {len(goals_doc)}")
    goals: dict[str, tuple[float, float]] = {}
    for name, value in goals_doc.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise InputError(f"{source}: goals.{name}: goal names must be short identifiers such as a, b, c")
        if not (
            isinstance(value, (list, tuple))
            and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        ):
            raise InputError(f"{source}: goals.{name}: expected [x, y] finite numbers, got {value!r}")
        goals[name] = (float(value[0]), float(value[1]))
    return goals
