"""`testbed compare`: the MLOII paper's Table 1 over several worlds and estimators."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator_or_all, complete_world
from testbed.commands.paths import PathOption
from testbed.commands.options import (check_backend, check_timeout_option, check_trial_options, given_option,
                                      param_option, refuse_simulation_options, trial_options)
from testbed.commands.reporting import report_failures, report_left_out, report_trial_notes
from testbed.commands.run import recorded_bags, recorded_trials, run_world, simulated_trials
from testbed.errors import InputError

if TYPE_CHECKING:
    from testbed.world import World

DEFAULT_WORLDS = ("scenario1", "scenario2", "scenario3", "scenario4")
DEFAULT_ESTIMATORS = ("mloii", "boir")


@click.command(cls=Command)
@click.option("--world", "worlds", multiple=True, help="World (repeatable; default: scenario1-4).",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--estimator", "-e", "estimators", multiple=True,
              help="Estimator (repeatable, or 'all'; default: mloii and boir).",
              shell_complete=complete_estimator_or_all)
@param_option
@trial_options
@click.option("--bags", "bags_dirs", type=PathOption(file_okay=False), multiple=True,
              help="A folder of one world's recorded bags, scored instead of simulating (repeatable: a world each; "
                   "--world, given as often, names each folder's world).")
@click.option("--odom-topic", default="/odom", show_default=True, help="Odometry topic of the --bags.")
@click.option("--out", "out_dir", type=PathOption(readable=False, file_okay=False), default=None,
              help="Write compare.md, compare.json, compare-trials.csv and the two figures here.")
def compare(worlds: tuple[str, ...], estimators: tuple[str, ...], param_values: tuple[str, ...], operators: str,
            trials_per_operator: int, seed: int, rate: float, timeout: float | None, jobs: int | None, backend: str,
            scheduler: str | None, model_path: str | None, retrain: bool, as_json: bool, quiet: bool,
            bags_dirs: tuple[str, ...], odom_topic: str, out_dir: str | None) -> None:
    """Compare estimators per scenario with paired tests (Shapiro-Wilk, then t or Wilcoxon)."""
    from testbed.compare import compare_results, comparison_dict, markdown_table, write_comparison
    from testbed.files import output_folders
    from testbed.estimator_params import parse_params
    from testbed.report import to_json
    from testbed.runner import provenance, resolve_estimators
    from testbed.world import load_world

    ops, jobs = check_trial_options(operators, trials_per_operator, rate, jobs)
    check_backend(backend, scheduler)
    check_timeout_option(timeout, backend)
    names, left_out = resolve_estimators(estimators or DEFAULT_ESTIMATORS)
    report_left_out(left_out)
    params = parse_params(param_values, names)
    if bags_dirs:  # each folder one world's trials, every bag checked before the first world runs
        refuse_simulation_options("--bags")
        if worlds and len(worlds) != len(bags_dirs):
            raise InputError(f"--world: {len(worlds)} given for {len(bags_dirs)} --bags folders; give none (testbed "
                             "bags name their world) or one for each folder, in the same order")
        given: list[World | None] = [load_world(w) for w in worlds] or [None] * len(bags_dirs)
        recorded = [recorded_trials(recorded_bags(folder), world, odom_topic) for folder, world in zip(bags_dirs, given)]
        refs, loaded = list(bags_dirs), [world for world, _ in recorded]
        trials = [specs for _, specs in recorded]
    else:
        if given_option(click.get_current_context(), "odom_topic"):
            raise InputError("--odom-topic: for recorded trials only (--bags); simulated ones have no topics")
        refs = list(worlds or DEFAULT_WORLDS)
        loaded = [load_world(w) for w in refs]
        trials = [simulated_trials(world, ops, trials_per_operator, seed) for world in loaded]  # before any runs
    seen: dict[str, str] = {}
    for ref, world in zip(refs, loaded):
        if world.name in seen:
            option = "--bags" if bags_dirs else "--world"
            raise InputError(f"{option}: {seen[world.name]} and {ref} are both world {world.name!r}; "
                             "give each world once")
        seen[world.name] = ref
    if out_dir:  # a folder in the way of an output file, or an input, is found before the work, not after it
        from testbed.compare import COMPARISON_OUTPUTS
        from testbed.runner import check_out_folder

        check_out_folder(out_dir, COMPARISON_OUTPUTS, model_path, retrain)
    results = []
    with output_folders(out_dir):
        for world, specs in zip(loaded, trials):
            result = run_world(world, names, specs, rate=rate, jobs=jobs, backend=backend, scheduler=scheduler,
                               model_path=model_path, retrain=retrain, quiet=quiet, params=params, timeout=timeout)
            result.provenance = provenance([world], rate=rate, seed=seed, operators=ops,
                                           trials_per_operator=trials_per_operator, bags=[s.bag for s in specs if s.bag],
                                           model_path=model_path)
            report_failures(result, name_world=True)
            report_trial_notes(result)
            results.append(result)
        compared = compare_results(results)
        if out_dir:  # in the block: a folder it made is removed again if the writing fails
            written = write_comparison(compared, out_dir)
            if not quiet:
                click.echo(f"wrote {', '.join(p.name for p in written)} to {out_dir}", err=True)
    click.echo(to_json(comparison_dict(compared)).rstrip() if as_json else markdown_table(compared).rstrip())
    if any(r.failures() for r in results):
        sys.exit(1)
