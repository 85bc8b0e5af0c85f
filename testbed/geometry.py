"""Angles: the one wrapping rule every stage uses."""

from __future__ import annotations

import math


def wrap(angle: float) -> float:
    """An angle (or an array of them) in [-pi, pi)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return wrapped - 2.0 * math.pi * (wrapped >= math.pi)  # % gives 2 pi for tiny negative numbers
