"""Shell completion (`eval "$(_TESTBED_COMPLETE=bash_source testbed)"`) of world, estimator and
operator names, through click's protocol, as bash asks for it."""

from __future__ import annotations

import os

import pytest

from testbed_cli import run_testbed


def completions(line: str) -> list[str]:
    """What bash is offered for the last word of `line` (a trailing space: a new, empty word)."""
    words = line.split(" ")
    env = {**os.environ, "COMP_WORDS": line, "COMP_CWORD": str(len(words) - 1), "_TESTBED_COMPLETE": "bash_complete"}
    r = run_testbed(env=env)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    return [item for item in r.stdout.splitlines() if item]


@pytest.mark.parametrize("line, offered", [
    ("testbed run --world scen", ["plain,scenario1", "plain,scenario2", "plain,scenario3", "plain,scenario4"]),
    ("testbed compare --world tr", ["plain,training1", "plain,training2", "plain,training3"]),
    ("testbed show --world worlds/my", ["file,worlds/my"]),  # not a name: a path to a YAML file
    ("testbed run -e mloii", ["plain,mloii", "plain,mloii-bayes"]),
    ("testbed score --features x.csv -e a", ["plain,all"]),
    ("testbed check m", ["plain,min-angle", "plain,mloii", "plain,mloii-bayes"]),
    ("testbed bridge -e a", []),  # the bridge takes no 'all'
    ("testbed record --world scenario1 --operator ", ["plain,p1", "plain,p2", "plain,p3", "plain,p4"]),
    ("testbed run --operators p2,p", ["plain,p2,p1", "plain,p2,p3", "plain,p2,p4"]),
])
def test_names_complete(line, offered):
    assert completions(line) == offered
