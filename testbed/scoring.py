"""Estimators scored on feature logs (docs/feature-logs.md): what `testbed score` does, from
logs read with `testbed.featurelog.read_feature_log`, as the runner does for trials."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from testbed.featurelog import FeatureLog
    from testbed.maps import WorldMaps
    from testbed.world import World


def score_logs(logs: list, names: list[str], world: World | None = None, maps: WorldMaps | None = None,
               prepare_options: dict[str, Any] | None = None,
               params: dict[str, dict] | None = None, timeout: float | None = None) -> tuple[dict[str, dict], dict]:
    """Score every estimator (with its `params` if any) on every log: {name: {"accuracy",
    "log_loss", "n", "trials"} or {"error"}}, and each one's parameters (as `run` records them).
    With `timeout`, a call of an estimator longer than that many seconds is its error.

    As in `run`, a log an estimator fails on carries its error in "trials" instead of scores,
    and "n" counts the logs the means are over (None where there are none); one that
    cannot be built is {"error"}. The others are scored as if it were not there. Unknown names
    raise InputError.
    """
    from testbed.estimator import Context
    from testbed.metrics import score_labelled, summarise
    from testbed.plugins import EstimatorFailure
    from testbed.runner import Unavailable, parameters_of, prepare_estimators, run_estimator, shippable, unshipped

    steps = [list(log.iter_steps()) for log in logs]
    results: dict[str, dict] = {}
    built = prepare_estimators(list(names), world, params=params, **(prepare_options or {}))
    for name, estimator in built.items():
        if isinstance(estimator, Unavailable):
            results[name] = {"error": str(EstimatorFailure(name, estimator.problem))}
            continue
        sent = shippable({name: estimator}, in_process=True)  # each log runs a copy of its own
        scored, rows = [], []
        for log, log_steps in zip(logs, steps):
            positions = dict(world.goals) if world is not None else log.positions()
            outcome = run_estimator(name, unshipped(sent)[name], log_steps, list(log.goals),
                                    Context(positions=positions, world=world, maps=maps), timeout)
            if outcome.ok:
                assert outcome.probabilities is not None  # an outcome without an error has them
                score = score_labelled(outcome.probabilities, log.labels)
                assert score is not None  # read_feature_log refuses a log without a labelled row
                scored.append(score)
                rows.append({"file": log.path, "accuracy": 100.0 * scored[-1].accuracy,
                             "log_loss": scored[-1].log_loss})
            else:
                rows.append({"file": log.path, "error": outcome.error})
        results[name] = {**summarise(scored), "n": len(scored), "trials": rows}
    return results, parameters_of(built, params)


def check_log_goals(log: FeatureLog, world: World) -> None:
    """InputError unless the log's goals are the world's: by name and order, and by place (within
    GOAL_TOLERANCE) when the log has poses."""
    from testbed.errors import InputError
    from testbed.world import misplaced_goal

    if log.goals != tuple(world.goals):
        raise InputError(f"{log.path}: goals {', '.join(log.goals)} are not world "
                         f"{world.name}'s goals ({', '.join(world.goals)}, in this order)")
    found = log.positions() or {}
    goal = misplaced_goal(world.goals, found)
    if goal is not None:
        (x, y), (wx, wy) = found[goal], world.goals[goal]
        raise InputError(f"{log.path}: goal {goal} is at ({x:.4g}, {y:.4g}) in the log, "
                         f"({wx:.4g}, {wy:.4g}) in world {world.name}")
