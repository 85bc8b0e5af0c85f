"""`testbed train`: a learned estimator's offline phase: MLOII in one world (docs/mloii.md), or
mloii-bayes in the training worlds (docs/estimators.md)."""

from __future__ import annotations

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_operators, complete_world
from testbed.commands.paths import PathOption
from testbed.protocol import MAX_SEED, PROTOCOL_OPERATORS


@click.command(cls=Command)
@click.option("--estimator", "-e", type=click.Choice(["mloii", "mloii-bayes"]), default="mloii", show_default=True,
              help="Which model to train.")
@click.option("--world", "world_name", default=None,
              help="The world to train for (name or YAML file); mloii only: mloii-bayes trains in the training worlds.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--trials", type=int, default=None,
              help="Training trials to drive (mloii-bayes: per training world) [default: the estimator's].")
@click.option("--operators", default=",".join(PROTOCOL_OPERATORS), show_default=True,
              help="Comma-separated operator profiles, driving in turn.",
              shell_complete=complete_operators)
@click.option("--seed", type=click.IntRange(0, MAX_SEED), default=0, show_default=True,
              help="Training seed (its own namespace: never an evaluation trial's seed).")
@click.option("--out", "out", type=PathOption(readable=False, dir_okay=False), default=None,
              help="Model file to write [default: the cache, where `run` and `score` find it if --operators is the default].")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train(estimator: str, world_name: str | None, trials: int | None, operators: str, seed: int, out: str | None,
          quiet: bool) -> None:
    """Drive training trials, fit the estimator's model and write the model file."""
    import time
    from pathlib import Path

    from testbed.commands.options import check_count, parse_operators
    from testbed.errors import InputError
    from testbed.files import output_file

    if trials is not None:
        check_count("--trials", trials)
    names = parse_operators(operators)
    started = time.perf_counter()
    if estimator == "mloii-bayes":
        description = _train_goal_model(world_name, trials, names, seed, out, quiet)
        click.echo(f"trained mloii-bayes in {time.perf_counter() - started:.1f} s: {description}")
        _note_operators(names, out)
        return
    from estimators.mloii import cache_path, describe, train_world_model
    from testbed.forest import save_model
    from testbed.training import DEFAULT_TREES, DEFAULT_TRIALS
    from testbed.world import load_world

    if world_name is None:
        raise InputError("--world: mloii trains in the world it is for; give one")
    world = load_world(world_name)
    trials = DEFAULT_TRIALS if trials is None else trials
    path = Path(out) if out else cache_path(world, trials=trials, seed=seed, n_estimators=DEFAULT_TREES,
                                                 operators=names)
    output_file(path)  # before the training, not after it
    model = train_world_model(world, trials=trials, seed=seed, n_estimators=DEFAULT_TREES, operators=names,
                              quiet=quiet)
    save_model(model, path)
    t = model.metadata["training"]
    click.echo(f"trained mloii for {world.name}: {t['trials']} trials ({t['simulated_seconds']:.0f} s simulated), "
               f"{t['rows_balanced']} balanced steps ({t['rows_train']} train / {t['rows_test']} test) "
               f"in {time.perf_counter() - started:.1f} s")
    click.echo(describe(model, path))
    _note_operators(names, out)


def _note_operators(operators: list[str], out: str | None) -> None:
    """Other operators than the estimators train with key a cached model no run asks for: say
    how to use it."""
    if out is None and tuple(operators) != PROTOCOL_OPERATORS:
        click.echo(f"note: run and score use this model only when given it with --model: the estimators train with "
                   f"{','.join(PROTOCOL_OPERATORS)}", err=True)


def _train_goal_model(world_name: str | None, trials: int | None, operators: list[str], seed: int,
                      out: str | None, quiet: bool) -> str:
    """mloii-bayes's offline phase into `out` or the cache, where `run` finds it; returns the
    model's one-line description."""
    from pathlib import Path

    from estimators.mloii_bayes import MLOIIBayes, cache_path, train_bayes_model
    from testbed.errors import InputError
    from testbed.files import output_file
    from testbed.forest import save_model
    from testbed.goal_training import describe_goal_model

    if world_name is not None:
        raise InputError("--world: mloii-bayes trains in the training worlds only, whatever world it runs in")
    defaults = MLOIIBayes()
    trials = defaults.trials if trials is None else trials
    path = Path(out) if out else cache_path(trials=trials, seed=seed, n_estimators=defaults.n_estimators,
                                            operators=operators)
    output_file(path)
    model = train_bayes_model(trials=trials, seed=seed, n_estimators=defaults.n_estimators, operators=operators,
                              quiet=quiet)
    save_model(model, path)
    return describe_goal_model(model, path)
