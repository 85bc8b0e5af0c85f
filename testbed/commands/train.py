"""`testbed train`: MLOII's offline phase for one world (docs/mloii.md)."""

from __future__ import annotations

import click


@click.command()
@click.option("--world", "world_name", required=True, help="The world to train for (name or YAML file).")
@click.option("--trials", type=int, default=None, help="Training trials to drive [default: the mloii default].")
@click.option("--operators", default="p1,p2,p3,p4", show_default=True,
              help="Comma-separated operator profiles, driving in turn.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Training seed (its own namespace: never an evaluation trial's seed).")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Model file to write [default: the cache, where `run` and `score` find it].")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train(world_name: str, trials: int | None, operators: str, seed: int, out: str | None, quiet: bool) -> None:
    """Drive training trials, fit MLOII's forest and write the model file."""
    import time
    from pathlib import Path

    from estimators.mloii import cache_path, describe, train_and_save
    from testbed.errors import InputError
    from testbed.training import DEFAULT_TRIALS
    from testbed.world import load_world

    world = load_world(world_name)
    trials = DEFAULT_TRIALS if trials is None else trials
    if trials < 1:
        raise InputError(f"--trials: expected at least 1, got {trials}")
    names = [p.strip() for p in operators.split(",") if p.strip()]
    if not names:
        raise InputError("--operators: expected at least one operator profile")
    path = Path(out) if out else cache_path(world, trials=trials, seed=seed, n_estimators=50, operators=names)
    started = time.perf_counter()
    model = train_and_save(world, path, trials=trials, seed=seed, n_estimators=50, operators=names, quiet=quiet)
    t = model.metadata["training"]
    click.echo(f"trained mloii for {world.name}: {t['trials']} trials ({t['simulated_seconds']:.0f} s simulated), "
               f"{t['rows_balanced']} balanced steps ({t['rows_train']} train / {t['rows_test']} test) "
               f"in {time.perf_counter() - started:.1f} s")
    click.echo(describe(model, path))
