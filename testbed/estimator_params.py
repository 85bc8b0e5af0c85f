"""Estimator parameters from the command line: `--param ESTIMATOR.NAME=VALUE`, each value
typed by the parameter's default (bool, int, float or str; JSON for any other default)."""

from __future__ import annotations

import json
import math
from typing import Any, Sequence

from testbed.errors import InputError

OPTION = "--param"
EXAMPLE = "boir.switch_prob=0.1"


def _typed(where: str, raw: str, default: Any) -> Any:
    """`raw` as the default's type; InputError naming `where` if it is not one. Numbers are
    written as feature logs write them: Python's `1_000` and digits of other scripts are refused."""
    plain = raw.isascii() and "_" not in raw
    if isinstance(default, bool):
        words = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
        if raw.lower() not in words:
            raise InputError(f"{where}: expected true or false, got {raw!r}")
        return words[raw.lower()]
    if isinstance(default, int):
        try:
            return int(raw if plain else "?")
        except ValueError:
            raise InputError(f"{where}: expected an integer, got {raw!r}") from None
    if isinstance(default, float):
        try:
            value = float(raw if plain else "?")
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise InputError(f"{where}: expected a finite number, got {raw!r}")
        return value
    if isinstance(default, str):
        return raw
    try:  # no default, None or another type: a JSON value, else the text itself
        value = json.loads(raw)
    except (ValueError, RecursionError):
        return raw
    problem = _json_problem(value)
    if problem:
        raise InputError(f"{where}: expected {problem} in the JSON value, got {raw!r}")
    return value


MAX_JSON_DEPTH = 100  # the results' writers recurse through a parameter's value


def _json_problem(value: Any) -> str:
    """What a parsed JSON value may not hold, or "": a number that is not finite (Python's NaN
    and Infinity, and 1e999, are no JSON numbers) or nesting deeper than MAX_JSON_DEPTH. A loop,
    not a recursion, as json.loads nests deeper than Python's recursion goes."""
    pending = [(value, 0)]
    while pending:
        item, depth = pending.pop()
        if isinstance(item, float) and not math.isfinite(item):
            return "finite numbers"
        if isinstance(item, (list, dict)):
            if depth == MAX_JSON_DEPTH:
                return f"at most {MAX_JSON_DEPTH} levels of nesting"
            pending.extend((child, depth + 1) for child in (item.values() if isinstance(item, dict) else item))
    return ""


def parse_params(values: Sequence[str], names: Sequence[str], verb: str = "run") -> dict[str, dict[str, Any]]:
    """{estimator: {parameter: value}} from `--param` values, for the estimators `names` (those
    the command has `verb`: run, or checked).

    Raises InputError for a value not of the form ESTIMATOR.NAME=VALUE, an estimator not among
    `names`, a parameter it does not take or one given twice, a value that is not of the
    default's type, and values its `check_params()` refuses (InputError): all before any work.
    An estimator that cannot be built for a fault of its own (a plugin that failed to load, a
    constructor or `check_params()` that raises anything else) is no bad input: its values are
    kept (typed as for a parameter without a default when not even its defaults can be read),
    and the command reports it and drops it as it would without them.
    """
    from testbed.plugins import EstimatorFailure, make_estimator, parameter_defaults

    params: dict[str, dict[str, Any]] = {}
    for text in values:
        key, equals, raw = text.partition("=")
        estimator, dot, name = key.rpartition(".")  # estimator names may hold dots, parameters not
        if not (equals and dot and estimator and name):
            raise InputError(f"{OPTION} {text!r}: expected ESTIMATOR.NAME=VALUE, e.g. {EXAMPLE}")
        if estimator not in names:
            hint = f"add --estimator {estimator}; running" if verb == "run" else "checking"
            raise InputError(f"{OPTION} {key}: estimator {estimator!r} is not {verb} here "
                             f"({hint}: {', '.join(names)})")
        given = params.setdefault(estimator, {})
        if name in given:
            raise InputError(f"{OPTION} {key}: given twice")
        try:
            defaults = parameter_defaults(estimator)
        except EstimatorFailure:  # no defaults to type it by: typed as a parameter without one
            given[name] = _typed(f"{OPTION} {key}", raw, None)
            continue
        if name not in defaults:
            known = ", ".join(defaults) or "none"
            raise InputError(f"{OPTION} {key}: {estimator} has no parameter {name!r} (parameters: {known})")
        given[name] = _typed(f"{OPTION} {key}", raw, defaults[name])
    for estimator, given in params.items():
        try:
            make_estimator(estimator, **given)  # check_params() raises InputError itself
        except EstimatorFailure:  # the plugin's fault: reported and dropped where it is built
            pass
    return params
