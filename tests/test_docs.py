"""The docs' Python examples and APIs run and give what the CLI gives for the same trial or bag."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from testbed.metrics import TrialScore
from testbed_cli import run_testbed

ROOT = Path(__file__).resolve().parents[1]


def python_block(text: str, after: str) -> str:
    """The first ```python block after the heading `after`."""
    section = text[text.index(after):]
    start = section.index("```python\n") + len("```python\n")
    return section[start:section.index("\n```\n", start)]


def test_the_readmes_python_example_scores_as_run_bag_does(tmp_path, monkeypatch):
    code = python_block((ROOT / "README.md").read_text(), "### From Python")
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, "README.md", "exec"), {})
    score = eval(printed.getvalue(), {"TrialScore": TrialScore})
    r = run_testbed("run", "--bag", "p2-3.bag", "-e", "boir", "--param", "boir.switch_prob=0.05", "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    trial = json.loads(r.stdout)["estimators"]["boir"]["trials"][0]
    assert (100 * score.accuracy, score.log_loss) == pytest.approx((trial["accuracy"], trial["log_loss"]), rel=1e-12)


def test_the_feature_log_example_scores_as_run_bag_does(tmp_path, monkeypatch):
    """docs/feature-logs.md: "scoring the log gives the figures that `run` gives on the bag"."""
    from bridges.bag import write_trial_bag
    from testbed.driving import simulate_trial

    code = python_block((ROOT / "docs/feature-logs.md").read_text(), "## Writing feature logs")
    monkeypatch.chdir(tmp_path)
    write_trial_bag(simulate_trial("scenario1", "p3", 2, lidar=False), "run3.bag", scan=False)
    exec(compile(code, "docs/feature-logs.md", "exec"), {})
    figures = []
    for args in (["score", "--features", "run3.csv"], ["run", "--bag", "run3.bag"]):
        r = run_testbed(*args, "--world", "scenario1", "-e", "boir", "-e", "min-angle", "--json", "--quiet")
        assert r.returncode == 0, r.stderr
        figures.append({name: (e["accuracy"], e["log_loss"]) for name, e in json.loads(r.stdout)["estimators"].items()})
    assert figures[0] == figures[1]


def test_the_report_and_the_feature_log_stages_used_from_python_give_what_the_cli_prints(tmp_path):
    """docs/architecture.md's results and feature-log APIs, with no CLI module: a run's table
    built from Python is the one `testbed run` prints, and a feature log read back scores alike."""
    from testbed.driving import simulate_trial
    from testbed.estimator import Context
    from testbed.featurelog import read_feature_log, write_feature_log
    from testbed.maps import maps_for
    from testbed.observe import observe
    from testbed.plugins import make_estimator
    from testbed.report import run_table, write_run
    from testbed.runner import EstimatorOutcome, RunResult, TrialResult, trial_seed
    from testbed.world import load_world

    world = load_world("scenario1")
    maps = maps_for(world)
    seed = trial_seed(0, "p1", 0)
    observed = observe(simulate_trial(world, "p1", seed), maps)
    context = Context(positions=dict(world.goals), world=world, maps=maps)

    def probabilities(steps):
        boir = make_estimator("boir")
        boir.reset(world.goal_names, context)
        return np.array([boir.update(step) for step in steps])

    probs = probabilities(observed.steps)
    trial = TrialResult("p1-00", "p1", seed, list(world.goal_names), observed.t, observed.labels, world.digest,
                        {"boir": EstimatorOutcome(probs)}, duration=0.0)
    result = RunResult("scenario1", ["boir"], [trial])
    cli = run_testbed("run", "--world", "scenario1", "-e", "boir", "--operators", "p1", "--trials-per-operator", "1",
                      "--quiet")
    assert cli.returncode == 0, cli.stderr
    assert run_table(result) + "\n" == cli.stdout
    assert {p.name for p in write_run(result, tmp_path / "out")} >= {"results.json", "trial-p1-00.csv"}
    names = list(world.goal_names)
    write_feature_log(tmp_path / "p1.csv", observed.steps, [names[k] if k >= 0 else None for k in observed.labels])
    log = read_feature_log(tmp_path / "p1.csv")
    assert np.array_equal(log.labels, observed.labels)
    assert np.allclose(probabilities(list(log.iter_steps())), probs, atol=1e-9)
