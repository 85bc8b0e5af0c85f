"""The plugin hooks (pluggy project "testbed"). Plugins mark implementations with `hookimpl`.

Every hook takes a `register` callback (the simonw/llm pattern), so a plugin only says what it
adds; the registry records who added it. Each hook is documented in docs/plugins.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pluggy

from testbed.estimator import Estimator

PROJECT = "testbed"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)
# The callbacks the hooks are given: register(name, factory) and register(name, path).
RegisterEstimator = Callable[[str, Callable[..., Estimator]], None]
RegisterWorld = Callable[[str, str | Path], None]


@hookspec
def register_estimators(register: RegisterEstimator) -> None:
    """Add estimators: call `register(name, factory)` for each one.

    `factory` is a `testbed.estimator.Estimator` subclass (or any callable taking the
    estimator's keyword parameters and returning an Estimator).
    """


@hookspec
def register_worlds(register: RegisterWorld) -> None:
    """Add worlds: call `register(name, path)` with the path of each world's YAML file."""
