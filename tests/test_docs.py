"""The README's Python example runs and gives what the CLI gives for the same bag."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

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
