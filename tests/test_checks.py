"""`testbed check`: the conformance checks pass for the built-ins and find what is wrong in
the fake plugins that misbehave on purpose."""

import json
import os

import pytest

from fakeplugins import MEDDLING, MISBEHAVING, fake_distribution
from testbed_cli import run_testbed


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    fake_distribution(site / "a", "meddling-plugin", {"tb_meddling": MEDDLING})
    fake_distribution(site / "b", "misbehaving-plugin", {"tb_misbehaving": MISBEHAVING})
    # the hash seed pinned (the check's child takes another), so that hash-ordered always differs
    return dict(os.environ, PYTHONPATH=os.pathsep.join(str(site / d) for d in "ab"), PYTHONHASHSEED="0")


def checked(env, *args):
    r = run_testbed("check", *args, "--json", env=env)
    report = json.loads(r.stdout)
    return r.returncode, {c["id"]: (c["ok"], c["detail"]) for c in report["checks"]}, report


@pytest.mark.parametrize("name", ["boir", "nearest", "first-goal"])
def test_a_conforming_estimator_passes_every_check(env, name):
    code, checks, report = checked(env, name)
    assert code == 0 and report["ok"] and all(ok for ok, _ in checks.values()), checks
    assert len(checks) == 8 and report["update_us"] > 0
    assert checks["runs"] == (True, "2 trials, 528 updates")


def test_another_world_checks_another_goal_count(env):
    """--world scenario4: five goals instead of scenario1's three."""
    code, checks, report = checked(env, "boir", "--world", "scenario4")
    assert code == 0 and report["world"] == "scenario4" and all(ok for ok, _ in checks.values()), checks


def test_state_kept_across_trials_fails_the_reset_check_only(env):
    code, checks, _ = checked(env, "leaky")
    assert code == 1
    assert [n for n, (ok, _) in checks.items() if not ok] == ["reset"]
    assert checks["reset"][1].startswith("they differ from update 0 on: [0.5, 0.25, 0.25] vs [0.6, 0.2, 0.2]")


@pytest.mark.parametrize("name, failed, detail", [
    ("cannot-build", "builds", "cannot be constructed: ValueError: ctor boom"),
    ("refuses-its-defaults", "builds", "refuses its own defaults: parameter tau: expected a number > 0, got 0.0"),
    ("locked", "pickle", "cannot be sent to the parallel workers (TypeError: cannot pickle '_thread.lock' object); "
                         "run it with --jobs 1; "
                         "deterministic and reset not checked (they compare copies)"),
    ("writes-scan", "runs", "failed in update at t=0: ValueError: assignment destination is read-only"),
    ("claims-no-scan", "runs", "failed in update at t=0: TypeError: "),
    ("doubles", "clone", "Doubles(**{'tau': 2.0}) reports {'tau': 4.0}"),
    ("no-deep", "clone", "sklearn.base.clone: TypeError: NoDeep.get_params() got an unexpected keyword argument 'deep'"),
    ("prepare-fails", "prepare", "failed in prepare: RuntimeError: no model here"),
    ("exits", "runs", "failed in update at t=0: SystemExit: 3"),
    ("reset-refuses-input", "runs", "InputError in reset: estimator 'reset-refuses-input': model.npz: trained for "
                                    "other goals"),
    ("indicated", "runs", "failed in update at t=0: ValueError: saw 1 indication(s)"),
    ("auto-tau", "params", "after prepare: tau: 'auto' became 0.5 (keep what you derive in an attribute"),
    ("unseeded", "deterministic", "they differ from update 0 on: "),
    ("hash-ordered", "deterministic", "in another process they differ from update 0 on: "),
    ("keeps-first-distances", "reset", "they differ from update 0 on: "),
])
def test_what_is_wrong_is_the_failed_checks_detail(env, name, failed, detail):
    code, checks, _ = checked(env, name)
    assert code == 1 and not checks[failed][0] and checks[failed][1].startswith(detail), checks
    assert [n for n, (ok, _) in checks.items() if not ok] == [failed]


def test_checks_that_need_what_failed_are_left_out(env):
    """Without copies there is nothing to compare; a random estimator's reset cannot be judged."""
    _, checks, _ = checked(env, "locked")
    assert list(checks) == ["builds", "clone", "prepare", "pickle", "runs", "params"]
    _, checks, _ = checked(env, "unseeded")
    assert list(checks)[-1] == "deterministic" and checks["deterministic"][1].endswith(
        "; reset not checked (it compares two runs)")


def test_a_hang_is_cut_off_with_timeout(env):
    code, checks, _ = checked(env, "sleeps", "--timeout", "0.5")
    assert code == 1 and checks["runs"] == (False, "ran over its 0.5 s time limit in update at t=1")


def test_the_text_report_and_bad_input(env):
    r = run_testbed("check", "leaky", env=env)
    assert r.returncode == 1
    lines = r.stdout.splitlines()
    assert lines[0] == "leaky in scenario1: 1 of 8 checks failed"
    assert lines[1] == "  ok    builds, and check_params() accepts its parameters"
    assert lines[8].startswith("  FAIL  reset() starts afresh") and lines[9].startswith("  update: ")
    r = run_testbed("check", "nope", env=env)
    assert r.returncode == 2 and r.stderr.startswith("testbed: error: ESTIMATOR: unknown estimator 'nope' (known")
    r = run_testbed("check", "boir", "--param", "nearest.c=1")
    assert r.returncode == 2 and r.stderr == (
        "testbed: error: --param nearest.c: estimator 'nearest' is not checked here (checking: boir)\n")
    r = run_testbed("check", "boir", "--param", "boir.switch_prob=2")
    assert r.returncode == 2 and r.stderr == (
        "testbed: error: estimator 'boir': parameter switch_prob: expected a number in [0, 1], got 2.0\n")


def test_quiet_hides_a_models_training_bars(tmp_path):
    """As run's, score's and train's --quiet do; the report is the usual one. The model is
    trained in this run (an empty cache), with its bars on stderr unless --quiet."""
    quiet = run_testbed("check", "mloii", "--param", "mloii.trials=6", "--quiet",
                        env={**os.environ, "XDG_CACHE_HOME": str(tmp_path)})
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert quiet.stdout.startswith("mloii in scenario1: 8 checks passed\n")
    assert len(list((tmp_path / "testbed" / "models").glob("mloii-scenario1-*.npz"))) == 1
