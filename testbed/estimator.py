"""The estimator interface every intent estimator (built in or plugin) implements.

scikit-learn style: every parameter is an explicit keyword argument of `__init__`, stored
unchanged on an attribute of the same name, so `get_params()` can read them back; no work is
done in `__init__`. A trial then runs `reset(goals, context)` once and `update(step)` once per
update step; learned estimators load or train their model in `prepare(world, ...)`. Values out
of range are reported by `check_params()`, which the testbed calls as soon as an estimator is
built, before any estimator prepares (or trains).
"""

from __future__ import annotations

import inspect
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.readonly import ReadOnlyDict
from testbed.values import finite_number, shown
from testbed.world import World

if TYPE_CHECKING:
    from testbed.features import Step
    from testbed.maps import WorldMaps


@dataclass(frozen=True)
class Context:
    """What an estimator may know about a trial before it starts.

    `positions`: goal name -> (x, y) in goal order, or None when unknown (a feature log
    without pose columns scored without a world); a read-only mapping, since every estimator
    of a trial gets the same one. `world` and `maps` when there is a world.
    """

    positions: Mapping[str, tuple[float, float]] | None = None
    world: World | None = None
    maps: WorldMaps | None = None

    def __post_init__(self) -> None:
        if self.positions is not None and not isinstance(self.positions, ReadOnlyDict):
            object.__setattr__(self, "positions", ReadOnlyDict(self.positions))


def constructor_params(cls: type[Any]) -> dict[str, Any]:
    """The keyword parameters of `cls.__init__` with their defaults (`inspect._empty` if none)."""
    signature = inspect.signature(cls.__init__)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


def clone(estimator: "Estimator") -> "Estimator":
    """A new, unprepared estimator with the same parameters (scikit-learn's `clone`)."""
    return type(estimator)(**estimator.get_params())


def check_number(name: str, value: Any, low: float, high: float = math.inf, *,
                 integer: bool = False, above: bool = False) -> None:
    """InputError unless parameter `name` is a finite number that fits a float (an integer with
    `integer`) from `low` (above it with `above`) to `high`."""
    kind = numbers.Integral if integer else numbers.Real
    # (typeshed's numbers.Real has only < and <=, though every real number compares with > too)
    if (isinstance(value, kind) and finite_number(value)
            and (value > low if above else value >= low) and value <= high):  # type: ignore[operator]
        return
    what = "an integer" if integer else "a number"
    if high == math.inf:
        bounds = f"{'>' if above else '>='} {low:g}"
    else:
        bounds = f"in {'(' if above else '['}{low:.10g}, {high:.10g}]"
    raise InputError(f"parameter {name}: expected {what} {bounds}, got {shown(value)}")


def check_flag(name: str, value: Any) -> None:
    """InputError unless parameter `name` is True or False."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"parameter {name}: expected true or false, got {value!r}")


class Estimator:
    """Base class: probabilities over goals, in goal order, from a stream of feature steps."""

    # Whether `update` reads `step.scan`. A run simulates the lidar only when one of its
    # estimators does (or its bags are saved), which makes a trial about twice as fast; an
    # estimator that never reads scans says False.
    uses_scan: bool = True

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters and their current values, as scikit-learn's `get_params`
        (whose `deep` this takes and has no use for: no parameter is an estimator)."""
        params = {}
        for name in constructor_params(type(self)):
            try:
                params[name] = getattr(self, name)
            except AttributeError:
                raise AttributeError(f"{type(self).__name__}.__init__ parameter {name!r} is not kept on "
                                     f"self.{name}, where get_params() reads it") from None
        return params

    def set_params(self, **params: Any) -> "Estimator":
        """Set constructor parameters (as scikit-learn does) and return the estimator; a name
        `__init__` does not take is a ValueError, values `check_params()` refuses its InputError,
        and either leaves every parameter as it was."""
        known = constructor_params(type(self))
        for name in params:
            if name not in known:
                raise ValueError(f"{type(self).__name__} has no parameter {name!r} (parameters: {', '.join(known)})")
        before = {name: getattr(self, name) for name in params}
        for name, value in params.items():
            setattr(self, name, value)
        try:
            self.check_params()
        except BaseException:
            for name, value in before.items():
                setattr(self, name, value)
            raise
        return self

    def check_params(self) -> None:
        """Raise InputError naming a parameter whose value is out of range (see `check_number`)."""

    def prepare(
        self,
        world: World | None,
        *,
        model_path: str | Path | None = None,
        retrain: bool = False,
        quiet: bool = False,
    ) -> None:
        """Load or train whatever the estimator needs for `world`, once, before any trial."""

    def reset(self, goals: Sequence[str], context: Context) -> None:
        """Start a trial over `goals` (names, in order)."""
        raise NotImplementedError

    def update(self, step: Step) -> np.ndarray:
        """One update: a finite float array over the goals, in goal order, summing to 1."""
        raise NotImplementedError

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"

    def __getattr__(self, name: str) -> Any:
        """Only reached for a missing attribute. State that `prepare` and `reset` set is named
        with a trailing underscore (as scikit-learn names fitted state): missing, it means they
        were not called, and the error says so."""
        if name.endswith("_") and not name.startswith("__"):
            raise AttributeError(f"{type(self).__name__} has no {name} yet: call reset(goals, context) before "
                                 "update(step), and prepare(world) before reset for a learned estimator")
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
