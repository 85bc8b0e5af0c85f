"""The options the commands that run estimators share (`run`, `compare`, `score`, `check`,
`train`, `record`, `bridge`), and their checks: every one is bad input before any work."""

from __future__ import annotations

import functools
import os
from typing import Any, Callable

import click

from testbed.commands.completion import complete_operators
from testbed.commands.paths import PathOption
from testbed.errors import InputError
from testbed.protocol import DEFAULT_RATE, MAX_TRIALS, MIN_RATE, PROTOCOL_OPERATORS, PROTOCOL_TRIALS_PER_OPERATOR, SIM_RATE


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
        click.option("--rate", type=float, default=DEFAULT_RATE, show_default=True, help="Estimator update rate (Hz)."),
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


def check_rate(rate: float, upper: float = SIM_RATE) -> float:
    """`--rate` from MIN_RATE to `upper` Hz: by default the simulation's control rate, which
    simulated trials and bags have their states at."""
    if not MIN_RATE <= rate <= upper:  # NaN fails too
        raise InputError(f"--rate: expected a rate from {MIN_RATE:g} to {upper:g} Hz, got {rate:g}")
    return rate


def check_trial_options(operators: str, trials_per_operator: int, rate: float, jobs: int | None) -> tuple[list[str], int]:
    """Validate the shared options; returns (operator names, jobs)."""
    from testbed.operators import get_profile

    names = parse_operators(operators)
    for name in names:
        get_profile(name, "--operators")
    check_count("--trials-per-operator", trials_per_operator)
    check_rate(rate)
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


def refuse_simulation_options(source: str) -> None:
    """The options that only shape simulated trials, given with recorded ones: they would be
    ignored, so they are refused."""
    ctx = click.get_current_context()
    for param in ("operators", "trials_per_operator", "seed", "save_bags"):
        if given_option(ctx, param):
            option = "--" + param.replace("_", "-")
            raise InputError(f"{option}: for simulated trials only; {source} gives recorded ones")


def given_option(ctx: click.Context, param: str) -> bool:
    """Whether the user gave option `param` (not left it at its default)."""
    return ctx.get_parameter_source(param) not in (None, click.core.ParameterSource.DEFAULT)
