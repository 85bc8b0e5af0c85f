"""The scenario runner: identical streams, bag round trip, parallel determinism, bad input."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed.estimator import Estimator
from testbed.observe import stream_digest
from testbed.runner import RunResult, TrialSpec, execute_trial, protocol_specs, run_trials
from testbed_cli import default_sigint, run_testbed

ROOT = Path(__file__).resolve().parent.parent


class Spy(Estimator):
    """Records a digest of every step it is shown; answers uniformly."""

    def reset(self, goals, context):
        self.n = len(goals)
        self.seen = []

    def update(self, step):
        self.seen.append(step)
        return np.full(self.n, 1.0 / self.n)


class Broken(Estimator):
    """Raises on the third update."""

    def reset(self, goals, context):
        self.n, self.k = len(goals), 0

    def update(self, step):
        self.k += 1
        if self.k == 3:
            raise RuntimeError("boom")
        return np.full(self.n, 1.0 / self.n)


def test_every_estimator_sees_the_identical_stream():
    spies = {"spy1": Spy(), "spy2": Spy()}
    spec = protocol_specs("scenario1", ["p1"], 1, seed=3)[0]
    result = execute_trial(spec, spies, rate=10.0, lidar=False)
    d1, d2 = stream_digest(spies["spy1"].seen), stream_digest(spies["spy2"].seen)
    assert d1 == d2 == result.digest
    assert len(spies["spy1"].seen) == len(result.t) > 50


def test_every_trial_of_a_run_has_the_world_loaded_once(tmp_path):
    """Each trial read its world file again: an edit during a run mixed two worlds under the
    first one's digest, and a file gone (or a pipe, read once) failed the later trials."""
    from testbed.plugins import make_estimator
    from testbed.world import load_world, packaged_world_files

    path = tmp_path / "mine.yaml"
    shutil.copy(packaged_world_files()["scenario1"], path)
    specs = protocol_specs(str(path), ["p1"], 2, seed=3)
    assert specs[0].world is specs[1].world and specs[0].world.digest == load_world(path).digest
    assert hash(specs[0]) != hash(specs[1])  # specs were hashable when their world was its name
    path.unlink()
    results = run_trials(specs, {"nearest": make_estimator("nearest")})
    assert [r.label for r in results] == ["p1-00", "p1-01"]
    assert all(r.outcomes["nearest"].error is None for r in results)


class Blind(Spy):
    """A Spy that says it never reads scans."""

    uses_scan = False


def test_scans_are_simulated_only_when_an_estimator_reads_them():
    """Built-ins say uses_scan = False, so a run of them skips the lidar; a plugin that does not
    say (or saved bags) brings the scans back. The trial is the same either way."""
    from testbed.plugins import make_estimator

    spec = protocol_specs("scenario1", ["p1"], 1, seed=3)
    alone = {"blind": Blind(), "boir": make_estimator("boir")}
    [without] = run_trials(spec, alone)
    assert alone["blind"].seen and all(s.scan is None for s in alone["blind"].seen)
    together = {**alone, "spy": Spy()}
    [with_scans] = run_trials(spec, together)
    assert all(s.scan is not None for s in together["spy"].seen) and together["blind"].seen[0].scan is not None
    np.testing.assert_array_equal(without.t, with_scans.t)
    np.testing.assert_array_equal(without.outcomes["boir"].probabilities, with_scans.outcomes["boir"].probabilities)
    assert all(not getattr(make_estimator(n), "uses_scan") for n in
               ("boir", "dragan", "min-angle", "mloii", "mloii-bayes", "nearest", "uniform"))


def test_the_stream_digest_sees_the_velocity_and_the_scan():
    from testbed.features import FeatureStage

    stage = FeatureStage({"a": (3.0, 4.0), "b": (-1.0, 2.0)})
    still, turning = (stage.step(0.0, (1.0, 2.0, 0.3), (0.5, 0.0, w)) for w in (0.0, 0.7))
    assert stream_digest([still]) != stream_digest([turning])
    scanned = stage.step(0.0, (1.0, 2.0, 0.3), (0.5, 0.0, 0.0), scan=np.ones(720))
    assert stream_digest([still]) != stream_digest([scanned])
    again = stage.step(0.0, (1.0, 2.0, 0.3), (0.5, 0.0, 0.0))  # built anew: equal steps, equal digests
    assert stream_digest([again]) == stream_digest([still])


def test_failing_estimator_is_reported_and_others_still_score():
    from testbed.plugins import make_estimator

    spec = protocol_specs("scenario1", ["p2"], 1, seed=0)[0]
    result = execute_trial(spec, {"boir": make_estimator("boir"), "broken": Broken()}, rate=10.0, lidar=False)
    run = RunResult("scenario1", ["boir", "broken"], [result])
    assert run.failures() and run.failures()[0][0] == "broken" and "boom" in run.failures()[0][2]
    summary = run.as_dict()["estimators"]
    assert np.isfinite(summary["boir"]["accuracy"]["mean"])
    assert "error" in summary["broken"]["trials"][0]


def test_parallel_results_equal_serial(tmp_path):
    from testbed.plugins import make_estimator

    specs = protocol_specs("scenario1", ["p1", "p3"], 1, seed=11)
    ests = {"boir": make_estimator("boir"), "nearest": make_estimator("nearest")}
    serial = list(run_trials(specs, ests, jobs=1, lidar=False))
    parallel = list(run_trials(specs, ests, jobs=2, lidar=False))
    assert len(serial) == len(parallel) == 2
    for a, b in zip(serial, parallel):
        assert a.digest == b.digest
        for name in ests:
            assert np.array_equal(a.outcomes[name].probabilities, b.outcomes[name].probabilities)


def test_local_workers_leave_ctrl_c_to_the_parent():
    """A terminal sends Ctrl-C to the workers too; they ignore it (the parent stops them), so no
    worker prints a KeyboardInterrupt traceback of its own. The parent keeps its handler."""
    import signal

    from testbed.parallel import ordered_map

    assert set(ordered_map(signal.getsignal, [(signal.SIGINT,)] * 4, n_jobs=2)) == {signal.SIG_IGN}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_parallel_runs_from_a_thread_too():
    """Only the main thread may set signal handlers: from another (a notebook's, a server's)
    the workers start without Ctrl-C ignored for them, and run all the same."""
    import threading

    from testbed.parallel import ordered_map

    out: list = []
    thread = threading.Thread(target=lambda: out.extend(ordered_map(pow, [(2, k) for k in range(6)], n_jobs=2)))
    thread.start()
    thread.join(120)
    assert out == [1, 2, 4, 8, 16, 32]


def test_saved_bags_score_like_the_live_run(tmp_path):
    live = run_testbed("run", "--world", "scenario1", "--estimator", "boir", "--estimator", "nearest",
                       "--operators", "p1", "--trials-per-operator", "2", "--seed", "5", "--jobs", "1",
                       "--save-bags", str(tmp_path / "bags"), "--json", "--quiet")
    assert live.returncode == 0, live.stderr
    replayed = run_testbed("run", "--bags", str(tmp_path / "bags"), "--estimator", "boir", "--estimator", "nearest",
                           "--jobs", "1", "--json", "--quiet")
    assert replayed.returncode == 0, replayed.stderr
    a, b = json.loads(live.stdout), json.loads(replayed.stdout)
    assert a["trials"] == b["trials"] == 2
    for name in ("boir", "nearest"):
        assert a["estimators"][name]["accuracy"] == b["estimators"][name]["accuracy"]
        assert a["estimators"][name]["log_loss"] == b["estimators"][name]["log_loss"]
        seeds = [[t["seed"] for t in run["estimators"][name]["trials"]] for run in (a, b)]
        assert seeds[0] == seeds[1]
    from bridges.bag import read_trial_bag

    # kept with their scans, though neither estimator reads them: a bag is the whole trial
    assert all(read_trial_bag(bag).scans is not None for bag in (tmp_path / "bags").iterdir())
    # the bags record makes of the same trials, byte for byte (they had no base_seed, and trial_index 0)
    recorded = run_testbed("record", "--world", "scenario1", "--operator", "p1", "--trials", "2", "--seed", "5",
                           "--out", str(tmp_path / "recorded"), "--quiet")
    assert recorded.returncode == 0, recorded.stderr
    # under the same names, as the same files
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == sorted(p.name for p in (tmp_path / "recorded").iterdir())
    for k in range(2):
        saved = tmp_path / "bags" / f"scenario1-p1-s5-{k:03d}.bag"
        assert saved.read_bytes() == (tmp_path / "recorded" / saved.name).read_bytes()
        assert (read_trial_bag(saved).trial_index, read_trial_bag(saved).meta["base_seed"]) == (k, 5)


def test_save_bags_keeps_each_seed_apart_in_one_folder(tmp_path):
    """The names carry the seed: a second seed saved into the folder leaves the first's bags as
    they were (they used to be `<world>-<operator>-NN.bag`, and the second run replaced them)."""
    bags = tmp_path / "bags"
    for seed in (7, 8):
        r = run_testbed("run", "--world", "scenario1", "-e", "nearest", "--operators", "p1", "--trials-per-operator", "1",
                        "--seed", str(seed), "--save-bags", str(bags), "--jobs", "1", "--quiet")
        assert r.returncode == 0, r.stderr
        if seed == 7:
            first = (bags / "scenario1-p1-s7-000.bag").read_bytes()
    assert sorted(p.name for p in bags.iterdir()) == ["scenario1-p1-s7-000.bag", "scenario1-p1-s8-000.bag"]
    assert (bags / "scenario1-p1-s7-000.bag").read_bytes() == first


def test_out_folder_has_results_csvs_and_plots(tmp_path):
    out = tmp_path / "out"
    r = run_testbed("run", "--world", "scenario1", "--estimator", "boir", "--estimator", "uniform",
                    "--operators", "p1", "--trials-per-operator", "2", "--jobs", "1", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "boir" in r.stdout and "accuracy M (SD) %" in r.stdout
    data = json.loads((out / "results.json").read_text())
    assert data["world"] == "scenario1" and data["trials"] == 2
    assert data["estimators"]["uniform"]["log_loss"]["mean"] == pytest.approx(-np.log10(1 / 3))
    csvs = sorted(out.glob("trial-*.csv"))
    assert len(csvs) == 2
    header = csvs[0].read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "true_goal"] and "boir.a" in header and "uniform.c" in header
    # the probabilities are written exactly: scored again, they give results.json's figures
    from testbed.metrics import score_labelled

    for k, path in enumerate(csvs):
        rows = [line.split(",") for line in path.read_text().splitlines()[1:]]
        labels = np.array(["abc".index(r[1]) if r[1] else -1 for r in rows])
        probs = np.array([[float(v) for v in r[2:5]] for r in rows])
        score = score_labelled(probs, labels)
        trial = data["estimators"]["boir"]["trials"][k]
        assert 100.0 * score.accuracy == trial["accuracy"] and score.log_loss == trial["log_loss"]
    for name in ("accuracy.png", "log_loss.png", "trial-p1-00.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--world", "nowhere", "--estimator", "boir"], "--world: unknown world 'nowhere' (known worlds:"),
        (["--world", "scenario1", "--estimator", "nope"], "unknown estimator 'nope' (known estimators:"),
        (["--world", "scenario1", "--estimator", "boir", "--jobs", "0"], "--jobs: expected 1 to 1,024, got 0"),
        (["--world", "scenario1", "--estimator", "boir", "--jobs", "1000000"], "--jobs: expected 1 to 1,024, got 1000000"),
        (["--world", "scenario1", "--estimator", "boir", "--seed", "-1"], "'--seed': -1 is not in the range x>=0"),
        (["--world", "scenario1", "--estimator", "boir", "--out", "/proc/testbed-no"], "/proc/testbed-no: output folder cannot be written"),
        (["--world", "scenario1", "--estimator", "boir", "--operators", "zz"], "zz"),
        (["--world", "scenario1", "--estimator", "boir", "--operators", "p1,,p2"], "--operators: an empty name in 'p1,,p2'"),
        (["--world", "scenario1", "--estimator", "boir", "--operators", "p1,p2, p1"],
         "--operators: p1 is given twice (each operator drives its trials once)"),
        (["--world", "scenario1", "--estimator", "boir", "--rate", "1e-300"], "--rate: expected a rate from 0.01 to 50 Hz"),
        (["--world", "scenario1", "--estimator", "boir", "--trials-per-operator", "99999999999999999999"],
         "--trials-per-operator: expected 1 to 100,000, got 99999999999999999999"),
        (["--world", "scenario1", "--estimator", "boir", "--out", ""], "'--out': expected a path, got ''"),
        (["--world", "scenario1", "--estimator", "boir", "--save-bags", ""], "'--save-bags': expected a path, got ''"),
        (["--estimator", "boir", "--bags", "no/such/folder"], "no/such/folder: no such folder"),
        (["--world", "scenario1", "--estimator", "boir", "--timeout", "0"],
         "--timeout: expected a positive number of seconds up to 1e+06, got 0"),
        (["--world", "scenario1", "--estimator", "boir", "--timeout", "1e12"],
         "--timeout: expected a positive number of seconds up to 1e+06, got 1e+12"),
        (["--world", "scenario1", "--estimator", "boir", "--timeout", "1000000.4"],
         "--timeout: expected a positive number of seconds up to 1e+06, got 1000000.4"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle):
    r = run_testbed("run", *args, "--quiet")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_bag_without_odometry_is_refused(tmp_path):
    from bridges.bag import write_trial_bag
    from testbed.driving import simulate_trial
    from testbed.world import load_world

    trial = simulate_trial(load_world("scenario1"), "p1", 1, lidar=False)
    path = tmp_path / "t.bag"
    write_trial_bag(trial, path, scan=False)
    r = run_testbed("run", "--world", "scenario1", "--bag", str(path), "--odom-topic", "/nope", "--estimator", "boir", "--quiet")
    assert r.returncode == 2 and "/nope" in r.stderr and "Traceback" not in r.stderr


def test_odom_topic_is_refused_for_simulated_trials():
    """It would be ignored: simulated trials have no topics."""
    r = run_testbed("run", "--world", "scenario1", "-e", "boir", "--odom-topic", "/odometry/filtered", "--quiet")
    assert r.returncode == 2 and r.stderr == (
        "testbed: error: --odom-topic: for recorded trials only (--bag, --bags); simulated ones have no topics\n")


@pytest.mark.parametrize("option", [["--trials-per-operator", "3"], ["--seed", "2"], ["--operators", "p1"],
                                    ["--save-bags", "kept"]])
def test_options_for_simulated_trials_are_refused_with_recorded_ones(tmp_path, option):
    """They would be ignored: the bag is the trial."""
    from bridges.bag import write_trial_bag
    from testbed.driving import simulate_trial
    from testbed.world import load_world

    path = tmp_path / "t.bag"
    write_trial_bag(simulate_trial(load_world("scenario1"), "p1", 1, lidar=False, max_time=3.0), path, scan=False)
    (tmp_path / "folder.bag").mkdir()
    for given in (["--bag", str(path), "--world", "scenario1"], ["--bags", str(tmp_path)]):
        r = run_testbed("run", *given, "-e", "boir", *option, "--quiet", cwd=tmp_path)
        source = given[0]
        assert r.returncode == 2 and r.stderr == f"testbed: error: {option[0]}: for simulated trials only; {source} gives recorded ones\n"
    r = run_testbed("run", "--bags", str(tmp_path), "-e", "boir", "--quiet")
    assert r.returncode == 2 and r.stderr == f"testbed: error: {tmp_path / 'folder.bag'}: not a file\n"
    assert not (tmp_path / "kept").exists()


def test_compare_json_has_table_layout(tmp_path):
    r = run_testbed("compare", "--world", "scenario1", "--estimator", "boir", "--estimator", "nearest",
                    "--estimator", "uniform", "--operators", "p1,p2,p3", "--trials-per-operator", "1",
                    "--jobs", "2", "--json", "--quiet", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    table = (tmp_path / "compare.md").read_text()
    assert "| boir vs nearest |" in table and "| **scenario1** (3 trials) |" in table
    assert "| scenario1: boir vs nearest | " in table  # the differences, beside the tests
    assert json.loads((tmp_path / "compare.json").read_text()) == json.loads(r.stdout)
    for name in ("compare-accuracy.png", "compare-log_loss.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert len((tmp_path / "compare-trials.csv").read_text().splitlines()) == 1 + 3 * 3
    from testbed.compare import COMPARISON_OUTPUTS

    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(COMPARISON_OUTPUTS)  # what compare checks first
    s = json.loads(r.stdout)["scenarios"]["scenario1"]
    assert s["trials"] == 3 and set(s["estimators"]) == {"boir", "nearest", "uniform"}
    assert len(s["tests"]) == 3 * 2
    for t in s["tests"]:
        assert t["metric"] in ("accuracy", "log_loss") and t["stars"] in ("N.S.", "*", "**", "***")
        assert t["test"] in ("paired-t", "wilcoxon", "none")
        if t["test"] == "paired-t":
            assert t["ci_low"] < t["difference"] < t["ci_high"] and t["effect_size"] is not None


def test_compare_bags_gives_the_table_of_the_same_trials_simulated(tmp_path):
    """A colleague with only the bags could get means from `run --bags` but not the paired
    tests: `compare --bags` takes a folder per world and gives what compare gives for the
    simulated trials."""
    trial_options = ["--operators", "p1,p2", "--trials-per-operator", "2", "--seed", "3", "--jobs", "1"]
    for world in ("scenario1", "scenario2"):
        r = run_testbed("run", "--world", world, "-e", "nearest", *trial_options, "--save-bags", str(tmp_path / world),
                        "--quiet")
        assert r.returncode == 0, r.stderr
    live = run_testbed("compare", "--world", "scenario1", "--world", "scenario2", "-e", "boir", "-e", "nearest",
                       *trial_options, "--json", "--quiet")
    kept = run_testbed("compare", "--bags", str(tmp_path / "scenario1"), "--bags", str(tmp_path / "scenario2"),
                       "-e", "boir", "-e", "nearest", "--json", "--quiet")
    assert live.returncode == kept.returncode == 0, kept.stderr
    a, b = json.loads(live.stdout)["scenarios"], json.loads(kept.stdout)["scenarios"]
    assert list(a) == list(b) == ["scenario1", "scenario2"]
    for world in a:
        assert b[world]["trials"] == 4 and b[world]["estimators"] == a[world]["estimators"]
        assert b[world]["tests"] == a[world]["tests"]
    assert len(json.loads(kept.stdout)["run"]["bags"]) == 8  # both folders' (it held the first one's)
    named = run_testbed("compare", "--bags", str(tmp_path / "scenario1"), "--world", "scenario1", "-e", "nearest",
                        "--json", "--quiet")  # a world named for the folder: e.g. a world file
    assert named.returncode == 0, named.stderr
    assert json.loads(named.stdout)["scenarios"]["scenario1"]["estimators"]["nearest"] == \
        b["scenario1"]["estimators"]["nearest"]
    for args, message in [
            (["--bags", str(tmp_path / "scenario1"), "--seed", "2"], "--seed: for simulated trials only; --bags gives recorded ones"),
            (["--bags", str(tmp_path / "scenario1"), "--world", "scenario1", "--world", "scenario2"],
             "--world: 2 given for 1 --bags folders; give none (testbed bags name their world) or one for each "
             "folder, in the same order"),
            (["--bags", str(tmp_path / "scenario1"), "--world", "scenario2"],
             f"{tmp_path / 'scenario1' / 'scenario1-p1-s3-000.bag'}: recorded in world 'scenario1' with goals "
             '{"a": [24.44, 12.73], "b": [29.08, 12.85], "c": [33.76, 12.6]}, which are not the goals of world '
             "'scenario2' (in this order)"),
            (["--world", "scenario1", "--odom-topic", "/x"], "--odom-topic: for recorded trials only (--bags); simulated "
             "ones have no topics"),
            (["--bags", str(tmp_path / "scenario1"), "--bags", str(tmp_path / "scenario1")],
             f"--bags: {tmp_path / 'scenario1'} and {tmp_path / 'scenario1'} are both world 'scenario1'; give each world once")]:
        r = run_testbed("compare", *args, "-e", "nearest", "--quiet")
        assert (r.returncode, r.stderr) == (2, f"testbed: error: {message}\n"), args


def test_compare_without_world_compares_the_four_scenarios():
    r = run_testbed("compare", "--estimator", "uniform", "--operators", "p1", "--trials-per-operator", "1",
                    "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert list(json.loads(r.stdout)["scenarios"]) == ["scenario1", "scenario2", "scenario3", "scenario4"]


def test_dask_backend_runs_a_small_sweep():
    distributed = pytest.importorskip("dask.distributed", reason="the optional dask extra is not installed")
    from testbed.plugins import make_estimator

    specs = protocol_specs("scenario1", ["p1", "p2"], 1, seed=2)
    ests = {"boir": make_estimator("boir")}
    serial = list(run_trials(specs, ests, jobs=1, lidar=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        r = run_testbed("run", "--world", "scenario1", "--estimator", "boir", "--operators", "p1,p2",
                        "--trials-per-operator", "1", "--seed", "2", "--backend", "dask",
                        "--scheduler", cluster.scheduler_address, "--jobs", "2", "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    from testbed.metrics import accuracy

    expected = [100 * accuracy(t.outcomes["boir"].probabilities, t.labels) for t in serial]
    got = [t["accuracy"] for t in json.loads(r.stdout)["estimators"]["boir"]["trials"]]
    assert got == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("args, problem", [
    (("--backend", "dask", "--scheduler", "garbage"),
     "--scheduler: 'garbage' is not a scheduler address (missing port number in address 'garbage'); "
     "expected e.g. tcp://HOST:PORT"),
    (("--backend", "dask", "--scheduler", "http://127.0.0.1:8786"),
     "--scheduler: unknown address scheme 'http' in 'http://127.0.0.1:8786' (expected tcp, tls, ws, wss or ucx, "
     "e.g. tcp://HOST:PORT)"),
    (("--backend", "dask", "--scheduler", "tcp://127.0.0.1:99999"),
     "--scheduler: port 99999 in 'tcp://127.0.0.1:99999' is not from 1 to 65535"),
    (("--backend", "dask"), "--backend dask: give the scheduler address with --scheduler tcp://HOST:PORT"),
    (("--scheduler", "tcp://127.0.0.1:8786"), "--scheduler: only used with --backend dask"),
    (("--backend", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--timeout", "5"),
     "--timeout: not with --backend dask, whose workers run trials in threads (the limit needs a main thread)"),
])
def test_backend_options_are_checked_before_any_work(args, problem):
    pytest.importorskip("dask.distributed", reason="the optional dask extra is not installed")
    for command in (("run", "--world", "scenario1"), ("compare",)):
        r = run_testbed(*command, "--estimator", "boir", *args, "--quiet", timeout=60)
        assert r.returncode == 2 and r.stderr.splitlines() == [f"testbed: error: {problem}"], r.stderr


@pytest.mark.parametrize("rate", [5.0, 2.5])
def test_run_world_updates_the_estimators_at_the_rate_given(rate):
    from testbed.commands.run import run_world

    specs = protocol_specs("scenario1", ["p1"], 1, seed=0)
    result = run_world("scenario1", ["uniform"], specs, rate=rate, jobs=1, backend="loky", scheduler=None,
                       model_path=None, retrain=False, quiet=True)
    np.testing.assert_allclose(np.diff(result.trials[0].t), 1.0 / rate)


def test_results_say_how_the_trials_and_the_model_were_made(tmp_path):
    import hashlib

    from testbed import __version__
    from testbed.world import load_world

    model = tmp_path / "m.npz"
    r = run_testbed("run", "--world", "scenario1", "-e", "mloii", "--param", "mloii.trials=4", "--model", str(model),
                    "--retrain", "--operators", "p1,p2", "--trials-per-operator", "1", "--seed", "3", "--rate", "5",
                    "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["run"] == {
        "testbed": __version__, "worlds": {"scenario1": load_world("scenario1").digest}, "rate": 5.0, "seed": 3,
        "operators": ["p1", "p2"], "trials_per_operator": 1,
        "model": {"file": str(model), "sha256": hashlib.sha256(model.read_bytes()).hexdigest()}}


def test_an_unreachable_scheduler_is_told_before_any_model_trains(tmp_path):
    pytest.importorskip("dask.distributed", reason="the optional dask extra is not installed")
    from ros_fixtures import free_port

    model = tmp_path / "m.npz"
    r = run_testbed("run", "--world", "scenario1", "-e", "mloii", "--param", "mloii.trials=4", "--model", str(model),
                    "--retrain", "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{free_port()}", "--quiet",
                    timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("testbed: error: --scheduler: cannot reach tcp://127.0.0.1:")
    assert not model.exists()  # it used to train it first, then find that no trial could run


def test_trial_spec_seeds_are_below_the_training_namespace():
    specs = protocol_specs("scenario4", ["p1", "p2", "p3", "p4"], 5, seed=0)
    assert len({s.seed for s in specs}) == 20 and all(0 <= s.seed < 2**31 for s in specs)
    assert isinstance(specs[0], TrialSpec)


def test_estimator_all_says_what_it_leaves_out(tmp_path):
    from fakeplugins import RAISES_ON_IMPORT, fake_distribution

    fake_distribution(tmp_path / "site", "broken-plugin", {"tb_broken": RAISES_ON_IMPORT})
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "site"))
    for command in ("run", "compare"):  # an unknown world stops the command before any model trains
        r = run_testbed(command, "--world", "nowhere", "-e", "boir", "-e", "all", "--quiet", env=env, timeout=120)
        assert r.returncode == 2 and r.stderr.splitlines()[0] == (
            "testbed: --estimator all leaves out tb_broken (broken-plugin), whose status is not ok (see 'testbed estimators')"), r.stderr
        assert "unknown world 'nowhere'" in r.stderr.splitlines()[1]
        r = run_testbed(command, "--world", "nowhere", "-e", "boir", env=env, timeout=120)
        assert r.returncode == 2 and "leaves out" not in r.stderr


def test_cli_reports_an_exploding_plugin_and_writes_the_others(tmp_path):
    from fakeplugins import UPDATE_RAISES, fake_distribution

    fake_distribution(tmp_path / "site", "exploding-plugin", {"tb_explodes": UPDATE_RAISES})
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "site"))
    out = tmp_path / "out"
    r = run_testbed("run", "--world", "scenario1", "--estimator", "explodes", "--estimator", "boir", "--operators", "p1",
            "--trials-per-operator", "1", "--jobs", "1", "--out", str(out), "--quiet", env=env)
    assert r.returncode == 1
    assert "estimator 'explodes' failed in update at t=0.2: ZeroDivisionError: kaboom (trial p1-00)" in r.stderr
    data = json.loads((out / "results.json").read_text())
    assert data["estimators"]["boir"]["accuracy"]["mean"] > 0
    assert "kaboom" in data["estimators"]["explodes"]["trials"][0]["error"]


def test_only_labelled_steps_are_scored():
    from testbed.runner import EstimatorOutcome, TrialResult

    probs = np.array([[0.9, 0.1], [0.2, 0.8], [0.6, 0.4], [0.3, 0.7]])
    tr = TrialResult("bag", "", 0, ["a", "b"], np.arange(4.0), np.array([-1, -1, 0, 1]), "",
                     {"e": EstimatorOutcome(probs)}, 3.0)
    s = tr.score("e")
    assert s.accuracy == 1.0 and s.steps == 2
    assert s.log_loss == pytest.approx(-(np.log10(0.6) + np.log10(0.7)) / 2)
    unlabelled = TrialResult("bag", "", 0, ["a", "b"], np.arange(4.0), np.full(4, -1), "", {"e": EstimatorOutcome(probs)}, 3.0)
    assert unlabelled.score("e") is None


def _misbehaving(tmp_path):
    from fakeplugins import MISBEHAVING, fake_distribution

    fake_distribution(tmp_path / "site", "misbehaving-plugin", {"tb_misbehaving": MISBEHAVING})
    return dict(os.environ, PYTHONPATH=str(tmp_path / "site"))


def test_estimators_failing_in_reset_update_construction_or_pickling_are_reported_and_dropped(tmp_path):
    env = _misbehaving(tmp_path)
    out = tmp_path / "out"
    r = run_testbed("run", "--world", "scenario1", "-e", "reset-raises", "-e", "exits", "-e", "locked",
                    "-e", "homebound", "-e", "cannot-build", "-e", "boir", "--operators", "p1",
                    "--trials-per-operator", "2", "--jobs", "2", "--out", str(out), "--quiet", env=env)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [
        "testbed: estimator 'reset-raises' failed in reset: KeyError: 'no such goal' (all 2 trials)",
        "testbed: estimator 'exits' failed in update at t=0: SystemExit: 3 (all 2 trials)",
        "testbed: estimator 'locked' cannot be sent to the parallel workers (TypeError: cannot pickle "
        "'_thread.lock' object); run it with --jobs 1 (all 2 trials)",
        "testbed: estimator 'homebound' cannot be unpickled in a parallel worker (ModuleNotFoundError: No module "
        "named 'tb_homebound'); install its plugin there or run it with --jobs 1 (all 2 trials)",
        "testbed: estimator 'cannot-build' cannot be constructed: ValueError: ctor boom (all 2 trials)",
    ], r.stderr
    data = json.loads((out / "results.json").read_text())
    assert data["estimators"]["boir"]["accuracy"]["mean"] > 0



def test_compare_names_the_world_of_each_failure(tmp_path):
    r = run_testbed("compare", "--world", "scenario1", "--world", "scenario3", "-e", "reset-raises", "-e", "nearest",
                    "--operators", "p1", "--trials-per-operator", "1", "--quiet", env=_misbehaving(tmp_path))
    assert r.returncode == 1
    assert r.stderr.splitlines() == [
        f"testbed: estimator 'reset-raises' failed in reset: KeyError: 'no such goal' (trial p1-00 in {world})"
        for world in ("scenario1", "scenario3")]


def test_an_estimator_that_cannot_be_pickled_runs_in_process_and_stderr_says_its_trials_share_it(tmp_path):
    """With --jobs 1 (and in score) it runs every trial on one instance; that used to be silent,
    although each trial is meant to have a copy of its own."""
    env = _misbehaving(tmp_path)
    note = ("testbed: estimator 'locked' cannot be copied for each trial (TypeError: cannot pickle '_thread.lock' "
            "object): its trials share one instance, so what its reset does not clear carries over")
    ran = run_testbed("run", "--world", "scenario1", "-e", "locked", "--operators", "p1", "--trials-per-operator", "2",
                      "--jobs", "1", "--json", "--quiet", env=env)
    assert ran.returncode == 0 and ran.stderr.strip() == note, ran.stderr
    assert len(json.loads(ran.stdout)["estimators"]["locked"]["trials"]) == 2
    scored = run_testbed("score", "--features", str(ROOT / "docs/examples/scenario1-example.csv"), "-e", "locked",
                         "--json", env=env)
    assert scored.returncode == 0 and scored.stderr.strip() == note, scored.stderr



def test_an_estimator_whose_defaults_its_check_params_refuses_is_dropped_not_blamed_on_the_user(tmp_path):
    """No --param was given, so the plugin's defaults are at fault: the others run, exit 1. It
    used to stop the command with exit 2, naming a parameter the user never set."""
    env = _meddling(tmp_path)
    failure = ("testbed: estimator 'refuses-its-defaults' refuses its own defaults: parameter tau: expected a "
               "number > 0, got 0.0")
    ran = run_testbed("run", "--world", "scenario1", "-e", "refuses-its-defaults", "-e", "nearest", "--operators", "p1",
                      "--trials-per-operator", "1", "--json", "--quiet", env=env)
    assert ran.returncode == 1 and ran.stderr.strip() == f"{failure} (trial p1-00)", ran.stderr
    assert json.loads(ran.stdout)["estimators"]["nearest"]["accuracy"]["mean"] > 0
    scored = run_testbed("score", "--features", str(ROOT / "docs/examples/scenario1-example.csv"),
                         "-e", "refuses-its-defaults", "-e", "nearest", "--json", env=env)
    assert scored.returncode == 1, scored.stderr
    results = json.loads(scored.stdout)["estimators"]
    assert results["refuses-its-defaults"]["error"].startswith("estimator 'refuses-its-defaults' refuses its own")
    assert results["nearest"]["accuracy"]["mean"] > 0


def _meddling(tmp_path, **env):
    from fakeplugins import MEDDLING, fake_distribution

    fake_distribution(tmp_path / "site", "meddling-plugin", {"tb_meddling": MEDDLING})
    return dict(os.environ, PYTHONPATH=str(tmp_path / "site"), **env)


def _per_trial(stdout: str, name: str) -> list[float]:
    return [row["log_loss"] for row in json.loads(stdout)["estimators"][name]["trials"]]


def test_every_trial_runs_its_own_copy_so_jobs_do_not_change_the_results(tmp_path):
    env = _meddling(tmp_path)
    runs = [run_testbed("run", "--world", "scenario1", "-e", "leaky", "--operators", "p1", "--trials-per-operator", "2",
                        "--jobs", jobs, "--json", "--quiet", env=env) for jobs in ("1", "2")]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    one_job, two_jobs = (_per_trial(r.stdout, "leaky") for r in runs)
    assert one_job == two_jobs


def test_no_estimator_can_change_what_the_others_see(tmp_path):
    env = _meddling(tmp_path)
    args = ("--world", "scenario1", "--operators", "p1", "--trials-per-operator", "2", "--jobs", "1", "--json", "--quiet")
    alone = run_testbed("run", "-e", "boir", *args, env=env)
    meddled = run_testbed("run", "-e", "writes-goals", "-e", "writes-maps", "-e", "writes-maps-goals", "-e",
                          "writes-positions", "-e", "writes-scan", "-e", "boir", *args, env=env)
    assert alone.returncode == 0 and meddled.returncode == 1, meddled.stderr
    assert meddled.stderr.strip().splitlines() == [
        "testbed: estimator 'writes-goals' failed in prepare: TypeError: 'ReadOnlyDict' object cannot be changed "
        "(all 2 trials)",
        "testbed: estimator 'writes-maps' failed in reset: ValueError: assignment destination is read-only "
        "(all 2 trials)",
        "testbed: estimator 'writes-maps-goals' failed in reset: TypeError: 'ReadOnlyDict' object cannot be "
        "changed (all 2 trials)",
        "testbed: estimator 'writes-positions' failed in reset: TypeError: 'ReadOnlyDict' object cannot be changed "
        "(all 2 trials)",
        "testbed: estimator 'writes-scan' failed in update at t=0: ValueError: assignment destination is read-only "
        "(all 2 trials)",
    ]
    assert _per_trial(meddled.stdout, "boir") == _per_trial(alone.stdout, "boir")


def test_only_the_estimators_asked_for_are_built(tmp_path):
    built = tmp_path / "built"
    env = _meddling(tmp_path, TB_BUILT=str(built))
    r = run_testbed("run", "--world", "scenario1", "-e", "boir", "--operators", "p1", "--trials-per-operator", "1",
                    "--quiet", env=env)
    assert r.returncode == 0, r.stderr
    assert not built.exists()
    assert run_testbed("estimators", env=env).returncode == 0 and built.exists()  # the check itself can fail


def test_a_parallel_worker_that_dies_is_one_line_and_exit_1(tmp_path):
    r = run_testbed("run", "--world", "scenario1", "-e", "crashes", "-e", "boir", "--operators", "p1",
                    "--trials-per-operator", "2", "--jobs", "2", "--quiet", "--out", str(tmp_path / "out"),
                    env=_meddling(tmp_path))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "testbed: error: scenario1: a parallel worker process died running a trial (TerminatedWorkerError: "), lines
    assert lines[0].endswith("no results were kept: run the estimators one at a time to find the one that crashes")
    assert not (tmp_path / "out").exists()  # made before the work, removed again


def test_a_factory_functions_parameters_are_in_the_results(tmp_path):
    r = run_testbed("run", "--world", "scenario1", "-e", "first-goal", "--param", "first-goal.weight=0.8",
                    "--operators", "p1", "--trials-per-operator", "1", "--json", "--quiet", env=_meddling(tmp_path))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["parameters"] == {"first-goal": {"weight": 0.8}}


def test_an_unpicklable_estimator_runs_with_one_job(tmp_path):
    r = run_testbed("run", "--world", "scenario1", "-e", "locked", "--operators", "p1", "--trials-per-operator", "2",
                    "--jobs", "1", "--json", "--quiet", env=_misbehaving(tmp_path))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["estimators"]["locked"]["accuracy"]["mean"] > 0


@pytest.mark.parametrize("args, message", [
    (["run", "--no-such-option"], "No such option '--no-such-option'. (see 'testbed run --help')"),
    # click raises these without the command's context: they pointed to 'testbed --help'
    (["run", "--world"], "Option '--world' requires an argument. (see 'testbed run --help')"),
    (["--quiet", "record"], "No such option '--quiet'. (see 'testbed --help')"),
    (["run", "--json=yes"], "Option '--json' does not take a value. (see 'testbed run --help')"),
    # click kept the last of two values, silently: scenario1 was never run
    (["run", "--world", "scenario1", "--world", "scenario2", "-e", "boir"],
     "--world: given more than once; it takes one value (see 'testbed run --help')"),
    (["record", "--world", "scenario1", "--operator", "p1", "--operator", "p2", "--out", "x"],
     "--operator: given more than once; it takes one value (see 'testbed record --help')"),
])
def test_a_usage_error_is_one_line_exit_2(args, message):
    r = run_testbed(*args)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"testbed: error: {message}"]


def test_no_more_workers_than_trials_are_started(monkeypatch):
    """--jobs 12 for 2 trials started 12 worker processes."""
    import testbed.parallel
    from testbed.runner import protocol_specs, run_trials

    asked = []
    monkeypatch.setattr(testbed.parallel, "ordered_map", lambda fn, calls, n_jobs, backend: asked.append(n_jobs) or [])
    for trials, jobs in ((2, 12), (1, 12), (3, 2)):
        list(run_trials(protocol_specs("scenario1", ["p1"], trials, 0), {}, rate=10.0, jobs=jobs))
    assert asked == [2, 1, 2]


def test_a_server_that_is_no_dask_scheduler_is_one_line(tmp_path):
    """An SSH server's banner gave a 57-line traceback (numpy could not allocate 2.8 EiB)."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def banner():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                try:
                    conn.sendall(b"SSH-2.0-OpenSSH_9.0\r\n" * 64)
                    conn.recv(1024)
                except OSError:
                    pass

    threading.Thread(target=banner, daemon=True).start()
    try:
        r = run_testbed("run", "--world", "scenario1", "-e", "boir", "--operators", "p1", "--trials-per-operator", "2",
                        "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{port}", "--quiet",
                        "--out", str(tmp_path / "out"), timeout=120)
    finally:
        server.close()
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and last.startswith(f"testbed: error: --scheduler: tcp://127.0.0.1:{port} does not answer "
                                                 "as a Dask scheduler ("), r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


def test_every_world_option_reads_the_same_in_help():
    from testbed.cli import cli

    worlds = [(name, param) for name, command in cli.commands.items() for param in command.params
              if "--world" in getattr(param, "opts", ())]
    assert len(worlds) >= 10
    assert {name: param.metavar for name, param in worlds} == {name: "NAME_OR_PATH" for name, _ in worlds}


def test_every_command_refuses_a_repeated_option():
    from testbed.cli import cli
    from testbed.commands.command import Command

    assert all(isinstance(command, Command) for command in cli.commands.values())


def test_a_repeated_option_still_completes_and_still_asks_for_help():
    """The check ran while the shell completed a line (an error in the terminal, no candidates)
    and before --help."""
    env = dict(os.environ, _TESTBED_COMPLETE="bash_complete", COMP_WORDS="testbed run --world scenario1 --world "
               "scenario2 -e bo", COMP_CWORD="7")
    r = subprocess.run([sys.executable, "-m", "testbed"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "plain,boir" in r.stdout.splitlines(), (r.stdout, r.stderr)
    r = run_testbed("run", "--world", "scenario1", "--world", "scenario2", "--help")
    assert r.returncode == 0 and r.stdout.startswith("Usage: testbed run")
    r = run_testbed("record", "--quiet", "--quiet", "--world", "scenario1", "--trials", "0", "--out", "x")  # flags may repeat
    assert r.stderr.strip() == "testbed: error: --trials: expected 1 to 100,000, got 0"


def test_options_that_take_several_values_may_repeat(tmp_path):
    r = run_testbed("compare", "--world", "scenario1", "--world", "scenario2", "-e", "boir", "-e", "nearest",
                    "--operators", "p1", "--trials-per-operator", "1", "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    assert list(json.loads(r.stdout)["scenarios"]) == ["scenario1", "scenario2"]


def test_model_options_no_estimator_asked_for_can_use_are_refused(tmp_path):
    """They were ignored, and the results named a model file that nothing had used."""
    short = ("--world", "scenario1", "--operators", "p1", "--trials-per-operator", "1", "--quiet")
    r = run_testbed("run", "-e", "boir", "-e", "nearest", *short, "--model", str(tmp_path / "none.npz"))
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "testbed: error: --model: none of the estimators asked for (boir, nearest) loads or trains a model"]
    r = run_testbed("score", "--features", str(ROOT / "docs/examples/scenario1-example.csv"), "-e", "boir", "--retrain")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "testbed: error: --retrain: none of the estimators asked for (boir) loads or trains a model"]
    assert list(tmp_path.iterdir()) == []


def test_an_output_folder_with_a_folder_in_the_way_is_left_as_it_was(tmp_path):
    out = tmp_path / "out"
    (out / "results.json").mkdir(parents=True)
    (out / "trial-p1-00.csv").write_text("earlier")
    r = run_testbed("run", "--world", "scenario1", "-e", "nearest", "--operators", "p1", "--trials-per-operator", "1",
                    "--out", str(out), "--quiet")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"testbed: error: {out / 'results.json'}: a folder is in the way of this output file; nothing was written"]
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "trial-p1-00.csv"]
    assert (out / "trial-p1-00.csv").read_text() == "earlier"


@pytest.mark.parametrize("command, output", [("run", "trial-p1-00.png"), ("compare", "compare-log_loss.png")])
def test_a_folder_in_the_way_of_an_output_file_is_found_before_the_work(tmp_path, command, output):
    """It was found when the results were written, after every trial had run, and lost them."""
    built = tmp_path / "built"
    out = tmp_path / "out"
    (out / output).mkdir(parents=True)
    r = run_testbed(command, "--world", "scenario1", "-e", "counted", "--operators", "p1", "--trials-per-operator", "1",
                    "--out", str(out), "--quiet", env=_meddling(tmp_path, TB_BUILT=str(built)))
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"testbed: error: {out / output}: a folder is in the way of this output file; nothing was written"]
    assert not built.exists() and sorted(p.name for p in out.iterdir()) == [output]


def test_run_writes_the_files_it_checks_before_the_work(tmp_path):
    from testbed.report import run_output_names

    r = run_testbed("run", "--world", "scenario1", "-e", "nearest", "--operators", "p1,p2", "--trials-per-operator", "1",
                    "--out", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(run_output_names(["p1-00", "p2-00"]))


def test_bad_input_writes_no_output_folder_and_a_world_is_compared_once(tmp_path):
    r = run_testbed("run", "--world", "nowhere", "-e", "boir", "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 2 and not (tmp_path / "out").exists()
    r = run_testbed("compare", "--world", "scenario1", "--world", str(ROOT / "worlds/scenario1.yaml"), "-e", "boir")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"testbed: error: --world: scenario1 and {ROOT / 'worlds/scenario1.yaml'} are both world 'scenario1'; "
        "give each world once"]


def test_a_model_file_name_too_long_is_bad_input_before_any_work(tmp_path):
    r = run_testbed("run", "--world", "scenario1", "-e", "boir", "-e", "mloii", "--model", "x" * 300 + ".npz",
                    "--operators", "p1", "--trials-per-operator", "1", "--quiet", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr == (
        f"testbed: error: estimator 'mloii': {'x' * 300}.npz: cannot read (File name too long)\n")
    assert not (tmp_path / "out").exists()


def test_a_bag_without_the_odometry_topic_is_refused_before_any_training(tmp_path):
    recorded = run_testbed("record", "--world", "scenario1", "--operator", "p1", "--out", str(tmp_path), "--no-scan",
                           "--quiet")
    assert recorded.returncode == 0, recorded.stderr
    bag = next(tmp_path.glob("*.bag"))
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "empty-cache"))  # mloii would train first
    r = run_testbed("run", "--bag", str(bag), "--world", "scenario1", "--odom-topic", "/nothere", "-e", "mloii",
                    env=env)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"testbed: error: {bag}: no odometry: topic /nothere is not in the bag "
        "(topics: /cmd_vel, /intent/true_goal, /odom, /testbed/trial, /tf)"]


def test_child_processes_get_the_resource_tracker_warnings_silenced():
    """joblib's resource tracker warns of semaphores after Ctrl-C stops the workers; the CLI's
    children start with that one warning filtered (and the user's own filters kept)."""
    import subprocess
    import sys

    probe = ("import os, subprocess, sys; from testbed.cli import main; sys.argv = ['testbed', '--version']\n"
             "try:\n    main()\nexcept SystemExit:\n    print(os.environ['PYTHONWARNINGS'])")
    env = dict(os.environ, PYTHONWARNINGS="error::DeprecationWarning")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True).stdout
    assert out.splitlines()[-1] == ("error::DeprecationWarning,"
                                    "ignore::UserWarning:joblib.externals.loky.backend.resource_tracker")



def test_a_command_that_is_done_ignores_ctrl_c_while_python_shuts_down():
    """Ctrl-C after a compare had written its output printed loky's exit hook's KeyboardInterrupt
    traceback ("Exception ignored in: <module 'threading'>"). main() called with no arguments is
    the command itself; called with some (the tests, a library) it leaves SIGINT alone."""
    import subprocess
    import sys

    probe = ("import atexit, signal, sys; from testbed.cli import main\n"
             "atexit.register(lambda: print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN))\n"
             "sys.argv = ['testbed', '--version']\n"
             "main({})\n")
    for argv, ignored in (("", "True"), ("['--version']", "False")):
        done = subprocess.run([sys.executable, "-c", probe.format(argv)], capture_output=True, text=True,
                              preexec_fn=default_sigint)
        assert done.returncode == 0 and done.stdout.splitlines()[-1] == ignored, done.stdout + done.stderr


class FailsInSecondTrial(Estimator):
    """Uniform, except that the second reset in this process raises: it fails in one trial of
    the run (counted on the class, as every trial runs a copy of the estimator)."""

    resets = 0

    def reset(self, goals, context):
        type(self).resets += 1
        if type(self).resets == 2:
            raise RuntimeError("second trial")
        self.n = len(goals)

    def update(self, step):
        return np.full(self.n, 1.0 / self.n)


def test_compare_report_shows_the_n_behind_each_figure_and_no_bar_for_nothing_scored(tmp_path):
    from testbed.compare import compare_results, comparison_dict, markdown_table, plot_comparison
    from testbed.plugins import make_estimator

    specs = protocol_specs("scenario1", ["p1", "p2", "p3", "p4"], 1, seed=0)
    FailsInSecondTrial.resets = 0
    ests = {"boir": make_estimator("boir"), "flaky": FailsInSecondTrial(), "broken": Broken()}
    run = RunResult("scenario1", list(ests), list(run_trials(specs, ests, jobs=1, lidar=False)))
    compared = compare_results([run])
    table = markdown_table(compared)
    assert "| flaky (n = 3) |" in table and "| broken (n = 0) |" in table and "| boir |" in table
    assert "| boir vs flaky (n = 3) |" in table and "| boir vs broken (n = 0) | - | - | - | - | - | - |" in table
    scenario = comparison_dict(compared)["scenarios"]["scenario1"]
    tests = {(t["a"], t["b"]): t for t in scenario["tests"]}
    assert tests[("boir", "broken")]["p"] is None and tests[("boir", "broken")]["stars"] == "-"
    assert {k: t["n"] for k, t in tests.items()} == {("boir", "flaky"): 3, ("boir", "broken"): 0,
                                                      ("flaky", "broken"): 0}
    assert {name: s["n"] for name, s in scenario["estimators"].items()} == {"boir": 4, "flaky": 3, "broken": 0}
    assert [p.name for p in plot_comparison(compared, tmp_path)] == ["compare-accuracy.png", "compare-log_loss.png"]
    from testbed.report import run_table

    rows = run_table(run).splitlines()  # run says it too: "4 trials" is not what flaky's mean is over
    assert rows[0] == "scenario1: 4 trials" and rows[3].startswith("boir  ")
    assert rows[4].startswith("flaky (n = 3)") and rows[5].startswith("broken (n = 0)")


def test_the_tables_print_each_figure_in_its_place():
    """run's table and compare.md's two tables show each summary and test where its header
    says: M before SD, the accuracy's p under accuracy, the log-loss's under log-loss."""
    from testbed.compare import compare_results, markdown_table
    from testbed.plugins import make_estimator
    from testbed.report import fmt, run_table

    specs = protocol_specs("scenario1", ["p1", "p2", "p3"], 2, seed=0)  # 6 pairs: enough for a 95 % CI
    ests = {"boir": make_estimator("boir"), "min-angle": make_estimator("min-angle")}
    run = RunResult("scenario1", list(ests), list(run_trials(specs, ests, jobs=1, lidar=False)))
    summary = {n: run.summary(n) for n in ests}
    rows = {line.split()[0]: line.split("  ") for line in run_table(run).splitlines()[3:]}
    for n, s in summary.items():
        cells = [c.strip() for c in rows[n] if c.strip()]
        assert cells[1:] == [f"{fmt(s['accuracy']['mean'], 2)} ({fmt(s['accuracy']['sd'], 2)})",
                             f"{fmt(s['log_loss']['mean'], 3)} ({fmt(s['log_loss']['sd'], 3)})"]
    [compared] = compare_results([run])
    table = {cells[1].strip(): [c.strip() for c in cells[2:-1]]
             for cells in (line.split("|") for line in markdown_table([compared]).splitlines() if line.startswith("| "))}
    for n, s in summary.items():
        assert table[n] == [f"M = {fmt(s['accuracy']['mean'], 2)}, SD = {fmt(s['accuracy']['sd'], 2)}", "-", "-",
                            f"M = {fmt(s['log_loss']['mean'], 3)}, SD = {fmt(s['log_loss']['sd'], 3)}", "-", "-"]
    acc, loss = compared.tests
    assert acc.metric == "accuracy" and loss.metric == "log_loss"
    assert table["boir vs min-angle"] == ["-", acc.statistic_text(), acc.p_text(), "-", loss.statistic_text(),
                                        loss.p_text()]
    assert acc.p_text() != loss.p_text()  # so that one in the other's place shows
    assert table["scenario1: boir vs min-angle"] == [
        f"{fmt(acc.difference, 2)} [{fmt(acc.ci_low, 2)}, {fmt(acc.ci_high, 2)}]", "-" if acc.effect_size is None
        else f"{'d' if acc.test == 'paired-t' else 'r'} = {acc.effect_size:.2f}",
        f"{fmt(loss.difference, 3)} [{fmt(loss.ci_low, 3)}, {fmt(loss.ci_high, 3)}]", "-" if loss.effect_size is None
        else f"{'d' if loss.test == 'paired-t' else 'r'} = {loss.effect_size:.2f}"]


def test_compare_trials_csv_holds_the_values_behind_every_figure():
    """Every mean, SD and test of compare.json can be recomputed from compare-trials.csv."""
    import csv
    import io

    from testbed.compare import compare_results, comparison_dict, trials_csv
    from testbed.plugins import make_estimator
    from testbed.stats import paired_test

    specs = protocol_specs("scenario1", ["p1", "p2", "p3", "p4"], 1, seed=0)
    FailsInSecondTrial.resets = 0
    ests = {"boir": make_estimator("boir"), "flaky": FailsInSecondTrial()}
    run = RunResult("scenario1", list(ests), list(run_trials(specs, ests, jobs=1, lidar=False)))
    compared = compare_results([run])
    rows = list(csv.DictReader(io.StringIO(trials_csv(compared))))
    assert [(r["estimator"], r["trial"]) for r in rows] == [(n, t.label) for n in ests for t in run.trials]
    assert [r["error"] != "" for r in rows if r["estimator"] == "flaky"] == [False, True, False, False]
    values = {(n, m): np.array([float(r[m]) if r[m] else np.nan for r in rows if r["estimator"] == n])
              for n in ests for m in ("accuracy", "log_loss")}
    saved = comparison_dict(compared)["scenarios"]["scenario1"]
    for m in ("accuracy", "log_loss"):
        boir, flaky = values["boir", m], values["flaky", m]
        assert np.array_equal(boir, run.metric_values("boir", m))
        assert np.mean(boir) == pytest.approx(saved["estimators"]["boir"][m]["mean"], rel=1e-12)
        both = np.isfinite(flaky)
        recomputed = paired_test("boir", "flaky", m, boir[both], flaky[both]).as_dict()
        assert recomputed == next(t for t in saved["tests"] if t["metric"] == m)


def test_trials_that_end_at_the_time_limit_are_reported(capsys):
    """An operator stuck at a gap too narrow for the robot drove until the time limit, and the
    trial was scored like any other without a word."""
    from testbed.commands.reporting import report_trial_notes
    from testbed.plugins import make_estimator

    specs = protocol_specs("scenario1", ["p1", "p2"], 1, seed=0)
    run = RunResult("scenario1", ["nearest"], list(run_trials(specs, {"nearest": make_estimator("nearest")}, jobs=1,
                                                               lidar=False)))
    assert [tr.end for tr in run.trials] == ["reached", "reached"]
    report_trial_notes(run)
    assert capsys.readouterr().err == ""
    run.trials[1].end = "max_time"
    report_trial_notes(run)
    assert capsys.readouterr().err == ("testbed: scenario1: 1 of 2 trials ended at the time limit before the "
                                       "operator reached its goal (p2-00): stuck, e.g. at a gap too narrow for "
                                       "the robot?\n")


def test_a_doorway_too_narrow_for_the_robot_ends_trials_at_the_time_limit_and_run_says_so(tmp_path):
    """0.95 m: the maps (0.45 m of inflation each side) let the path through, the Husky does not."""
    import yaml

    door = {"name": "door", "arena": {"min": [0, 0], "max": [10, 8]},
            "obstacles": [{"type": "box", "center": [5, 1.7625], "size": [0.2, 3.525]},
                          {"type": "box", "center": [5, 6.2375], "size": [0.2, 3.525]}],
            "goals": {"a": [8, 6], "b": [8, 2]}, "start": {"pose": [2, 2, 0]}}
    path = tmp_path / "door.yaml"
    path.write_text(yaml.safe_dump(door))
    r = run_testbed("run", "--world", str(path), "-e", "nearest", "--operators", "p1", "--trials-per-operator", "1",
                    "--jobs", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "testbed: door: 1 of 1 trials ended at the time limit before the operator reached its goal (p1-00)" in r.stderr


def _figures_drawn(monkeypatch, module, plot, *args) -> list:
    """The figures `plot` draws (through `module.save_png`), rendered."""
    figures = []
    monkeypatch.setattr(module, "save_png", lambda fig, path: (fig.canvas.draw(), figures.append(fig)))
    plot(*args)
    return figures


def _bar_heights_drawn(monkeypatch, module, plot, *args) -> list[list[float]]:
    """The bar heights of each figure `plot` draws (through `module.save_png`), per axes' bars."""
    import matplotlib.patches

    return [[p.get_height() for p in fig.axes[0].patches if isinstance(p, matplotlib.patches.Rectangle)]
            for fig in _figures_drawn(monkeypatch, module, plot, *args)]


def test_figures_draw_no_bar_for_an_estimator_that_scored_nothing(tmp_path, monkeypatch):
    """Not a bar of 0, which for log-loss would read as a perfect score."""
    import testbed.compare
    import testbed.report
    from testbed.plugins import make_estimator

    specs = protocol_specs("scenario1", ["p1", "p2"], 1, seed=0)
    ests = {"uniform": make_estimator("uniform"), "broken": Broken()}
    run = RunResult("scenario1", list(ests), list(run_trials(specs, ests, jobs=1, lidar=False)))
    accuracy, log_loss = _bar_heights_drawn(monkeypatch, testbed.report, testbed.report.plot_run, run, tmp_path)[:2]
    assert accuracy[0] == pytest.approx(100 / 3) and log_loss[0] == pytest.approx(math.log10(3))
    assert math.isnan(accuracy[1]) and math.isnan(log_loss[1])
    compared = testbed.compare.compare_results([run])
    for heights in _bar_heights_drawn(monkeypatch, testbed.compare, testbed.compare.plot_comparison, compared, tmp_path):
        assert heights[0] > 0 and math.isnan(heights[1])


@pytest.mark.parametrize("n", [3, 12, 20, 50])
def test_trial_plots_tell_the_goals_that_matter_apart(n):
    """Colours came from the ten-colour cycle (g07 and g17 of 20 goals alike, the true goal's
    strip ambiguous), and the legend of 50 goals squeezed the panels."""
    from types import SimpleNamespace

    from matplotlib.colors import to_hex

    from testbed.report import OTHER_GOALS, goal_colours

    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.full(n, 0.05), size=30)
    labels = np.array([-1] * 5 + [n - 1] * 10 + [n // 2] * 15)
    trial = SimpleNamespace(goals=[f"g{k}" for k in range(n)], labels=labels,
                            outcomes={"x": SimpleNamespace(probabilities=p), "failed": SimpleNamespace(probabilities=None)})
    colours, shown, title = goal_colours(trial, ["x", "failed"])
    coloured = [to_hex(colours[k]) for k in shown]
    assert len(set(coloured)) == len(coloured) and to_hex(OTHER_GOALS) not in coloured
    if n <= 20:
        assert shown == list(range(n)) and title == "goal"
    else:
        assert len(shown) == 18 and {n - 1, n // 2} <= set(shown) and title == f"goal (18 of {n};\nthe rest grey)"
        peaks = p.max(axis=0)
        greyed = [k for k in range(n) if k not in shown]
        assert all(colours[k] == OTHER_GOALS for k in greyed)
        assert max(peaks[greyed]) <= min(peaks[k] for k in shown if k not in (n - 1, n // 2))


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_figures_keep_text_readable_and_say_what_they_leave_out(tmp_path, monkeypatch):
    """The trial plot's goal legend hides no curve and not the true-goal strip; a long world
    name neither runs off a title nor onto its neighbour under the bars; a bar over fewer
    trials, or none, says how many; the accuracy axis stops at 100 %; a single trial's
    undefined SD draws no error bar (which would read as an SD of 0)."""
    import yaml

    import testbed.compare
    import testbed.report
    from testbed.plugins import make_estimator

    world = yaml.safe_load(Path("worlds/scenario4.yaml").read_text())
    world["name"] = "warehouse-east-wing-evaluation-layout-with-five-goals-and-more"
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(world))
    runs = []
    for name in (str(path), str(path).replace("long", "long2")):
        Path(name).write_text(path.read_text().replace("east-wing", "west-wing"))
        ests = {"nearest": make_estimator("nearest"), "broken": Broken()}
        runs.append(RunResult(name, list(ests), list(run_trials(protocol_specs(name, ["p1"], 1, seed=0), ests, jobs=1,
                                                                        lidar=False))))
    run = runs[0]
    run.world = world["name"]
    accuracy, _, trial = _figures_drawn(monkeypatch, testbed.report, testbed.report.plot_run, run, tmp_path)
    for fig in (accuracy, trial):
        title = fig.axes[0].title.get_window_extent()
        assert fig.bbox.x0 <= title.x0 and title.x1 <= fig.bbox.x1
    legend = trial.legends[0].get_window_extent()
    assert not any(_overlap(legend, ax.get_window_extent()) for ax in trial.axes)
    from matplotlib.container import ErrorbarContainer

    errorbars = [c for c in accuracy.axes[0].containers if isinstance(c, ErrorbarContainer)]
    assert errorbars and not any(len(seg) for c in errorbars for seg in c.lines[2][0].get_segments())  # one trial
    for fig in _figures_drawn(monkeypatch, testbed.compare, testbed.compare.plot_comparison,
                              testbed.compare.compare_results(runs), tmp_path):
        ax = fig.axes[0]
        ticks = [t.get_window_extent() for t in ax.get_xticklabels()]
        assert not _overlap(ticks[0], ticks[1]) and fig.bbox.x0 <= ticks[0].x0
        assert [t.get_text() for t in ax.texts if t.get_text().startswith("n =")] == ["n = 0", "n = 0"]
    table = testbed.compare.markdown_table(testbed.compare.compare_results(runs))
    assert "(1 trial) |" in table and "trials)" not in table  # was "(1 trials)"
    assert "over 1 trial (M, SD)" in accuracy.axes[0].get_title().replace("\n", " ")
    high = {"n": 1, "accuracy": {"mean": 95.0, "sd": 10.0}, "log_loss": {"mean": 0.1, "sd": 0.05}}
    monkeypatch.setattr(RunResult, "summary", lambda self, name: high)  # bars that reach past 100 %
    accuracy = _figures_drawn(monkeypatch, testbed.report, testbed.report.plot_run, run, tmp_path)[0]
    compared = _figures_drawn(monkeypatch, testbed.compare, testbed.compare.plot_comparison,
                              testbed.compare.compare_results(runs), tmp_path)[0]
    for ax in (accuracy.axes[0], compared.axes[0]):
        assert ax.get_ylim()[1] > 100 and max(ax.get_yticks()) == 100


@pytest.mark.parametrize("args, option", [
    (["score", "--features", "", "-e", "boir"], "--features"),
    (["record", "--world", "scenario1", "--out", ""], "--out"),
    (["train", "--world", "scenario1", "--out", ""], "--out"),
    (["show", "--world", "scenario1", "--out", ""], "--out"),
    (["compare", "--out", ""], "--out"),
])
def test_an_empty_path_is_refused_not_taken_for_the_current_folder(tmp_path, args, option):
    r = run_testbed(*args, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith(f"testbed: error: Invalid value for '{option}': expected a path, got ''")
    assert len(r.stderr.splitlines()) == 1 and not list(tmp_path.iterdir())


@pytest.mark.parametrize("command, jobs", [("run", "1"), ("compare", "2")])
def test_an_estimator_that_hangs_is_dropped_at_the_timeout(tmp_path, command, jobs):
    """In this process (--jobs 1) and in the workers: a blocking call, and a loop that swallows
    every Exception, are both cut off, and the others score."""
    r = run_testbed(command, "--world", "scenario1", "-e", "sleeps", "-e", "spins", "-e", "boir", "--operators", "p1",
                    "--trials-per-operator", "2", "--jobs", jobs, "--timeout", "0.5", "--json", "--quiet",
                    env=_misbehaving(tmp_path), timeout=120)
    assert r.returncode == 1, r.stderr
    scope = " in scenario1" if command == "compare" else ""
    assert r.stderr.strip().splitlines() == [
        f"testbed: estimator 'sleeps' ran over its 0.5 s time limit in update at t=1 (all 2 trials{scope})",
        f"testbed: estimator 'spins' ran over its 0.5 s time limit in reset (all 2 trials{scope})",
    ], r.stderr
    data = json.loads(r.stdout)
    boir = data["estimators"]["boir"] if command == "run" else data["scenarios"]["scenario1"]["estimators"]["boir"]
    assert boir["accuracy"]["mean"] > 0
