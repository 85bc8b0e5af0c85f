"""`testbed score`: score estimators on feature logs (docs/feature-logs.md)."""

from __future__ import annotations

import os
import sys
from typing import Any

import click

from testbed.commands.command import Command
from testbed.commands.completion import complete_estimator_or_all, complete_world
from testbed.commands.paths import PathOption
from testbed.commands.options import check_timeout_option, param_option, timeout_option


@click.command(cls=Command)
@click.option("--features", "features", type=PathOption(), multiple=True, required=True, metavar="FILE.csv",
              help="A feature log to score (repeat, or list more files after it).")
@click.argument("more_features", type=PathOption(), nargs=-1, metavar="[FILE.csv ...]")
@click.option("--estimator", "-e", "names", multiple=True, required=True,
              help="An estimator to score (repeat for more; 'all': every one whose status is ok; see `testbed estimators`).",
              shell_complete=complete_estimator_or_all)
@param_option
@click.option("--world", default=None, help="The logs' world: goal positions, maps and learned models.",
              metavar="NAME_OR_PATH", shell_complete=complete_world)
@click.option("--model", "model_path", type=PathOption(dir_okay=False), default=None,
              help="Use this model file for learned estimators (e.g. from `testbed train --out`).")
@click.option("--retrain", is_flag=True, help="Retrain learned estimators' models (into --model if given).")
@timeout_option
@click.option("--json", "as_json", is_flag=True, help="Print the scores as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bars (of a model's training).")
def score(features: tuple[str, ...], more_features: tuple[str, ...], names: tuple[str, ...],
          param_values: tuple[str, ...], world: str | None, model_path: str | None, retrain: bool,
          timeout: float | None, as_json: bool, quiet: bool) -> None:
    """Score estimators on feature logs: accuracy and log-loss per file, mean and SD."""
    from testbed.commands.reporting import report_grouped_failures, report_left_out
    from testbed.errors import InputError
    from testbed.estimator_params import parse_params
    from testbed.featurelog import read_feature_log
    from testbed.report import fmt, params_note, to_json
    from testbed.runner import resolve_estimators
    from testbed.scoring import check_log_goals, score_logs

    check_timeout_option(timeout)
    resolved, left_out = resolve_estimators(names)  # `all` too, as in run
    # brought in by `all`: one that cannot prepare without a world or a model file (MLOII) is
    # reported rather than stopping the rest, when neither is given
    implied = [n for n in resolved if n not in names] if world is None and model_path is None else []
    names = tuple(resolved)
    report_left_out(left_out)
    params = parse_params(param_values, names)

    paths = (*features, *more_features)
    seen: set[str] = set()
    for path in paths:  # the same log twice would count as two trials
        if os.path.realpath(path) in seen:
            raise InputError(f"{path}: given more than once (each feature log is one trial)")
        seen.add(os.path.realpath(path))
    logs = [read_feature_log(path) for path in paths]
    loaded = maps = None
    if world is not None:
        from testbed.maps import maps_for
        from testbed.world import load_world

        loaded = load_world(world)
        for log in logs:
            check_log_goals(log, loaded)
        maps = maps_for(loaded)
    # Learned estimators' options (model file, retraining) are passed to prepare() from here;
    # prepare_estimators checks that a model file to retrain into can be written, before training.
    prepare_options: dict[str, Any] = {"quiet": quiet, "model_path": model_path, "retrain": retrain,
                                       "implied": implied}
    results, parameters = score_logs(logs, list(names), loaded, maps, prepare_options, params, timeout)
    if as_json:
        click.echo(to_json({"estimators": results, "parameters": parameters}).rstrip())
    else:
        for name, result in results.items():
            click.echo(name)
            if "error" in result:
                click.echo(f"  error: {result['error']}")
                continue
            width = max(len(t["file"]) for t in result["trials"])
            for t in result["trials"]:
                scores = (f"error: {t['error']}" if "error" in t
                          else f"accuracy {t['accuracy']:6.2f} %  log-loss {t['log_loss']:.4f}")
                click.echo(f"  {t['file']:<{width}}  {scores}")
            acc, loss, n = result["accuracy"], result["log_loss"], result["n"]
            if n:
                click.echo(f"  mean over {n} log{'s' if n > 1 else ''}: accuracy {acc['mean']:.2f} % "
                           f"(SD {fmt(acc['sd'], 2)}), log-loss {loss['mean']:.4f} (SD {fmt(loss['sd'], 4)})")
        for line in params_note(params):
            click.echo(line)
    for result in results.values():
        if "error" in result:  # it could not be built
            click.echo(f"testbed: {result['error']}", err=True)
    report_grouped_failures(((name, t["file"], t["error"]) for name, r in results.items()
                             for t in r.get("trials", ()) if "error" in t), len(logs), "log")
    failed = [n for n, r in results.items() if "error" in r or r["n"] < len(logs)]
    if failed:
        click.echo(f"testbed: {len(failed)} estimator(s) failed: {', '.join(failed)}", err=True)
        sys.exit(1)
