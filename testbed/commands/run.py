"""`testbed run`: every estimator on the same replayed trials of one world."""

from __future__ import annotations

import functools
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator_or_all, complete_operators, complete_world
from testbed.commands.paths import PathOption
from testbed.errors import InputError, RunFailed
from testbed.protocol import MAX_TRIALS, PROTOCOL_OPERATORS, PROTOCOL_TRIALS_PER_OPERATOR

if TYPE_CHECKING:
    from tqdm import tqdm

    from testbed.runner import RunResult, TrialSpec
    from testbed.world import World

MIN_RATE = 0.01  # Hz: a rate of 1e-300 Hz has no update period
PRESSED_BACKUPS = 2  # back-ups from an obstacle that make a trial worth a note


def parse_operators(value: str) -> list[str]:
    """The profile names of an --operators value (comma-separated); InputError when there are
    none, one is empty or one is given twice (its trials would be counted twice)."""
    names = [v.strip() for v in value.split(",")]
    if not any(names):
        raise InputError("--operators: expected a comma-separated list of operator profiles")
    if not all(names):
        raise InputError(f"--operators: an empty name in {value!r}")
    twice = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if twice is not None:
        raise InputError(f"--operators: {twice} is given twice (each operator drives its trials once)")
    return names


def check_count(option: str, value: int) -> None:
    """A number of trials: 1 to MAX_TRIALS; InputError naming the option if not."""
    if not 1 <= value <= MAX_TRIALS:
        raise InputError(f"{option}: expected 1 to {MAX_TRIALS:,}, got {value}")


param_option = click.option(
    "--param", "param_values", multiple=True, metavar="ESTIMATOR.NAME=VALUE",
    help="Set a parameter of an estimator, e.g. boir.switch_prob=0.1 (repeatable; see 'testbed estimators').")


timeout_option = click.option(
    "--timeout", type=float, default=None, metavar="SECONDS",
    help="Drop an estimator from a trial when one call of it (reset or update) takes longer than this.")


def check_timeout_option(timeout: float | None, backend: str = "loky") -> None:
    """Validate --timeout before any work: a positive number of seconds, and a backend whose
    trials run in a main thread (the limit is kept with SIGALRM)."""
    from testbed.time_limit import check_timeout

    if timeout is not None and backend == "dask":
        raise InputError("--timeout: not with --backend dask, whose workers run trials in threads "
                         "(the limit needs a main thread)")
    try:
        check_timeout(timeout)
    except ValueError as exc:
        raise InputError(f"--timeout: {exc}") from None


def trial_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The trial options `run` and `compare` share."""
    options = [
        click.option("--operators", default=",".join(PROTOCOL_OPERATORS), show_default=True,
                     help="Comma-separated synthetic operator profiles.", shell_complete=complete_operators),
        click.option("--trials-per-operator", type=int, default=PROTOCOL_TRIALS_PER_OPERATOR, show_default=True,
                     help="Trials each operator drives (the published protocol: 4 x 5)."),
        click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
                     help="Seed of the evaluation trials."),
        click.option("--rate", type=float, default=10.0, show_default=True, help="Estimator update rate (Hz)."),
        timeout_option,
        click.option("--jobs", type=int, default=None, help="Trials run in parallel (default: all cores)."),
        click.option("--backend", type=click.Choice(["loky", "dask"]), default="loky", show_default=True,
                     help="joblib backend; dask runs trials on a Dask cluster."),
        click.option("--scheduler", default=None, help="Dask scheduler address (with --backend dask)."),
        click.option("--model", "model_path", type=PathOption(dir_okay=False), default=None,
                     help="Use this model file for learned estimators."),
        click.option("--retrain", is_flag=True, help="Retrain learned estimators' models."),
        click.option("--json", "as_json", is_flag=True, help="Print the results as JSON."),
        click.option("--quiet", is_flag=True, help="No progress bars."),
    ]
    return functools.reduce(lambda f, opt: opt(f), reversed(options), fn)


MAX_JOBS = 1024
"""The most trials in flight at once that --jobs may ask for (worker processes, or a Dask
cluster's tasks); a typo such as --jobs 1000000 would start a process per trial."""


def check_trial_options(operators: str, trials_per_operator: int, rate: float, jobs: int | None) -> tuple[list[str], int]:
    """Validate the shared options; returns (operator names, jobs)."""
    from testbed.operators import get_profile

    names = parse_operators(operators)
    for name in names:
        get_profile(name, "--operators")
    check_count("--trials-per-operator", trials_per_operator)
    if not MIN_RATE <= rate <= 50:
        raise InputError(f"--rate: expected a rate from {MIN_RATE:g} to 50 Hz, got {rate:g}")
    if jobs is None:
        jobs = min(os.cpu_count() or 1, MAX_JOBS)
    if not 1 <= jobs <= MAX_JOBS:
        raise InputError(f"--jobs: expected 1 to {MAX_JOBS:,}, got {jobs}")
    return names, jobs


DASK_SCHEMES = ("tcp", "tls", "ws", "wss")  # the ones whose host and port can be read before connecting


def check_backend(backend: str, scheduler: str | None) -> None:
    """Validate --backend and --scheduler before any work (a model may train first)."""
    if backend != "dask":
        if scheduler:
            raise InputError("--scheduler: only used with --backend dask")
        return
    try:
        from distributed.comm.addressing import get_address_host_port, normalize_address
    except ImportError:
        raise InputError("--backend dask: dask is not installed (pip install '.[dask]' in testbed's clone; docs/scaling.md)") from None
    if not scheduler:
        raise InputError("--backend dask: give the scheduler address with --scheduler tcp://HOST:PORT")
    scheme = scheduler.split("://", 1)[0] if "://" in scheduler else "tcp"
    if scheme == "ucx":  # read by its own backend, if installed, when connecting
        return
    if scheme not in DASK_SCHEMES:
        raise InputError(f"--scheduler: unknown address scheme {scheme!r} in {scheduler!r} "
                         f"(expected {', '.join(DASK_SCHEMES)} or ucx, e.g. tcp://HOST:PORT)")
    try:
        _, port = get_address_host_port(normalize_address(scheduler))
    except ValueError as exc:
        raise InputError(f"--scheduler: {scheduler!r} is not a scheduler address ({exc}); "
                         "expected e.g. tcp://HOST:PORT") from None
    if not 1 <= port <= 65535:
        raise InputError(f"--scheduler: port {port} in {scheduler!r} is not from 1 to 65535")


def progress_bar(total: int, desc: str, quiet: bool) -> tqdm:
    """A tqdm bar over `total` trials on stderr, gone when done; nothing with `quiet`."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="trial", disable=quiet, leave=False, dynamic_ncols=True)


def run_world(world: World | str, names: list[str], specs: list[TrialSpec], *, rate: float, jobs: int, backend: str,
              scheduler: str | None, model_path: str | None, retrain: bool, quiet: bool,
              save_bags: str | None = None, params: dict[str, dict] | None = None,
              timeout: float | None = None) -> RunResult:
    """Prepare the estimators for one world (a World, or a name or path to load) and run its
    trials; returns a RunResult. With `save_bags`, no partial bag is left there, whatever stops
    the run."""
    from concurrent.futures.process import BrokenProcessPool

    from bridges.bag import remove_partial_bags
    from testbed.files import check_output_names
    from testbed.plugins import describe_error
    from testbed.runner import RunResult, parameters_of, prepare_estimators, run_trials, saved_bag
    from testbed.world import as_world

    world = as_world(world)
    bags = [saved_bag(save_bags, s) for s in specs if s.bag is None] if save_bags else []
    if save_bags and bags:
        check_output_names(save_bags, [path.name for path in bags])
    try:
        with _backend(backend, scheduler) as cluster:  # a scheduler that cannot be reached is told first
            estimators = prepare_estimators(names, world, params=params, model_path=model_path, retrain=retrain,
                                            quiet=quiet)
            result = RunResult(world=world.name, estimators=names, parameters=parameters_of(estimators, params),
                               set_params=params or {})
            # the bar is cleared on the way out, also when a trial's bag is bad input, whose line
            # would otherwise continue the bar's
            with progress_bar(len(specs), f"{world.name} trials", quiet) as bar, cluster.trials():
                for trial in run_trials(specs, estimators, rate=rate, jobs=jobs, save_bags=save_bags,
                                        backend=backend, timeout=timeout, progress=lambda _: bar.update(1)):
                    result.trials.append(trial)
    except BrokenProcessPool as exc:  # e.g. a segfault in an estimator's native code
        raise RunFailed(f"{world.name}: a parallel worker process died running a trial ({describe_error(exc)}); "
                        "no results were kept: run the estimators one at a time to find the one that crashes") from None
    finally:  # a worker killed mid-write (another trial failed, Ctrl-C) leaves its temporary bag
        for path in bags:
            remove_partial_bags(path)
    return result


class _backend:
    """A Dask cluster when asked for one: connected on entering (an unreachable scheduler is
    bad input before any work), joblib routed through it only within `trials()` (training in
    `prepare` keeps to this machine)."""

    def __init__(self, backend: str, scheduler: str | None):
        self.backend, self.scheduler, self.client = backend, scheduler, None

    def __enter__(self):
        if self.backend != "dask":
            return self
        check_backend(self.backend, self.scheduler)
        from dask.distributed import Client

        try:
            self.client = Client(self.scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler: cannot reach {self.scheduler} ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - a server that is no Dask scheduler, a scheme not installed
            problem = (str(exc).splitlines() or [""])[0][:200]
            raise InputError(f"--scheduler: {self.scheduler} does not answer as a Dask scheduler "
                             f"({type(exc).__name__}: {problem})") from None
        return self

    def trials(self):
        """The block in which joblib runs trials: on the cluster with Dask, else as it would."""
        from contextlib import nullcontext

        from joblib import parallel_backend

        return parallel_backend("dask") if self.client is not None else nullcontext()

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        return False


def _first_five(items: list[str]) -> str:
    return ", ".join(items[:5]) + (", ..." if len(items) > 5 else "")


def report_trial_notes(result: RunResult) -> None:
    """Warnings about the trials themselves: what reading a bag left out, drives that ended at
    the time limit (an operator stuck, e.g. at a gap too narrow for the robot) and runs where
    no step has a true goal."""
    for tr in result.trials:
        for note in tr.notes:
            click.echo(f"testbed: {tr.bag}: {note}", err=True)
    pressed = sorted((tr for tr in result.trials if tr.backups >= PRESSED_BACKUPS), key=lambda tr: -tr.backups)
    if pressed:
        shown = _first_five([f"{tr.label} {tr.backups}x" for tr in pressed])
        click.echo(f"testbed: {result.world}: in {len(pressed)} of {len(result.trials)} trials the operator backed "
                   f"up from an obstacle it was pressed against {PRESSED_BACKUPS} or more times ({shown}); see "
                   "docs/operators.md", err=True)
    stuck = [tr.label for tr in result.trials if tr.end == "max_time"]
    if stuck:
        shown = _first_five(stuck)
        click.echo(f"testbed: {result.world}: {len(stuck)} of {len(result.trials)} trials ended at the time limit "
                   f"before the operator reached its goal ({shown}): stuck, e.g. at a gap too narrow for the "
                   "robot?", err=True)
    if not any((tr.labels >= 0).any() for tr in result.trials):
        click.echo("testbed: no step of any trial has a true goal (a bag without /intent/true_goal?), so "
                   "nothing was scored", err=True)


def report_left_out(left_out: list[str]) -> None:
    """Say which estimators `--estimator all` leaves out, as their status is not ok."""
    if left_out:
        click.echo(f"testbed: --estimator all leaves out {', '.join(left_out)}, whose status is not ok "
                   "(see 'testbed estimators')", err=True)


def report_failures(result: RunResult, name_world: bool = False) -> None:
    """One line per estimator and error (`report_grouped_failures`) over the run's trials,
    naming the world when several are run (compare)."""
    report_grouped_failures(result.failures(), len(result.trials), "trial",
                            f" in {result.world}" if name_world else "")


def report_grouped_failures(failures: Iterable[tuple[str, str, str]], total: int, unit: str, scope: str = "") -> None:
    """One line per estimator and error, from (estimator, trial or file, error): the same failure
    in several of the `total` trials or files (`unit`; the same message but for its time) is
    listed once, as in its first, followed by `scope` (where they ran); the other estimators' results
    stand."""
    runs: dict[tuple[str, str], list[tuple[str, str]]] = {}  # (where, error) by (estimator, error less time)
    for name, where, error in failures:
        runs.setdefault((name, re.sub(r" at t=[^: ]+", "", error, count=1)), []).append((where, error))
    for (name, _), failed in runs.items():
        places = [w for w, _ in failed]
        error = failed[0][1]
        if len(places) == 1:
            which = f"{unit} {places[0]}"
        elif len(places) == total:
            which = f"all {total} {unit}s"
        else:
            which = f"{len(places)} of {total} {unit}s, first {places[0]}"
        click.echo(f"testbed: estimator {name!r} {error} ({which}{scope})", err=True)


def recorded_bags(folder: str) -> list[Path]:
    """The .bag files of a --bags folder but hidden ones, sorted; InputError when there is no
    such folder, none is in it, or a folder there is named like one. (Two files of one
    recording are found when their odometry is checked: `checked_bags`.)"""
    if not Path(folder).is_dir():
        raise InputError(f"{folder}: no such folder")
    paths = sorted(p for p in Path(folder).glob("*.bag") if not p.name.startswith("."))  # (macOS's ._ files)
    if not paths:
        raise InputError(f"{folder}: no .bag files in this folder")
    for path in paths:
        if not path.is_file():
            raise InputError(f"{path}: not a file")
    return paths


def recorded_trials(paths: list[str] | list[Path], world: World | None = None,
                    odom_topic: str = "/odom") -> tuple[World, list[TrialSpec]]:
    """The world and trials of recorded bags, checked before any estimator trains: `world`, or
    the one testbed bags name (a foreign bag is refused, asking for --world), whose maps are
    built, and every bag (`checked_bags`)."""
    from testbed.maps import maps_for
    from testbed.runner import bag_specs

    if world is None:
        from bridges.bag import bags_world

        world = bags_world(paths)
    specs = bag_specs(world, paths, odom_topic)
    maps_for(world)  # a world no trial can be driven in is refused before any folder is made
    checked_bags(specs, world)
    return world, specs


def checked_bags(specs: list[TrialSpec], world: World) -> None:
    """Each recorded trial's bag checked before any estimator trains (`check_recorded_bag`);
    InputError when two hold one recording (a link, a copy, or one compressed, reindexed or
    filtered: it would count as two trials)."""
    from bridges.bag import check_recorded_bag

    seen: dict[str, str] = {}
    for spec in specs:
        assert spec.bag is not None  # bag_specs gives each spec its bag
        digest = check_recorded_bag(spec.bag, world, spec.odom_topic)
        if digest in seen:
            raise InputError(f"{spec.bag}: the same recording as {Path(seen[digest]).name} (its odometry is "
                             "identical; each bag is one trial)")
        seen[digest] = spec.bag


def refuse_simulation_options(source: str) -> None:
    """The options that only shape simulated trials, given with recorded ones: they would be
    ignored, so they are refused."""
    ctx = click.get_current_context()
    for param in ("operators", "trials_per_operator", "seed", "save_bags"):
        if _given(ctx, param):
            option = "--" + param.replace("_", "-")
            raise InputError(f"{option}: for simulated trials only; {source} gives recorded ones")


def _given(ctx: click.Context, param: str) -> bool:
    """Whether the user gave option `param` (not left it at its default)."""
    return ctx.get_parameter_source(param) not in (None, click.core.ParameterSource.DEFAULT)


@click.command(cls=Command)
@click.option("--world", "world_name", default=None, help="World name or path to a YAML world file.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--estimator", "-e", "estimators", multiple=True,
              help="Estimator name (repeatable), or 'all' [default: all].",
              shell_complete=complete_estimator_or_all)
@param_option
@trial_options
@click.option("--bags", "bags_dir", type=PathOption(file_okay=False), default=None,
              help="Score the trials recorded earlier in this folder instead of simulating.")
@click.option("--save-bags", type=PathOption(readable=False, file_okay=False), default=None, help="Keep the simulated trials as bags here.")
@click.option("--bag", "bag_file", type=PathOption(dir_okay=False), default=None,
              help="Score one bag: a testbed one, or one recorded elsewhere (goals from --world).")
@click.option("--odom-topic", default="/odom", show_default=True, help="Odometry topic of --bag or --bags.")
@click.option("--out", "out_dir", type=PathOption(readable=False, file_okay=False), default=None,
              help="Write results.json, per-trial CSVs and plots here.")
def run(world_name: str | None, estimators: tuple[str, ...], param_values: tuple[str, ...], operators: str,
        trials_per_operator: int, seed: int, rate: float, timeout: float | None, jobs: int | None, backend: str,
        scheduler: str | None, model_path: str | None, retrain: bool, as_json: bool, quiet: bool, bags_dir: str | None,
        save_bags: str | None, bag_file: str | None, odom_topic: str, out_dir: str | None) -> None:
    """Run estimators on the same trials of one world and score them.

    Example: testbed run --world scenario2 --estimator mloii
    """
    from testbed.files import output_folders
    from testbed.driving import check_drivable
    from testbed.estimator_params import parse_params
    from testbed.maps import maps_for
    from testbed.report import run_table, to_json, write_run
    from testbed.runner import protocol_specs, provenance, resolve_estimators
    from testbed.world import load_world

    ops, jobs = check_trial_options(operators, trials_per_operator, rate, jobs)
    check_backend(backend, scheduler)
    check_timeout_option(timeout, backend)
    names, left_out = resolve_estimators(estimators)
    report_left_out(left_out)
    params = parse_params(param_values, names)
    if bags_dir and bag_file:
        raise InputError("--bags and --bag: give one or the other")
    recorded = bool(bags_dir or bag_file)  # trials from bags, not simulated
    if recorded:
        refuse_simulation_options("--bags" if bags_dir else "--bag")
    elif _given(click.get_current_context(), "odom_topic"):
        raise InputError("--odom-topic: for recorded trials only (--bag, --bags); simulated ones have no topics")
    if world_name is None and not recorded:
        raise InputError("--world: required (a world name or a YAML path; see 'testbed worlds')")
    world = load_world(world_name) if world_name is not None else None
    if recorded:
        world, specs = recorded_trials([bag_file] if bag_file else recorded_bags(str(bags_dir)), world, odom_topic)
    else:
        assert world is not None  # --world is required above for simulated trials
        specs = protocol_specs(world, ops, trials_per_operator, seed)
        maps_for(world)  # a world no trial can be driven in is refused before any folder is made
        check_drivable(world)
    if out_dir:  # a folder in the way of an output file, or an input, is found before the work, not after it
        from testbed.report import run_output_names
        from testbed.runner import check_out_folder

        check_out_folder(out_dir, run_output_names([s.label for s in specs]), model_path, retrain)
    # made once the input is known good, before the work; removed again if still empty when it fails
    with output_folders(out_dir, save_bags):
        result = run_world(world, names, specs, rate=rate, jobs=jobs, backend=backend, scheduler=scheduler,
                           model_path=model_path, retrain=retrain, quiet=quiet, save_bags=save_bags,
                           params=params, timeout=timeout)
        result.provenance = provenance([world], rate=rate, seed=seed, operators=ops,
                                       trials_per_operator=trials_per_operator, bags=[s.bag for s in specs if s.bag],
                                       model_path=model_path)
        report_failures(result)
        report_trial_notes(result)
        if out_dir:
            written = write_run(result, out_dir)
            if not quiet:
                click.echo(f"wrote {len(written)} files to {out_dir}", err=True)
    click.echo(to_json(result.as_dict()).rstrip() if as_json else run_table(result))
    if result.failures():
        sys.exit(1)

