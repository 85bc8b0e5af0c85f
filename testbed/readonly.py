"""A dict that cannot be changed, for what one object hands to every estimator."""

from __future__ import annotations

from typing import Any, NoReturn, TypeVar

K = TypeVar("K")
V = TypeVar("V")


class ReadOnlyDict(dict[K, V]):
    """A `dict` whose items cannot be set, deleted, updated or initialised again (TypeError).
    Unlike a mapping proxy it is still a dict: `json.dumps`, `pickle`, `copy.deepcopy` and
    `dataclasses.asdict` take it, and a copy (`dict(d)`, `d.copy()`) is an ordinary dict.
    Python's own `dict.__setitem__(d, ...)` still writes to it, as numpy's `setflags` unlocks
    an array: that is setting out to change it, which runner.md leaves to the plugin's honesty."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        if getattr(self, "_built", False):
            self._refuse()
        super().__init__(*args, **kwargs)
        self._built = True

    def _refuse(self, *args: Any, **kwargs: Any) -> NoReturn:
        raise TypeError(f"'{type(self).__name__}' object cannot be changed")

    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self) -> tuple[type, tuple[dict[K, V]]]:
        return type(self), (dict(self),)
