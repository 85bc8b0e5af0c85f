"""The scenario runner: simulate (or read) each trial once, feed every estimator the identical
observation stream, and score the probabilities."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator

import numpy as np

from testbed.metrics import TrialScore, score_labelled, summarise
from testbed.protocol import DEFAULT_RATE

if TYPE_CHECKING:
    from testbed.estimator import Context, Estimator
    from testbed.features import Step
    from testbed.trial import Trial
    from testbed.world import World


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run: trial `index` of `operator` in `world` under evaluation seed
    `base_seed` (--seed), or the trial in `bag`. The world travels loaded, so every trial of a
    run has the same one, whatever becomes of its file meanwhile."""

    world: World = field(hash=False)  # (a World, with its goals' dict, has no hash)
    label: str
    operator: str = ""
    bag: str | None = None
    odom_topic: str = "/odom"
    index: int = 0
    base_seed: int = 0

    @property
    def seed(self) -> int:
        """The simulated trial's own seed (`trial_seed`)."""
        return trial_seed(self.base_seed, self.operator, self.index)


@dataclass
class EstimatorOutcome:
    """One estimator on one trial: probabilities per step, or the error that stopped it."""

    probabilities: np.ndarray | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the estimator ran the trial through (its probabilities are set)."""
        return self.error is None


@dataclass(frozen=True)
class Unavailable:
    """Stands in for an estimator that could not be built or prepared."""

    problem: str


@dataclass
class TrialResult:
    """One trial scored by every estimator."""

    label: str
    operator: str
    seed: int | None  # None: a bag recorded elsewhere
    goals: list[str]
    t: np.ndarray
    labels: np.ndarray
    digest: str
    outcomes: dict[str, EstimatorOutcome]
    duration: float
    bag: str | None = None
    end: str | None = None  # how the drive ended: "reached", "max_time" (None: a bag recorded elsewhere)
    notes: tuple[str, ...] = ()  # what reading its bag left out, and why
    backups: int = 0  # how often the operator backed up from an obstacle it was pressed against
    _scores: dict[str, TrialScore | None] = field(default_factory=dict, repr=False, compare=False)

    def score(self, name: str) -> TrialScore | None:
        """One estimator's scores over the steps whose true goal is known, or None if it
        failed here or no step is labelled."""
        if name not in self._scores:
            outcome = self.outcomes[name]
            if outcome.ok:
                assert outcome.probabilities is not None  # an outcome without an error has them
                self._scores[name] = score_labelled(outcome.probabilities, self.labels)
            else:
                self._scores[name] = None
        return self._scores[name]


@dataclass
class RunResult:
    """All trials of one world, with the estimators in the order they were asked for."""

    world: str
    estimators: list[str]
    trials: list[TrialResult] = field(default_factory=list)
    parameters: dict[str, dict] = field(default_factory=dict)  # each estimator's, as run
    set_params: dict[str, dict] = field(default_factory=dict)  # the ones set with --param
    provenance: dict = field(default_factory=dict)  # how the trials were made (`provenance`)

    def failures(self) -> list[tuple[str, str, str]]:
        """(estimator, trial, error) for every failed estimator run."""
        return [(n, tr.label, error) for tr in self.trials for n in self.estimators
                if (error := tr.outcomes[n].error) is not None]

    def per_trial(self, name: str) -> list[dict]:
        """Estimator `name`'s score in every trial (trial, operator, seed, bag, accuracy %,
        log_loss), or the error that left the trial unscored."""
        rows = []
        for tr in self.trials:
            s = tr.score(name)
            row: dict[str, Any] = {"trial": tr.label, "operator": tr.operator, "seed": tr.seed}
            if tr.bag:
                row["bag"] = tr.bag
            if s is not None:
                row.update(accuracy=100.0 * s.accuracy, log_loss=s.log_loss)
            else:
                row["error"] = tr.outcomes[name].error or "no ground truth in this trial"
            rows.append(row)
        return rows

    def summary(self, name: str) -> dict:
        """{"accuracy": {"mean", "sd"}, "log_loss": {"mean", "sd"}, "n": trials scored, "trials": [...]}."""
        scored = [s for tr in self.trials if (s := tr.score(name)) is not None]
        return {**summarise(scored), "n": len(scored), "trials": self.per_trial(name)}

    def as_dict(self) -> dict:
        """The run as results.json has it: world, trials, each estimator's summary, the
        parameters and how the run was made."""
        return {
            "world": self.world,
            "trials": len(self.trials),
            "estimators": {n: self.summary(n) for n in self.estimators},
            "parameters": self.parameters,
            "run": self.provenance,
        }

    def scored_trials(self, *names: str) -> int:
        """How many trials every one of `names` scored (the others failed or had no ground truth)."""
        return sum(all(tr.score(n) is not None for n in names) for tr in self.trials)

    def metric_values(self, name: str, metric: str) -> np.ndarray:
        """Per-trial values of one metric, NaN where the estimator failed."""
        scale = 100.0 if metric == "accuracy" else 1.0
        return np.array([np.nan if (s := tr.score(name)) is None else scale * getattr(s, metric)
                         for tr in self.trials])


def provenance(worlds: Iterable, *, rate: float, seed: int | None = None, operators: Iterable[str] = (),
               trials_per_operator: int | None = None, bags: Iterable[str | Path] = (),
               model_path: str | Path | None = None) -> dict:
    """What a results file needs to say how it was made, beyond the estimators' parameters:
    the testbed version, each world's digest, the rate, and the protocol (seed, operators,
    trials per operator) or the bags read; with `--model`, that file and its SHA-256 (the
    training settings are in the file)."""
    from testbed import __version__

    out: dict = {"testbed": __version__, "worlds": {w.name: w.digest for w in worlds}, "rate": rate}
    bags = [str(b) for b in bags]
    if bags:
        out["bags"] = bags
    else:
        out.update(seed=seed, operators=list(operators), trials_per_operator=trials_per_operator)
    if model_path is not None:
        path = Path(model_path)
        out["model"] = {"file": str(path),
                        "sha256": hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None}
    return out


def trial_seed(seed: int, operator: str, index: int) -> int:
    """The evaluation seed of trial `index` of `operator`: below 2**31, so it never meets the
    training namespace (see testbed.training)."""
    digest = hashlib.sha256(f"evaluation:{seed}:{operator}:{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def protocol_trial(world: World, operator: str, base_seed: int, index: int, lidar: bool = True) -> Trial:
    """Trial `index` of `operator` under evaluation seed `base_seed`, driven, as `record` and
    `run` drive it; its metadata says where it came from (seed, trial_index, base_seed)."""
    from testbed.driving import simulate_trial

    trial = simulate_trial(world, operator, trial_seed(base_seed, operator, index), lidar=lidar, trial_index=index)
    trial.meta["base_seed"] = base_seed
    return trial


def protocol_specs(world: World | str, operators: Iterable[str], trials_per_operator: int,
                   seed: int) -> list[TrialSpec]:
    """The published protocol: every operator drives `trials_per_operator` trials in `world`
    (a World, or a name or path to load once)."""
    from testbed.world import as_world

    world = as_world(world)
    return [
        TrialSpec(world=world, label=f"{op}-{k:02d}", operator=op, index=k, base_seed=seed)
        for op in operators
        for k in range(trials_per_operator)
    ]


def bag_specs(world: World | str, paths: Iterable[str | Path], odom_topic: str = "/odom") -> list[TrialSpec]:
    """One trial per recorded bag, labelled by the file's name, its odometry read from `odom_topic`."""
    from testbed.world import as_world

    world = as_world(world)
    return [TrialSpec(world=world, label=Path(p).stem, bag=str(p), odom_topic=odom_topic) for p in paths]


def bag_name(world: str, operator: str, seed: int, index: int) -> str:
    """The file name of trial `index` of `operator` under base seed `seed`, as `record` and
    `run --save-bags` write it: one folder can hold the trials of several seeds."""
    return f"{world}-{operator}-s{seed}-{index:03d}.bag"


def saved_bag(folder: str | Path, spec: TrialSpec) -> Path:
    """Where `execute_trial` keeps the simulated trial `spec` as a bag (`--save-bags folder`)."""
    return Path(folder) / bag_name(spec.world.name, spec.operator, spec.base_seed, spec.index)


def run_estimator(name: str, estimator: Estimator | Unavailable, steps: list[Step], goals: list[str], context: Context,
                  timeout: float | None = None) -> EstimatorOutcome:
    """Run one estimator over one trial; what it raises or returns invalid, or a call of it
    longer than `timeout` seconds, becomes its error (`testbed.plugins.run_reset` /
    `run_update`, as every runner reports it), but for bad input found in `reset` (an
    InputError, e.g. a model file for other goals)."""
    from testbed.plugins import EstimatorFailure, prints_to_stderr, run_reset, run_update

    if isinstance(estimator, Unavailable):
        return EstimatorOutcome(None, estimator.problem)
    out = np.empty((len(steps), len(goals)))
    try:
        run_reset(name, estimator, goals, context, timeout)
        with prints_to_stderr():
            for i, step in enumerate(steps):
                out[i] = run_update(name, estimator, step, timeout)
    except EstimatorFailure as failure:
        return EstimatorOutcome(None, failure.problem)
    return EstimatorOutcome(out)


def execute_trial(spec: TrialSpec, estimators: dict, rate: float, lidar: bool = True,
                  save_bags: str | None = None, timeout: float | None = None) -> TrialResult:
    """Simulate or read one trial, observe it once and hand the same steps to every estimator
    (each call of one limited to `timeout` seconds if given)."""
    from testbed.estimator import Context
    from testbed.maps import maps_for
    from testbed.observe import observe

    world = spec.world
    if spec.bag is None:
        trial = protocol_trial(world, spec.operator, spec.base_seed, spec.index, lidar=lidar)
        if save_bags:
            from bridges.bag import write_trial_bag

            write_trial_bag(trial, saved_bag(save_bags, spec), scan=lidar)
    else:
        from bridges.bag import read_any_bag

        trial = read_any_bag(spec.bag, world=world, odom_topic=spec.odom_topic)
    maps = maps_for(world)
    obs = observe(trial, maps, rate)
    digest = obs.digest()  # of the steps as the estimators are shown them
    goals = list(trial.goals)
    context = Context(positions=dict(trial.goals), world=world, maps=maps)
    outcomes = {name: run_estimator(name, est, obs.steps, goals, context, timeout)
                for name, est in estimators.items()}
    return TrialResult(
        label=spec.label, operator=spec.operator or trial.operator,
        seed=trial.seed,  # a recorded trial's own seed
        goals=goals, t=obs.t, labels=obs.labels, digest=digest, outcomes=outcomes,
        duration=trial.duration, bag=spec.bag, end=trial.meta.get("end"), notes=tuple(trial.meta.get("notes", ())),
        backups=int(trial.meta.get("backups", 0)),
    )


def pickled(obj: object) -> bytes:
    """`obj` pickled as joblib sends it to its workers: by cloudpickle when it is installed."""
    try:
        from cloudpickle import dumps
    except ImportError:
        from pickle import dumps
    return dumps(obj)


def shippable(estimators: dict, *, in_process: bool = False) -> dict[str, bytes | object]:
    """Each prepared estimator `pickled`, so that every trial unpickles a copy of its own
    (`unshipped`): nothing an estimator keeps from one trial to the next, such as state its
    `reset` forgets to clear, can change another trial's results, and the results are the same
    whatever --jobs is. One that cannot be pickled (it holds a lock, a socket, ...) or
    unpickled is sent as Unavailable, saying so, and the others still run; `in_process` (the
    trials run here, one after another) keeps it as it is instead, to run every trial on that
    one instance, and stderr says that what it keeps from one trial is not reset for the next."""
    import sys
    from pickle import loads

    from testbed.errors import STOPS
    from testbed.plugins import describe_error, prints_to_stderr

    out: dict[str, bytes | object] = {}
    for name, est in estimators.items():
        try:
            with prints_to_stderr():
                out[name] = blob = pickled(est)
                loads(blob)  # a __setstate__ that always fails is told here, once, to run with --jobs 1
        except STOPS:
            raise
        except BaseException as exc:  # noqa: BLE001 - whatever (un)pickling raises, the estimator stays here
            if in_process:
                out[name] = est
                print(f"testbed: estimator {name!r} cannot be copied for each trial ({describe_error(exc)}): "
                      "its trials share one instance, so what its reset does not clear carries over", file=sys.stderr)
            else:
                out[name] = pickled(Unavailable(
                    f"cannot be sent to the parallel workers ({describe_error(exc)}); run it with --jobs 1"))
    return out


def unshipped(shipped: dict[str, bytes | object]) -> dict:
    """The estimators sent `shippable`, unpickled one at a time: what their plugin prints when
    a worker imports it goes to stderr, not into the command's output, and one that cannot be
    unpickled (its plugin is not installed in the worker) becomes Unavailable while the others
    run."""
    from pickle import loads

    from testbed.errors import STOPS
    from testbed.plugins import describe_error, prints_to_stderr

    estimators = {}
    for name, blob in shipped.items():
        try:
            with prints_to_stderr():
                estimators[name] = loads(blob) if isinstance(blob, bytes) else blob
        except STOPS:
            raise
        except BaseException as exc:  # noqa: BLE001 - whatever unpickling raises, the trial still runs
            estimators[name] = Unavailable(f"cannot be unpickled in a parallel worker ({describe_error(exc)}); "
                                           "install its plugin there or run it with --jobs 1")
    return estimators


def execute_shipped_trial(spec: TrialSpec, shipped: dict[str, bytes | object], rate: float, lidar: bool = True,
                          save_bags: str | None = None, timeout: float | None = None) -> TrialResult:
    """`execute_trial` with fresh copies of the estimators sent `shippable`."""
    return execute_trial(spec, unshipped(shipped), rate, lidar, save_bags, timeout)


def reads_scans(estimators: dict) -> bool:
    """Whether any usable estimator reads `step.scan` (`Estimator.uses_scan`, True unless it
    says otherwise)."""
    return any(getattr(e, "uses_scan", True) for e in estimators.values() if not isinstance(e, Unavailable))


def run_trials(specs: list[TrialSpec], estimators: dict, *, rate: float = DEFAULT_RATE, jobs: int = 1,
               lidar: bool | None = None, save_bags: str | None = None, backend: str = "loky",
               timeout: float | None = None,
               progress: Callable[[TrialResult], None] | None = None) -> Iterator[TrialResult]:
    """Run trials in parallel through joblib; results come back in the order of `specs`, and
    are identical whatever `jobs` is (each trial is seeded on its own and runs its own copies
    of the estimators, `shippable`). With `timeout`, an
    estimator call longer than that many seconds drops the estimator from its trial; it needs
    the trials to run in a main thread (here, or in loky's worker processes). Simulated trials
    take scans when `lidar` says so; by default when bags are saved or an estimator reads them
    (the operators never do, so the trials are the same either way)."""
    from testbed.parallel import ordered_map

    if lidar is None:
        lidar = bool(save_bags) or reads_scans(estimators)
    n_jobs = max(1, min(jobs, len(specs)))  # no more workers than trials
    trial: Callable[..., TrialResult]
    trial, sent = execute_trial, estimators
    if len(specs) > 1:  # every trial runs its own copies, here or in a worker
        trial, sent = execute_shipped_trial, shippable(estimators, in_process=n_jobs == 1)
    calls = ((s, sent, rate, lidar, save_bags, timeout) for s in specs)
    for result in ordered_map(trial, calls, n_jobs, None if backend == "dask" else backend):
        if progress:
            progress(result)
        yield result


def check_model_file(model_path: str | None, retrain: bool, outputs: Iterable[str | Path] = ()) -> None:
    """A `--model` file to train into (`retrain`) must be writable, before any training, and
    none of the command's other `outputs`; one to be read is an input of the command, which no
    output may replace."""
    from testbed.errors import InputError
    from testbed.files import note_input, output_file

    if retrain and model_path is not None:
        output_file(model_path)
        if any(os.path.realpath(model_path) == os.path.realpath(o) for o in outputs):
            raise InputError(f"--model: {model_path} is also one of --out's files: the results would replace the model "
                             "trained into it")
    elif model_path is not None and os.path.lexists(model_path):
        note_input(model_path)


def check_out_folder(out_dir: str | Path, names: Iterable[str], model_path: str | None, retrain: bool) -> None:
    """Before the work: the files `names` can be written into `out_dir` (`files.check_output_names`),
    and the `--model` file is neither one of them when trained into nor replaced when read."""
    from testbed.files import check_output_names

    names = list(names)
    check_model_file(model_path, retrain, [Path(out_dir) / name for name in names])
    check_output_names(out_dir, names)


def prepare_estimators(names: list[str], world: World | None, *, params: dict[str, dict] | None = None,
                       model_path: str | None = None, retrain: bool = False, quiet: bool = False,
                       implied: Iterable[str] = ()) -> dict:
    """Build every estimator by name, with its `params` if any, and let learned ones load or
    train what they need; one that fails here stays in the result as Unavailable, reported in
    every trial. So does one of the `implied` (brought in by `--estimator all`, not named) that
    refuses the input in `prepare` (e.g. MLOII without a world to train in), which is bad input
    (InputError) for one named."""
    from testbed.errors import InputError
    from testbed.plugins import EstimatorFailure, check_model_options, make_estimator, run_prepare

    check_model_file(model_path, retrain)
    built: dict[str, Estimator | Unavailable] = {}
    for name in names:  # every one built (and its parameters checked) before any prepares
        try:
            built[name] = make_estimator(name, **(params or {}).get(name, {}))
        except EstimatorFailure as failure:
            built[name] = Unavailable(failure.problem)
    check_model_options(built, model_path, retrain)
    for name, est in built.items():
        if isinstance(est, Unavailable):
            continue
        try:
            run_prepare(name, est, world, model_path=model_path, retrain=retrain, quiet=quiet)
        except EstimatorFailure as failure:
            built[name] = Unavailable(failure.problem)
        except InputError as exc:
            if name not in implied:
                raise
            built[name] = Unavailable(str(exc).removeprefix(f"estimator {name!r}: "))
    return built


def parameters_of(estimators: dict, params: dict[str, dict] | None = None) -> dict[str, dict]:
    """Each prepared estimator's parameters for the results: what `get_params()` reports, with
    the ones set (`params`) over them, since a factory function's own parameters are not the
    estimator's (only those set, where it is Unavailable)."""
    from testbed.plugins import jsonable, prints_to_stderr

    given = params or {}
    with prints_to_stderr():
        reported: dict[str, dict[str, Any]] = {
            name: {} if isinstance(est, Unavailable) else est.get_params() for name, est in estimators.items()}
    return {name: {k: jsonable(v) for k, v in {**reported[name], **given.get(name, {})}.items()}
            for name in estimators}


def resolve_estimators(requested: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Expand `all` (the estimators whose status is ok) and check every name: an unknown one
    is bad input; a registered one that cannot load stays in, to be reported in the results
    (`prepare_estimators`) while the others run. Returns the names and, when `all` was asked
    for, the estimators (and failed entry points) it leaves out, whose status is not ok."""
    from testbed.plugins import ALL, estimator_infos, is_known_estimator, is_registered, unknown_estimator

    requested = requested or (ALL,)
    # Only `all` builds every estimator to learn which are ok: a plugin nobody asked for
    # must not slow down or stop a run of the others.
    infos = estimator_infos() if ALL in requested else {}
    ok = [n for n, info in infos.items() if info.status == "ok"]
    names: list[str] = []
    for name in requested:
        for n in ok if name == ALL else [name]:
            if not is_known_estimator(n):
                raise unknown_estimator(n)
            if n not in names:
                names.append(n)
    left_out = [n if is_registered(n) else f"{info.name} ({info.distribution})"  # a failed entry point: whose
                for n, info in infos.items() if info.status != "ok"]
    return names, left_out
