"""Conformance checks for an estimator, in the spirit of scikit-learn's `check_estimator`: what a
plugin must do for the runner, its workers and the bridge to treat it as they treat the
built-ins (`testbed check NAME`, docs/plugins.md).

The checks run the estimator on two simulated trials of one world: the world's own task from
its start, and every goal in turn from another start, with indications. Each check says what
it found; a failed check does not stop the ones that do not depend on it, and those that do
are left out with a note.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from testbed.errors import InputError
from testbed.protocol import DEFAULT_RATE

if TYPE_CHECKING:
    from testbed.world import World

OPERATOR = "p1"
SEEDS = (0, 1)  # two trials: one instance running both must give the second as a fresh copy does


# Each check's id (in --json) and what it checks.
CHECKS = {
    "builds": "builds, and check_params() accepts its parameters",
    "clone": "get_params() rebuilds an estimator with the same parameters (scikit-learn's clone)",
    "prepare": "prepare(world) for the world the trials are driven in",
    "pickle": "pickles and unpickles after prepare (--jobs, Dask workers)",
    "runs": "reset() and update() run, and every update returns a distribution over the goals",
    "params": "get_params() still reports the parameters it was built with after prepare, reset and update",
    "deterministic": "the same probabilities from two copies on the same trial, here and in another process",
    "reset": "reset() starts afresh: a trial after another gives what it gives alone",
}


@dataclass(frozen=True)
class Check:
    """One check (an id of CHECKS): whether it held, and what was found."""

    id: str
    ok: bool
    detail: str = ""

    @property
    def name(self) -> str:
        """What the check checks, as CHECKS says."""
        return CHECKS[self.id]

    def as_dict(self) -> dict[str, Any]:
        """The check with its name, as `testbed check --json` prints it."""
        return {**asdict(self), "name": self.name}


@dataclass
class Report:
    """Every check of one estimator, and the mean time of its updates in the first trial (us,
    with the trial's reset and the runner's checks; a first trial also pays for warm-ups)."""

    estimator: str
    world: str
    checks: list[Check]
    update_us: float | None = None

    @property
    def ok(self) -> bool:
        """Whether every check held."""
        return all(c.ok for c in self.checks)

    def as_dict(self) -> dict[str, Any]:
        """The report as `testbed check --json` prints it."""
        return {"estimator": self.estimator, "world": self.world, "ok": self.ok,
                "checks": [c.as_dict() for c in self.checks], "update_us": self.update_us}


def _trial(world: World, index: int, scans: bool) -> tuple[list, list[str], Any]:
    """The steps, goals and context of check trial `index`: 0, the world's task from its start
    (seed SEEDS[0]); 1, every goal in turn, the world's second first, from a start drawn
    uniformly (seed SEEDS[1]). Both with the operator's indications among the steps' events,
    and with scans if `scans` (as a run gives them: only to estimators that read them)."""
    from testbed.driving import simulate_trial
    from testbed.estimator import Context
    from testbed.maps import maps_for
    from testbed.observe import observe
    from testbed.training_plan import uniform_start

    maps = maps_for(world)
    if index == 0:
        trial = simulate_trial(world, OPERATOR, SEEDS[0], indications=True, lidar=scans)
    else:
        goals = list(world.goals)
        tour = tuple(goals[1:] + goals[:1])
        start = uniform_start(world, maps, goals.index(tour[0]), np.random.default_rng(SEEDS[1]))
        trial = simulate_trial(world, OPERATOR, SEEDS[1], start_pose=start, goal_sequence=tour, indications=True,
                               lidar=scans)
    return observe(trial, maps, DEFAULT_RATE).steps, list(trial.goals), Context(positions=trial.goals, world=world, maps=maps)


def _plugin_call(call: Callable[[], Any]) -> tuple[Any, str]:
    """`call()`'s value and "", or None and what it raised (printing to stderr): the plugin's
    failure is the check's finding, but Ctrl-C and time limits still stop."""
    from testbed.errors import STOPS
    from testbed.plugins import describe_error, prints_to_stderr

    try:
        with prints_to_stderr():
            return call(), ""
    except STOPS:
        raise
    except BaseException as exc:  # noqa: BLE001 - the plugin's failure is the check's finding
        return None, describe_error(exc)


def _params_check(built: dict, estimators: dict[str, Any]) -> Check:
    """The parameters each of `estimators` ({when: estimator}) reports against those it was
    built with: prepare or a trial must not rewrite them (scikit-learn's
    check_dont_overwrite_parameters), or the results record values nobody set."""
    for when, estimator in estimators.items():
        now, error = _plugin_call(estimator.get_params)
        if now is None:
            return Check("params", False, f"after {when}: get_params() raised {error}")
        if repr(now) != repr(built):
            changed = [f"{k}: {built.get(k)!r} became {now.get(k)!r}" for k in {**built, **now}
                       if repr(built.get(k)) != repr(now.get(k))]
            return Check("params", False, f"after {when}: {'; '.join(changed)} (keep what you derive in an "
                                          "attribute of your own, e.g. tau_)")
    return Check("params", True)


def _clone_check(estimator, params: dict | None, error: str) -> Check:
    """scikit-learn's clone: the class built from `get_params()` (`params`, or the `error` it
    raised) reports the same parameters, and `sklearn.base.clone` itself takes the estimator."""
    from sklearn.base import clone as sklearn_clone

    from testbed.estimator import clone

    if params is None:
        return Check("clone", False, error)
    again, error = _plugin_call(lambda: clone(estimator).get_params())
    if again is None:
        return Check("clone", False, error)
    if repr(again) != repr(params):
        return Check("clone", False, f"{type(estimator).__name__}(**{params!r}) reports {again!r}")
    copy, error = _plugin_call(lambda: sklearn_clone(estimator))
    if copy is None:
        return Check("clone", False, f"sklearn.base.clone: {error}")
    return Check("clone", True)


def _run(name: str, estimator, trial, timeout: float | None) -> tuple[np.ndarray | None, str | None, float]:
    """The probabilities of one trial (or the error), as the runner gets them, and the mean time
    of one update (with the trial's reset) in seconds."""
    from testbed.runner import run_estimator

    steps, goals, context = trial
    started = time.perf_counter()
    try:
        outcome = run_estimator(name, estimator, steps, goals, context, timeout)
    except InputError as exc:  # the runner stops the run on it; here it is what reset found
        return None, f"InputError in reset: {exc}", 0.0
    return outcome.probabilities, outcome.error, (time.perf_counter() - started) / max(len(steps), 1)


def _same(a: np.ndarray, b: np.ndarray) -> str:
    """'' if two runs gave the same probabilities, else where they first differ."""
    if np.array_equal(a, b):
        return ""
    step = int(np.argwhere(a != b)[0][0])
    return f"they differ from update {step} on: {a[step].round(6).tolist()} vs {b[step].round(6).tolist()}"


def _in_another_process(name: str, blob: bytes, world_name: str, timeout: float | None) -> tuple[np.ndarray | None, str]:
    """The first trial's probabilities from a copy run in a fresh interpreter with another
    PYTHONHASHSEED (as a parallel worker is), or None and why not."""
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="testbed-check-") as folder:
        Path(folder, "estimator.pickle").write_bytes(blob)
        seed = "1" if os.environ.get("PYTHONHASHSEED") != "1" else "2"
        child = subprocess.run(
            [sys.executable, "-c", "import sys; from testbed.checks import run_child; run_child(*sys.argv[1:])",
             name, folder, world_name, "" if timeout is None else repr(timeout)],
            env={**os.environ, "PYTHONHASHSEED": seed}, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
        answer = Path(folder, "answer.npy")
        if child.returncode == 0 and answer.exists():
            return np.load(answer), ""
        error = Path(folder, "error.txt")
        last = (error.read_text() if error.exists() else (child.stderr.strip().splitlines() or ["no output"])[-1])
        return None, f"in another process (PYTHONHASHSEED={seed}): {last}"


def run_child(name: str, folder: str, world_name: str, timeout: str) -> None:
    """The child of `_in_another_process`: unpickle the copy in `folder`, run the first trial and
    save its probabilities there (answer.npy), or what went wrong (error.txt)."""
    import pickle

    from testbed.runner import reads_scans
    from testbed.world import load_world

    estimator = pickle.loads(Path(folder, "estimator.pickle").read_bytes())
    trial = _trial(load_world(world_name), 0, reads_scans({name: estimator}))
    out, error, _ = _run(name, estimator, trial, float(timeout) if timeout else None)
    if error is not None:
        Path(folder, "error.txt").write_text(error)
    else:
        assert out is not None  # a run without an error has its probabilities
        np.save(Path(folder, "answer.npy"), out)


def check_estimator(name: str, params: dict[str, Any] | None = None, world_name: str = "scenario1",
                    quiet: bool = True, timeout: float | None = None) -> Report:
    """Check the registered estimator `name` (built with `params`) on two trials of `world_name`,
    each call of its reset or update limited to `timeout` seconds if given. Bad input (an
    unknown name, a parameter value it refuses, a bad world) raises InputError."""
    from testbed.plugins import EstimatorFailure, make_estimator, run_prepare
    from testbed.runner import Unavailable, reads_scans, shippable, unshipped
    from testbed.world import load_world

    world = load_world(world_name)
    report = Report(name, world.name, [])
    add = report.checks.append
    try:
        estimator = make_estimator(name, **(params or {}))
    except EstimatorFailure as failure:  # an InputError (values given that are refused) goes on
        add(Check("builds", False, failure.problem))
        return report
    add(Check("builds", True))
    built, built_error = _plugin_call(estimator.get_params)
    add(_clone_check(estimator, built, built_error))
    try:
        run_prepare(name, estimator, world, quiet=quiet)
    except (EstimatorFailure, InputError) as failure:
        add(Check("prepare", False, getattr(failure, "problem", str(failure))))
        return report
    add(Check("prepare", True))
    sent = shippable({name: estimator})
    copy = unshipped(sent)[name]
    copies = not isinstance(copy, Unavailable)
    if not copies:  # the one instance runs every trial: runs and params can still be checked
        add(Check("pickle", False, f"{copy.problem}; deterministic and reset not checked (they compare copies)"))
        sent = {name: estimator}  # unshipped passes it on as it is
    else:
        add(Check("pickle", True))

    scans = reads_scans({name: estimator})
    trials = [_trial(world, index, scans) for index in range(len(SEEDS))]
    first, error, mean_update = _run(name, unshipped(sent)[name], trials[0], timeout)
    updates = sum(len(t[0]) for t in trials)
    if error is not None:
        add(Check("runs", False, error))
        return report
    one = unshipped(sent)[name]
    second, error, _ = _run(name, one, trials[1], timeout)
    if error is not None:
        add(Check("runs", False, f"{error} (second trial: every goal in turn, from another start)"))
        return report
    assert first is not None and second is not None  # runs without an error have their probabilities
    add(Check("runs", True, f"{len(trials)} trials, {updates} updates"))
    report.update_us = 1e6 * mean_update
    add(_params_check(built, {"prepare": estimator, "a trial": one}) if built is not None
        else Check("params", False, "get_params() raised before prepare (see clone)"))
    if not copies:
        return report

    again, error, _ = _run(name, unshipped(sent)[name], trials[0], timeout)
    if error:
        found = error
    else:
        assert again is not None
        found = _same(first, again)
    if found and not error:
        found += " (a random draw without a seed of its own, or state the copies share: a class or module attribute?)"
    elif not found:
        blob = sent[name]
        assert isinstance(blob, bytes)  # the copies are shippable's pickles
        elsewhere, found = _in_another_process(name, blob, world_name, timeout)
        differ = "" if elsewhere is None else _same(first, elsewhere)
        if differ:
            found = (f"in another process {differ} (hash() of a string differs between processes: iterate over "
                     "the goals in their order, not over a set)")
    if found:
        add(Check("deterministic", False, f"{found}; reset not checked (it compares two runs)"))
        return report
    add(Check("deterministic", True))
    one = unshipped(sent)[name]
    _run(name, one, trials[0], timeout)
    carried, error, _ = _run(name, one, trials[1], timeout)
    if error:
        found = error
    else:
        assert carried is not None
        found = _same(second, carried)
    add(Check("reset", not found,
              found and f"{found} (state kept from the trial before? set it all in reset)"))
    return report
