"""Shell completion (`eval "$(_TESTBED_COMPLETE=bash_source testbed)"`) of world, estimator and
operator names, through click's protocol, as bash asks for it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from fakeplugins import GOOD, HOOK_RAISES, RAISES_ON_IMPORT, fake_distribution
from testbed_cli import run_testbed

ROOT = Path(__file__).resolve().parents[1]


def completions(line: str, cwd: Path | None = None, **env: str) -> list[str]:
    """What bash is offered for the last word of `line` (a trailing space: a new, empty word),
    in `cwd` or an empty folder (world files in the folder are offered too)."""
    words = line.split(" ")
    env = {**os.environ, **env, "COMP_WORDS": line, "COMP_CWORD": str(len(words) - 1),
           "_TESTBED_COMPLETE": "bash_complete"}
    with tempfile.TemporaryDirectory() as empty:
        r = run_testbed(env=env, cwd=cwd or empty)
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
    ("testbed record --world scenario1 --operator p1,p", []),  # one profile, not a list
    ("testbed run --operators p2,p", ["plain,p2,p1", "plain,p2,p3", "plain,p2,p4"]),
])
def test_names_complete(line, offered):
    assert completions(line) == offered


def test_world_files_here_complete_beside_the_names(tmp_path):
    for name in ("scratch.yaml", "scenario9.yml", "scenario-notes.txt"):
        (tmp_path / name).write_text("")
    assert completions("testbed run --world sc", cwd=tmp_path) == [
        "plain,scenario1", "plain,scenario2", "plain,scenario3", "plain,scenario4", "plain,scenario9.yml",
        "plain,scratch.yaml"]


def test_plugins_that_print_or_break_do_not_reach_the_terminal(tmp_path):
    """A plugin printing as it loads, one raising on import and one whose hook raises: completion
    still offers every name and prints nothing else."""
    chatty = "\n    print('hello from a plugin')\n    import sys\n    print('and stderr', file=sys.stderr)" + GOOD
    fake_distribution(tmp_path, "chatty-plugin", {"tb_chatty": chatty})
    (tmp_path / "plugged.yaml").write_text((ROOT / "worlds/scenario1.yaml").read_text().replace("scenario1", "plugged"))
    fake_distribution(tmp_path, "broken-plugin", {"tb_broken": RAISES_ON_IMPORT, "tb_hook_raises": HOOK_RAISES})
    offered = completions("testbed run -e ", PYTHONPATH=str(tmp_path))
    assert {"plain,all", "plain,boir", "plain,fixed"} <= set(offered)
    assert "plain,plugged" in completions("testbed run --world p", PYTHONPATH=str(tmp_path))
    assert all(item.startswith("plain,") and "hello" not in item for item in offered)
