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
    if not _all_finite(value):  # Python's NaN and Infinity, and 1e999 (infinity), are no JSON numbers
        raise InputError(f"{where}: expected finite numbers in the JSON value, got {raw!r}")
    return value


def _all_finite(value: Any) -> bool:
    """Whether every number in a parsed JSON value is finite (a loop: JSON nests deeper than
    Python's recursion goes)."""
    pending = [value]
    while pending:
        item = pending.pop()
        if isinstance(item, float) and not math.isfinite(item):
            return False
        if isinstance(item, (list, dict)):
            pending.extend(item.values() if isinstance(item, dict) else item)
    return True


def parse_params(values: Sequence[str], names: Sequence[str], verb: str = "run") -> dict[str, dict[str, Any]]:
    """{estimator: {parameter: value}} from `--param` values, for the estimators `names` (those
    the command has `verb`: run, or checked).

    Raises InputError for a value not of the form ESTIMATOR.NAME=VALUE, an estimator not among
    `names`, a parameter it does not take or one given twice, a value that is not of the
    default's type, and values its `check_params()` refuses (InputError): all before any work.
    An estimator that cannot be built for a fault of its own (a plugin that failed to load, a
    constructor or `check_params()` that raises anything else) is no bad input: its values are
    kept as given, and the command reports it and drops it as it would without them.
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
        except EstimatorFailure:  # it will fail to build, and be dropped, whatever the value
            given[name] = raw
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
