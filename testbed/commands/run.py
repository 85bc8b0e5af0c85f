"""`testbed run`: every estimator on the same replayed trials of one world."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator_or_all, complete_world
from testbed.commands.options import (check_backend, check_timeout_option, check_trial_options, given_option, param_option,
                                      refuse_simulation_options, trial_options)
from testbed.commands.paths import PathOption
from testbed.commands.reporting import (first_five, progress_bar, report_failures, report_left_out,
                                        report_trial_notes)
from testbed.errors import InputError, RunFailed

if TYPE_CHECKING:
    from testbed.runner import RunResult, TrialSpec
    from testbed.world import World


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
        with TrialBackend(backend, scheduler) as cluster:  # a scheduler that cannot be reached is told first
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


class TrialBackend:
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


def simulated_trials(world: World, operators: list[str], trials_per_operator: int, seed: int) -> list[TrialSpec]:
    """The protocol's trials of `world` (`protocol_specs`), checked before any estimator trains
    or any folder is made: its maps are built (a world no trial can be driven in is refused)
    and a trial can start in it (`check_drivable`)."""
    from testbed.driving import check_drivable
    from testbed.maps import maps_for
    from testbed.runner import protocol_specs

    maps_for(world)
    check_drivable(world)
    return protocol_specs(world, operators, trials_per_operator, seed)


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
    InputError when two hold one recording (a link, a copy, or one compressed, reindexed,
    filtered or re-recorded: it would count as two trials). Testbed bags recorded in another
    version of `world` (the same goals, another digest: walls or obstacles edited) are scored
    in `world`'s maps, and stderr says so."""
    from bridges.bag import check_recorded_bag

    seen: dict[str, str] = {}
    other: list[str] = []
    for spec in specs:
        assert spec.bag is not None  # bag_specs gives each spec its bag
        digest, recorded = check_recorded_bag(spec.bag, world, spec.odom_topic)
        if digest in seen:
            raise InputError(f"{spec.bag}: the same recording as {Path(seen[digest]).name} (its odometry ends in "
                             "the same messages; each bag is one trial)")
        seen[digest] = spec.bag
        if recorded is not None and recorded != world.digest:
            other.append(Path(spec.bag).name)
    if other:
        were = "were" if len(other) > 1 else "was"
        click.echo(f"testbed: {len(other)} of {len(specs)} bag{'s' if len(specs) > 1 else ''} ({first_five(other)}) "
                   f"{were} recorded in another version of world "
                   f"{world.name!r} than {world.where} (digest {world.digest}): scored in its maps, so paths through "
                   "walls or obstacles it moved give other path features", err=True)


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
    from testbed.estimator_params import parse_params
    from testbed.report import run_table, to_json, write_run
    from testbed.runner import provenance, resolve_estimators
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
    elif given_option(click.get_current_context(), "odom_topic"):
        raise InputError("--odom-topic: for recorded trials only (--bag, --bags); simulated ones have no topics")
    if world_name is None and not recorded:
        raise InputError("--world: required (a world name or a YAML path; see 'testbed worlds')")
    world = load_world(world_name) if world_name is not None else None
    if recorded:
        world, specs = recorded_trials([bag_file] if bag_file else recorded_bags(str(bags_dir)), world, odom_topic)
    else:
        assert world is not None  # --world is required above for simulated trials
        specs = simulated_trials(world, ops, trials_per_operator, seed)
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

