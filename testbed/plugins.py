"""The plugin registry: estimators and worlds from `testbed.estimators` entry points (pluggy).

Each entry point is loaded on its own. One that fails to import, or whose hook raises, is
recorded with its error and distribution (`errors()`, and a status line in `estimator_infos()`);
every other one still loads. The built-in estimators are entry points of this project's own
distribution ("testbed"), registered exactly as a third party's are.

`TESTBED_PLUGINS=name1,name2` restricts the third-party distributions loaded to those named;
`TESTBED_PLUGINS=` (empty) loads only the built-ins.

While a trial runs, `run_reset` / `run_update` call an estimator and turn anything it raises,
any invalid output, or a call that runs over the time limit given them, into an
`EstimatorFailure` naming it, so a runner can drop that one estimator and carry on with the
rest; an InputError from `prepare` or `reset` (bad input, such
as a model file) stays an InputError, naming the estimator. "Anything" is any BaseException
but the user's stops (`testbed.errors.STOPS`: Ctrl-C, SIGTERM), SystemExit included. What
plugin code prints goes to stderr (`prints_to_stderr`): stdout is the command's.
"""

from __future__ import annotations

import inspect
import os
import re
import sys
from contextlib import redirect_stdout
from dataclasses import asdict, dataclass, field
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import pluggy

from testbed import hookspecs
from testbed.errors import STOPS, InputError
from testbed.estimator import Context, Estimator, constructor_params
from testbed.metrics import SUM_TOLERANCE
from testbed.time_limit import TimedOut, time_limit

if TYPE_CHECKING:
    from testbed.features import Step
    from testbed.world import World

ENTRY_POINT_GROUP = "testbed.estimators"
BUILTIN_DISTRIBUTION = "testbed"
ENV_PLUGINS = "TESTBED_PLUGINS"
ALL = "all"  # --estimator all: every estimator whose status is ok


@dataclass(frozen=True)
class Source:
    """Who registered something: the entry point and its distribution."""

    entry_point: str
    distribution: str
    version: str


@dataclass(frozen=True)
class Registered:
    """One registered estimator factory."""

    name: str
    factory: Callable[..., Estimator]
    source: Source


@dataclass(frozen=True)
class PluginError:
    """An entry point that failed to load or whose hook raised (or registered a taken name)."""

    name: str
    source: Source
    error: str


@dataclass
class Registry:
    """Everything the loaded plugins registered, and what went wrong."""

    estimators: dict[str, Registered] = field(default_factory=dict)
    worlds: dict[str, Path] = field(default_factory=dict)
    world_sources: dict[str, Source] = field(default_factory=dict)
    errors: list[PluginError] = field(default_factory=list)


class EstimatorFailure(Exception):
    """An estimator that cannot be built, or that raised or returned nonsense while running."""

    def __init__(self, name: str, problem: str):
        super().__init__(f"estimator {name!r} {problem}")
        self.name = name
        self.problem = problem


def _normalise(distribution: str) -> str:
    return re.sub(r"[-_.]+", "-", distribution.strip()).lower()


def describe_error(exc: BaseException) -> str:
    """An exception as one line: its type and the first line of its message (pluggy's
    validation errors put the reason on their last line, so that is kept too)."""
    lines = [line.strip() for line in f"{type(exc).__name__}: {exc}".splitlines() if line.strip()]
    if isinstance(exc, pluggy.PluginValidationError) and len(lines) > 1:
        return f"{lines[0]}: {lines[-1]}"
    return lines[0] if lines else type(exc).__name__


def prints_to_stderr() -> redirect_stdout:
    """A block in which what plugin code prints through `sys.stdout` goes to stderr: stdout
    holds the command's output (--json). File descriptor 1 itself is left alone."""
    return redirect_stdout(sys.stderr)


def check_name(kind: str, name: Any) -> None:
    """ValueError unless `name` can name a world or an estimator (it is part of file names)."""
    from testbed.values import show_value
    from testbed.world import NAME_PATTERN, NAME_RULE

    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(f"{kind} name {show_value(name)}: expected {NAME_RULE}")
    if kind == "estimator" and name == ALL:
        raise ValueError(f"estimator name {name!r} is reserved (--estimator {ALL} selects every estimator)")


def _allowed() -> list[str] | None:
    """The distributions TESTBED_PLUGINS names, normalised (None: it is not set)."""
    allowed = os.environ.get(ENV_PLUGINS)
    return None if allowed is None else list(dict.fromkeys(_normalise(n) for n in allowed.split(",") if n.strip()))


def _distribution(ep: EntryPoint) -> str:
    return _normalise(ep.dist.name) if ep.dist is not None else ""


def _selected(points: Sequence[EntryPoint], allowed: list[str] | None) -> list[EntryPoint]:
    """Built-ins first, then the third-party entry points TESTBED_PLUGINS allows."""
    chosen = [
        ep for ep in points
        if _distribution(ep) == BUILTIN_DISTRIBUTION or allowed is None or _distribution(ep) in allowed
    ]
    return sorted(chosen, key=lambda ep: (_distribution(ep) != BUILTIN_DISTRIBUTION, _distribution(ep), ep.name))


def _source(ep: EntryPoint) -> Source:
    dist = ep.dist
    return Source(ep.name, dist.name if dist else "?", dist.version if dist else "?")


def _load_entry_point(ep: EntryPoint, manager: pluggy.PluginManager, registry: Registry) -> None:
    """Import one entry point and run its hooks; all or nothing for what it registers."""
    source = _source(ep)
    try:
        with prints_to_stderr():
            module = ep.load()
        manager.register(module, name=f"{source.distribution}:{ep.name}")
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - any import-time failure (SystemExit too) is the plugin's
        registry.errors.append(PluginError(ep.name, source, f"failed to load: {describe_error(exc)}"))
        return
    estimators: dict[str, Registered] = {}
    worlds: dict[str, Path] = {}

    def register_estimator(name: str, factory: Callable[..., Estimator]) -> None:
        check_name("estimator", name)
        if name in registry.estimators or name in estimators:
            taken = registry.estimators.get(name) or estimators[name]
            raise ValueError(f"estimator name {name!r} already registered by {taken.source.distribution}")
        if not callable(factory):
            raise TypeError(f"estimator {name!r}: factory is not callable")
        estimators[name] = Registered(name, factory, source)

    def register_world(name: str, path: str | Path) -> None:
        from testbed.world import packaged_world_files

        check_name("world", name)
        if name.endswith((".yaml", ".yml")):
            raise ValueError(f"world name {name!r} ends in {Path(name).suffix}, which --world reads as a file's path")
        if not isinstance(path, (str, Path)):
            raise TypeError(f"world {name!r}: path is a {type(path).__name__}, not a str or Path")
        path = Path(path)
        if not path.is_absolute():  # relative to what? the current folder changes from run to run
            raise ValueError(f"world {name!r}: path {str(path)!r} is relative; "
                             "give an absolute one, e.g. Path(__file__).with_name(...)")
        if name in packaged_world_files():
            raise ValueError(f"world name {name!r} already taken by testbed's packaged worlds")
        if name in registry.worlds or name in worlds:
            owner = registry.world_sources.get(name, source).distribution
            raise ValueError(f"world name {name!r} already registered by {owner}")
        if not path.is_file():
            raise FileNotFoundError(f"world {name!r}: no file {path}")
        worlds[name] = path

    callbacks = {"register_estimators": register_estimator, "register_worlds": register_world}
    callers = manager.get_hookcallers(module) or []
    unknown = sorted(caller.name for caller in callers if caller.name not in callbacks)
    if unknown:
        registry.errors.append(PluginError(ep.name, source, f"unknown hook {unknown[0]!r} "
                                           f"(hooks: {', '.join(callbacks)})"))
        return
    if not callers:  # a forgotten @hookimpl: the plugin would load and register nothing, silently
        registry.errors.append(PluginError(ep.name, source, f"has no hook: define {' or '.join(callbacks)}, "
                                           "decorated with @hookimpl"))
        return
    for caller in callers:
        for impl in caller.get_hookimpls():
            if impl.plugin is not module:
                continue
            try:
                with prints_to_stderr():
                    impl.function(**{arg: callbacks[caller.name] for arg in impl.argnames})
            except STOPS:
                raise
            except BaseException as exc:  # noqa: BLE001 - a hook's failure (SystemExit too) is the plugin's
                registry.errors.append(PluginError(ep.name, source, f"{caller.name} raised {describe_error(exc)}"))
                return
    registry.estimators.update(estimators)
    registry.worlds.update(worlds)
    registry.world_sources.update((name, source) for name in worlds)


def load_registry() -> Registry:
    """Load every selected entry point afresh (`registry()` is the cached version)."""
    manager = pluggy.PluginManager(hookspecs.PROJECT)
    manager.add_hookspecs(hookspecs)
    registry = Registry()
    points = list(entry_points(group=ENTRY_POINT_GROUP))
    allowed = _allowed()
    for ep in _selected(points, allowed):
        _load_entry_point(ep, manager, registry)
    installed = {_distribution(ep) for ep in points}
    for name in allowed or []:  # a typo there would otherwise load nothing, silently
        if name not in installed:
            registry.errors.append(PluginError(name, Source(ENV_PLUGINS, name, "?"),
                                               f"{ENV_PLUGINS} names it, but no installed distribution of that "
                                               f"name has {ENTRY_POINT_GROUP} entry points"))
    return registry


_cache: dict[str | None, Registry] = {}


def registry() -> Registry:
    """The registry for the current TESTBED_PLUGINS setting, loaded once per process."""
    key = os.environ.get(ENV_PLUGINS)
    if key not in _cache:
        _cache[key] = load_registry()
    return _cache[key]


def clear_cache() -> None:
    """Forget the loaded registry (after installing a plugin in the same process)."""
    _cache.clear()


def registered_worlds() -> dict[str, Path]:
    """World files registered by plugins, by name."""
    return dict(registry().worlds)


def world_distribution(name: str) -> str:
    """The distribution a known world comes from: testbed for a packaged one, else the plugin's
    that registered it."""
    source = registry().world_sources.get(name)
    return BUILTIN_DISTRIBUTION if source is None else source.distribution


def errors() -> list[PluginError]:
    """Entry points that failed to load or whose hooks raised."""
    return list(registry().errors)


def jsonable(value: Any) -> Any:
    """A parameter value for JSON: itself if JSON has it, a tuple or list as a list of such
    values, else its repr."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (tuple, list)):
        return [jsonable(v) for v in value]
    if value is inspect.Parameter.empty:
        return "<required>"
    return repr(value)


def _summary(factory: Callable) -> str:
    """The first line of the factory's own docstring (not one inherited from Estimator)."""
    doc = inspect.cleandoc(factory.__doc__ or "")
    return doc.splitlines()[0] if doc else ""


@dataclass(frozen=True)
class EstimatorInfo:
    """What `testbed estimators` lists for one estimator (or one failed entry point)."""

    name: str
    distribution: str
    version: str
    entry_point: str
    summary: str
    parameters: dict[str, Any]
    status: str

    def as_dict(self) -> dict[str, Any]:
        """The fields, as `testbed estimators --json` prints them."""
        return asdict(self)


def estimator_infos() -> dict[str, EstimatorInfo]:
    """Every estimator by name, then every failed entry point by entry point name; status is
    "ok" or "error: ..."; parameters map each parameter `--param` can set (a class's
    constructor's, a factory function's own) to its default."""
    infos: dict[str, EstimatorInfo] = {}
    for entry in registry().estimators.values():
        status = "ok"
        try:
            estimator = make_estimator(entry.name)
            # what --param can set: a class's parameters, or a factory function's own
            with prints_to_stderr():
                params = estimator.get_params() if inspect.isclass(entry.factory) else parameter_defaults(entry.name)
        except EstimatorFailure as failure:  # reported as the estimator's status
            status = f"error: {failure.problem}"
            params = constructor_params(entry.factory) if inspect.isclass(entry.factory) else {}
        infos[entry.name] = EstimatorInfo(
            entry.name, entry.source.distribution, entry.source.version, entry.source.entry_point,
            _summary(entry.factory), {k: jsonable(v) for k, v in params.items()}, status,
        )
    for broken in registry().errors:
        key = broken.name if broken.name not in infos else f"{broken.name} ({broken.source.distribution})"
        infos[key] = EstimatorInfo(
            broken.name, broken.source.distribution, broken.source.version,
            broken.source.entry_point, "", {}, f"error: {broken.error}",
        )
    return infos


def failed_plugins_note() -> str:
    """For an unknown name's error: the plugins that failed to load and may have registered it."""
    failed = ", ".join(dict.fromkeys(e.source.distribution for e in errors()))
    return f"; failed plugins, which may register it: {failed} (see 'testbed estimators')" if failed else ""


def unknown_estimator(name: str, where: str = "--estimator") -> InputError:
    """The error for an estimator name nobody registered (given as `where`): it lists the
    registered ones."""
    known = ", ".join(sorted(registry().estimators))
    return InputError(f"{where}: unknown estimator {name!r} (known estimators: {known}{failed_plugins_note()})")


def is_registered(name: str) -> bool:
    """Whether a plugin registered an estimator called `name` (not a failed entry point's name)."""
    return name in registry().estimators


def is_known_estimator(name: str) -> bool:
    """Whether `name` is a registered estimator or a plugin's that failed to load."""
    return is_registered(name) or any(failure.name == name for failure in registry().errors)


def make_estimator(name: str, /, **params: Any) -> Estimator:
    """A new estimator by registered name.

    Raises InputError for an unknown name or parameter or a value given that `check_params()`
    refuses, EstimatorFailure when the name belongs to a plugin that failed to load, the
    constructor raises (SystemExit too), `get_params()` cannot read the parameters back,
    `check_params()` refuses the defaults or raises anything but InputError.
    """
    reg = registry()
    if name not in reg.estimators:
        for failure in reg.errors:
            if failure.name == name:
                raise EstimatorFailure(name, f"is unavailable ({failure.source.distribution}: {failure.error})")
        raise unknown_estimator(name)
    factory = reg.estimators[name].factory
    if inspect.isclass(factory):
        known = constructor_params(factory)
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise InputError(f"--estimator {name}: unknown parameter {unknown[0]!r} (parameters: {', '.join(known)})")
    try:
        with prints_to_stderr():
            estimator = factory(**params)
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - reported against this estimator only
        raise EstimatorFailure(name, f"cannot be constructed: {describe_error(exc)}") from exc
    if not isinstance(estimator, Estimator):
        raise EstimatorFailure(name, f"factory returned {type(estimator).__name__}, not an Estimator")
    try:
        with prints_to_stderr():
            estimator.get_params()
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - e.g. a parameter not kept on its attribute
        raise EstimatorFailure(name, f"cannot report its parameters (get_params): {describe_error(exc)}") from exc
    try:
        with prints_to_stderr():
            estimator.check_params()
    except InputError as exc:  # a value out of range: bad input, before any estimator prepares
        if not params:  # no value was given: the plugin's own defaults are at fault, not the user
            raise EstimatorFailure(name, f"refuses its own defaults: {exc}") from None
        raise InputError(f"estimator {name!r}: {exc}") from None
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - reported against this estimator only
        raise EstimatorFailure(name, f"cannot check its parameters (check_params): {describe_error(exc)}") from exc
    return estimator


def parameter_defaults(name: str) -> dict[str, Any]:
    """The keyword parameters `make_estimator(name, ...)` hands to the estimator's factory, with
    their defaults (`inspect._empty` if none): a class's constructor's, or a factory function's
    own (with those of what it builds if it takes **kwargs). Raises as `make_estimator` does
    for a name that cannot be built."""
    if name not in registry().estimators:
        make_estimator(name)  # an unknown name, or a plugin that failed to load: raises
    factory = registry().estimators[name].factory
    if inspect.isclass(factory):
        return constructor_params(factory)
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):  # a callable without a signature: what it builds tells
        return make_estimator(name).get_params()
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    params = {n: p.default for n, p in signature.parameters.items() if p.kind in kinds}
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()):
        params = {**make_estimator(name).get_params(), **params}
    return params


def checked_probabilities(probs: Any, n_goals: int) -> np.ndarray:
    """`probs` as a float64 array if it is a valid distribution over `n_goals`; else ValueError."""
    if probs is None:
        raise ValueError("None (update must return the probabilities)")
    if getattr(getattr(probs, "dtype", None), "kind", "") == "c":  # float() would drop the imaginary part
        raise ValueError("complex values, expected real probabilities")
    try:
        p = np.asarray(probs, dtype=float)
    except Exception as exc:  # noqa: BLE001 - whatever the object's conversion raises
        raise ValueError(f"not a float array ({type(probs).__name__}: {describe_error(exc)})") from None
    if p.shape != (n_goals,):
        raise ValueError(f"shape {p.shape}, expected ({n_goals},)")
    # On the hot path: a few plain floats are cheaper than numpy reductions. NaN or an
    # infinity makes the sum fail the test below, so only a failure needs a closer look.
    values = p.tolist()
    total = sum(values)
    if min(values) >= 0.0 and abs(total - 1.0) <= SUM_TOLERANCE:
        return p
    if not np.isfinite(p).all():
        raise ValueError("not finite")
    if p.min() < 0.0:
        raise ValueError("negative probability")
    raise ValueError(f"sums to {total:.9g}, not 1")


def check_model_options(estimators: dict[str, Any], model_path: str | None, retrain: bool = False) -> None:
    """InputError when `--model` or `--retrain` is given and none of `estimators` can use it
    (none has a `prepare` of its own), so that no result names a model file nothing used.
    Entries that are not Estimators (ones that failed to build) leave the question open."""
    if model_path is None and not retrain:
        return
    if not all(isinstance(e, Estimator) for e in estimators.values()):
        return
    if not any(type(e).prepare is not Estimator.prepare for e in estimators.values()):
        option = "--model" if model_path is not None else "--retrain"
        raise InputError(f"{option}: none of the estimators asked for ({', '.join(estimators)}) loads or trains a model")


def run_prepare(name: str, estimator: Estimator, world: World | None, **options: Any) -> None:
    """`estimator.prepare(world, **options)`; bad input (e.g. a model file) -> InputError naming
    the estimator, any other failure -> EstimatorFailure."""
    try:
        with prints_to_stderr():
            estimator.prepare(world, **options)
    except InputError as exc:
        raise InputError(f"estimator {name!r}: {exc}") from None
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - a plugin's exit is its own failure
        raise EstimatorFailure(name, f"failed in prepare: {describe_error(exc)}") from exc


def run_reset(name: str, estimator: Estimator, goals: Sequence[str], context: Context,
              timeout: float | None = None) -> None:
    """`estimator.reset(goals, context)`, in at most `timeout` seconds if given; bad input (a
    model file for other goals, found only once the goals are known) -> InputError naming the
    estimator, as from `run_prepare`; any other failure -> EstimatorFailure."""
    try:
        with prints_to_stderr(), time_limit(timeout):
            estimator.reset(tuple(goals), context)
    except InputError as exc:
        raise InputError(f"estimator {name!r}: {exc}") from None
    except TimedOut:
        raise EstimatorFailure(name, f"ran over its {timeout:g} s time limit in reset") from None
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - a plugin's exit is its own failure
        raise EstimatorFailure(name, f"failed in reset: {describe_error(exc)}") from exc


def run_update(name: str, estimator: Estimator, step: Step, timeout: float | None = None) -> np.ndarray:
    """`estimator.update(step)`, in at most `timeout` seconds if given, checked; a raise, an
    overrun or an invalid output -> EstimatorFailure."""
    try:
        if timeout is None:  # the hot path: no context manager (about 1 us) for no limit
            probs = estimator.update(step)
        else:
            with time_limit(timeout):
                probs = estimator.update(step)
    except TimedOut:
        raise EstimatorFailure(name, f"ran over its {timeout:g} s time limit in update at t={step.t:g}") from None
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - a plugin's exit is its own failure
        raise EstimatorFailure(name, f"failed in update at t={step.t:g}: {describe_error(exc)}") from exc
    try:
        return checked_probabilities(probs, len(step.goals))
    except ValueError as exc:
        raise EstimatorFailure(name, f"returned invalid probabilities at t={step.t:g}: {exc}") from None
