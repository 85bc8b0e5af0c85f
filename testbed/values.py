"""Checks and renderings of input values shared by every stage's error messages: whether a
value is a usable number, and how a bad one is shown in a one-line message."""

from __future__ import annotations

import json
import math
import numbers
from typing import Any, TypeGuard

# No robot's position (m), speed (m/s, rad/s) or feature comes near this: a larger value is
# garbage, and the products and squares the features and estimators take of it could overflow.
MAX_MAGNITUDE = 1e9


def in_range(value: float) -> bool:
    """Whether `value` is finite and within MAX_MAGNITUDE of zero."""
    return abs(value) <= MAX_MAGNITUDE  # False for NaN too


def finite_number(value: Any) -> TypeGuard[numbers.Real]:
    """A real number (not a bool) that converts to a finite float (huge ints do not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


STR_DIGITS_BITS = 14000
"""Integers of up to this many bits have fewer than 4300 decimal digits, the most str() converts."""


def show_value(value: Any, limit: int = 60) -> str:
    """A short one-line rendering of a YAML or JSON value for error messages: strings in double
    quotes, null/true/false, lists as [..], mappings as {..}; cut at `limit` characters."""
    parts: list[str] = []
    budget = [limit + 1]

    def emit(text: str) -> None:
        if budget[0] > 0:
            parts.append(text[: budget[0]])
            budget[0] -= len(text)

    def walk(v: Any, depth: int) -> None:
        if budget[0] <= 0:
            return
        if v is None:
            emit("null")
        elif isinstance(v, bool):
            emit("true" if v else "false")
        elif isinstance(v, int):
            sign = "-" if v < 0 else ""
            if abs(v) < 10**30:
                emit(str(v))
            elif v.bit_length() <= STR_DIGITS_BITS:
                emit(f"{sign}{str(abs(v))[:6]}...({len(str(abs(v)))} digits)")
            else:  # str() refuses more than 4300 digits, which a hex or base-60 YAML integer can have
                emit(f"{'a negative' if v < 0 else 'an'} integer of about {round(v.bit_length() * math.log10(2))} digits")
        elif isinstance(v, float):
            emit(repr(v))
        elif isinstance(v, str):  # escaped where not printable: a U+202E would reverse the rest of the line
            emit("".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                         for c in json.dumps(v[: limit + 1], ensure_ascii=False)))
        elif isinstance(v, (list, tuple, dict)):
            if depth > 8:
                emit("...")
                return
            is_map = isinstance(v, dict)
            emit("{" if is_map else "[")
            for i, item in enumerate(v.items() if isinstance(v, dict) else v):
                if i:
                    emit(", ")
                if budget[0] <= 0:
                    return
                if is_map:
                    walk(item[0], depth + 1)
                    emit(": ")
                    walk(item[1], depth + 1)
                else:
                    walk(item, depth + 1)
            emit("}" if is_map else "]")
        else:
            emit(str(v))

    walk(value, 0)
    text = "".join(parts)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def shown(value: Any) -> str:
    """`value` for a message: its repr, but not the thousands of digits of an integer too large
    for a float."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool) and not finite_number(value):
        return "an integer too large for a float"
    return repr(value)
