"""Feature logs (strict reading, exact writing) and `testbed score` on them."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import TOY_BAYES_TREES, TOY_BAYES_TRIALS
from testbed.cli import main
from testbed.errors import InputError
from testbed.featurelog import read_feature_log, write_feature_log
from testbed.features import FeatureStage, Indication
from testbed.plugins import make_estimator
from testbed_cli import run_testbed

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs/examples/scenario1-example.csv"


def cli(capsys, *args):
    with pytest.raises(SystemExit) as exited:
        main(list(args))
    out, err = capsys.readouterr()
    return exited.value.code, out, err


def rewrite(src: Path, dst: Path, edit) -> Path:
    with open(src, newline="") as fh:
        rows = list(csv.reader(fh))
    edit(rows)
    with open(dst, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return dst


def test_written_logs_read_back_exactly(tmp_path):
    stage = FeatureStage({"a": (3.0, 4.0), "b": (-1.0, 2.0)})
    steps = [stage.step(0.1 * i, (0.1 * i, 0.0, 0.2), (1.0, 0.1, 0.05),
                        events=[Indication(3.0, 4.5)] if i == 2 else ()) for i in range(5)]
    path = tmp_path / "log.csv"
    write_feature_log(path, steps, ["a", "a", "b", "b", "a"])
    log = read_feature_log(path)
    assert log.goals == ("a", "b") and list(log.labels) == [0, 0, 1, 1, 0]
    for original, read in zip(steps, log.iter_steps(), strict=True):
        assert read.t == original.t and read.pose == original.pose and read.velocity == original.velocity
        assert read.events == original.events
        for name in ("distance", "bearing", "angle", "approach_speed", "path_length"):
            np.testing.assert_array_equal(getattr(read, name), getattr(original, name))
    positions = log.positions()
    assert list(positions) == ["a", "b"]
    assert positions["a"] == pytest.approx((3.0, 4.0)) and positions["b"] == pytest.approx((-1.0, 2.0))
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]  # no temp file left behind
    with pytest.raises(ValueError):
        next(log.iter_steps()).distance[0] = 0.0  # shared by every estimator: read-only


@pytest.mark.parametrize("labels", [[0, 0, 1, 1, 0], ["a", "a", "zz", "b", "a"]])
def test_a_label_that_is_no_goal_name_is_refused_before_writing(tmp_path, labels):
    """Goal indices, the other natural thing to pass, made logs the reader refuses."""
    stage = FeatureStage({"a": (3.0, 4.0), "b": (-1.0, 2.0)})
    steps = [stage.step(0.1 * i, (0.1 * i, 0.0, 0.2), (1.0, 0.1, 0.05)) for i in range(5)]
    with pytest.raises(ValueError, match=r"label .* is not a goal name \(goals: a, b\)"):
        write_feature_log(tmp_path / "log.csv", steps, labels)
    assert not list(tmp_path.iterdir())


def test_the_shipped_example_is_a_scenario1_drive():
    from testbed.world import load_world

    log = read_feature_log(EXAMPLE)
    world = load_world("scenario1")
    assert log.goals == tuple(world.goals) and 100 <= len(log.t) <= 500
    assert log.labels[0] == 1 and log.labels[-1] == 0  # heads for b, then a (the task)
    for g, (x, y) in log.positions().items():
        assert world.goals[g] == pytest.approx((x, y), abs=1e-3)


def test_logs_without_optional_columns(tmp_path):
    path = tmp_path / "minimal.csv"
    path.write_text("t,label,g.distance,g.bearing,g.angle,g.approach_speed,g.path_length,"
                    "h.distance,h.bearing,h.angle,h.approach_speed,h.path_length\n"
                    "0,h,1,0.5,0.5,0.1,inf,2,-0.1,0.1,0.3,2.5\n")
    log = read_feature_log(path)
    step = next(log.iter_steps())
    assert step.pose is None and step.velocity is None and log.positions() is None
    assert math.isinf(step.path_length[0])


def test_a_byte_order_mark_before_the_header_is_ignored(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + EXAMPLE.read_bytes())
    log, example = read_feature_log(path), read_feature_log(EXAMPLE)
    assert log.goals == example.goals and np.array_equal(log.t, example.t)


def test_blank_lines_before_the_header_are_skipped_and_rows_keep_their_line_numbers(tmp_path):
    """A blank first line read as a header of no columns ("column 't': missing column")."""
    path = tmp_path / "blank.csv"
    lines = EXAMPLE.read_text().splitlines(keepends=True)
    path.write_text("\n ,\n" + "".join(lines))
    log, example = read_feature_log(path), read_feature_log(EXAMPLE)
    assert log.goals == example.goals and np.array_equal(log.t, example.t)
    path.write_text("\n\n" + lines[0].replace("a.angle", "a.heading") + "".join(lines[1:]))
    with pytest.raises(InputError, match=r"blank.csv: row 3: column 'a.heading': unknown column"):
        read_feature_log(path)


@pytest.mark.parametrize("edit, message", [
    (lambda rows: [r.pop(10) for r in rows], "row 1: column 'a.angle': missing column"),
    (lambda rows: rows[4].__setitem__(1, "z"), "row 5: column 'label': 'z' is no goal (goals: a, b, c)"),
    (lambda rows: rows[2].__setitem__(8, "abc"), "row 3: column 'a.distance': not a number ('abc')"),
    (lambda rows: rows[3].__setitem__(13, "nan"), "row 4: column 'b.distance': not a finite number ('nan')"),
    (lambda rows: rows[6].pop(), "row 7: 22 cells, the header has 23"),
    (lambda rows: rows[0].__setitem__(9, "a.heading"), "row 1: column 'a.heading': unknown column"),
    (lambda rows: [rows[0].__setitem__(k, "a ." + rows[0][k][2:]) for k in range(8, 13)],
     "row 1: column 'a .distance': goal name 'a ' has spaces at its ends"),
    (lambda rows: [r.pop(3) for r in rows], "row 1: column 'y': missing column"),
    (lambda rows: rows.__delitem__(slice(1, None)), "no data rows"),
    (lambda rows: rows[4].__setitem__(12, "-inf"), "row 5: column 'a.path_length': not a finite number ('-inf')"),
    (lambda rows: rows[5].__setitem__(0, "0.3"), "row 6: column 't': 0.3 is not after the previous row's 0.3 "
                                                 "(rows must be in time order)"),
    (lambda rows: rows.__setitem__(slice(4, 6), rows[5:3:-1]), "row 6: column 't': "),
    (lambda rows: [r.__setitem__(1, "") for r in rows[1:]], "column 'label': every row is empty"),
    (lambda rows: rows[4].__setitem__(9, "7.5"), "row 5: column 'a.bearing': 7.5 is not in [-pi, pi] rad"),
    (lambda rows: rows[4].__setitem__(10, "-0.1"), "row 5: column 'a.angle': -0.1 is not in [0, pi] rad"),
    (lambda rows: rows[4].__setitem__(10, "0.9"), "row 5: column 'a.angle': 0.9 is not |a.bearing| (0.5"),
    (lambda rows: rows[2].__setitem__(8, "1_000"), "row 3: column 'a.distance': not a number ('1_000')"),
    (lambda rows: rows[2].__setitem__(8, "\u0661\u0662"), "row 3: column 'a.distance': not a number ('\u0661\u0662')"),
    (lambda rows: rows[4].__setitem__(8, "-2"), "row 5: column 'a.distance': -2 is not >= 0 m"),
    (lambda rows: rows[4].__setitem__(8, "1e308"), "row 5: column 'a.distance': '1e308' is beyond ±1e+09, "
                                                   "no robot's value"),
    (lambda rows: rows[4].__setitem__(2, "-2e9"), "row 5: column 'x': '-2e9' is beyond ±1e+09"),
    (lambda rows: rows[1].__setitem__(0, "-1e16"), "row 2: column 't': '-1e16' is beyond ±1e+10, no clock's seconds"),
    (lambda rows: rows.__setitem__(slice(None), [[c for c, h in zip(r, rows[0]) if not h.startswith(("b.", "c."))]
                                                 for r in rows]),
     "row 1: expected the columns of at least 2 goals (GOAL.distance, ...), got only a's"),
])
def test_bad_logs_name_file_row_and_column(tmp_path, edit, message):
    path = rewrite(EXAMPLE, tmp_path / "bad.csv", edit)
    with pytest.raises(InputError) as caught:
        read_feature_log(path)
    assert str(caught.value).startswith(f"{path}: {message}")


def test_rows_are_lines_of_the_file_also_where_the_csv_reader_fails(tmp_path):
    """A stray quote, text that is not UTF-8, and a quoted cell over two lines: each error names
    the line of the file (they named none, a byte offset, or counted records, not lines)."""
    lines = EXAMPLE.read_bytes().split(b"\n")
    cases = {
        "quote": (lines[:6] + [b'"' + lines[6]] + lines[7:] * 20, "row 7: cannot read the row (field larger than "
                                                                    "field limit (131072): a quote not closed?)"),
        "latin1": (lines[:2] + [lines[2] + b",caf\xe9"] + lines[3:], "row 3: not UTF-8 text (byte 0xe9); save the log"),
        "bom": ([b"\xef\xbb\xbf" + lines[0], b"\xff" + lines[1]] + lines[2:],  # the mark was counted out
                "row 2: not UTF-8 text (byte 0xff); save the log"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.csv"
        path.write_bytes(b"\n".join(content))
        with pytest.raises(InputError) as caught:
            read_feature_log(path)
        assert str(caught.value).startswith(f"{path}: {message}"), caught.value
    header = lines[0].split(b",")
    label = header.index(b"label")
    cells = [line.split(b",") for line in lines[1:13]]
    cells[3][label] = b'"' + cells[3][label] + b'\n"'  # row 5's label over lines 5 and 6
    cells[11][header.index(b"a.distance")] = b"abc"  # on line 14 of the file
    path = tmp_path / "multiline.csv"
    path.write_bytes(b"\n".join([lines[0], *(b",".join(c) for c in cells)]) + b"\n")
    with pytest.raises(InputError) as caught:
        read_feature_log(path)
    assert str(caught.value) == f"{path}: row 14: column 'a.distance': not a number ('abc')"


def test_logs_written_with_few_digits_read_back_at_the_ends_of_their_ranges(tmp_path):
    """-pi written with 4 digits is -3.142, past -pi: the reader's range check lets rounding by."""
    stage = FeatureStage({"a": (-3.0, 0.0), "b": (3.0, 0.0)})
    steps = [stage.step(0.1 * i, (0.0, 1e-7 * (i - 2), 0.0), (0.0, 0.0, 0.0)) for i in range(5)]
    assert min(s.bearing[0] for s in steps) < -3.1415
    for precision in (2, 3, 4, 5, 7):
        write_feature_log(tmp_path / "few.csv", steps, ["a"] * 5, precision=precision)
        assert read_feature_log(tmp_path / "few.csv").labels.tolist() == [0] * 5


def test_times_get_the_digits_they_need_to_stay_in_order(tmp_path):
    """With 3 digits a trial's times from 100 s on were all written 100, which the reader refuses."""
    stage = FeatureStage({"a": (-3.0, 0.0), "b": (3.0, 0.0)})
    steps = [stage.step(99.8 + 0.1 * i, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) for i in range(5)]
    write_feature_log(tmp_path / "long.csv", steps, ["a"] * 5, precision=3)
    times = [line.split(",", 1)[0] for line in (tmp_path / "long.csv").read_text().splitlines()[1:]]
    assert times == ["99.8", "99.9", "100", "100.1", "100.2"]
    assert read_feature_log(tmp_path / "long.csv").labels.tolist() == [0] * 5
    write_feature_log(tmp_path / "short.csv", steps[:1] + steps[-1:], ["a"] * 2, precision=3)
    assert [line.split(",", 1)[0] for line in (tmp_path / "short.csv").read_text().splitlines()[1:]] == ["99.8", "100"]


def test_the_writer_refuses_what_the_reader_would(tmp_path):
    stage = FeatureStage({"a": (3.0, 4.0), "b": (-1.0, 2.0)})
    steps = [stage.step(0.1 * i, (0.1 * i, 0.0, 0.2), (1.0, 0.1, 0.05)) for i in range(3)]
    with pytest.raises(ValueError, match="time order"):
        write_feature_log(tmp_path / "log.csv", steps[::-1], ["a"] * 3)
    with pytest.raises(ValueError, match="every label is unknown"):
        write_feature_log(tmp_path / "log.csv", steps, [None, "", None])
    alone = FeatureStage({"a": (3.0, 4.0)})
    with pytest.raises(ValueError, match="at least 2 goals"):
        write_feature_log(tmp_path / "log.csv", [alone.step(0.1 * i, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) for i in range(3)],
                          ["a"] * 3)
    assert not list(tmp_path.iterdir())


def test_rows_without_a_label_are_fed_to_the_estimators_but_not_scored(tmp_path):
    """As the runner does with the steps of a bag before its first /intent/true_goal."""
    from testbed.scoring import score_logs
    from testbed.estimator import Context
    from testbed.metrics import score_trial
    from testbed.plugins import make_estimator
    from testbed.runner import run_estimator

    path = rewrite(EXAMPLE, tmp_path / "late.csv", lambda rows: [r.__setitem__(1, "") for r in rows[1:11]])
    log, example = read_feature_log(path), read_feature_log(EXAMPLE)
    assert (log.labels[:10] == -1).all() and np.array_equal(log.labels[10:], example.labels[10:])
    probs = run_estimator("boir", make_estimator("boir"), list(example.iter_steps()), list(example.goals),
                          Context(positions=example.positions())).probabilities
    expected = score_trial(probs[10:], example.labels[10:])
    scored = score_logs([log], ["boir"])[0]["boir"]["trials"][0]
    assert scored["accuracy"] == 100.0 * expected.accuracy and scored["log_loss"] == expected.log_loss
    # written back with None (or "") for the unknown labels, it reads the same
    write_feature_log(tmp_path / "again.csv", list(log.iter_steps()), [None] * 10 + [log.goals[k] for k in log.labels[10:]])
    assert np.array_equal(read_feature_log(tmp_path / "again.csv").labels, log.labels)


def test_a_log_given_twice_is_refused(capsys, tmp_path):
    """It would count as two trials (n = 2, SD 0)."""
    code, _, err = cli(capsys, "score", "--features", str(EXAMPLE), str(EXAMPLE.parent / ".." / "examples" / EXAMPLE.name),
                       "-e", "boir")
    assert code == 2 and err.startswith("testbed: error: ") and "given more than once" in err


def test_score_json_has_the_documented_shape(capsys):
    code, out, _ = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "boir", "-e", "uniform", "--json")
    assert code == 0
    result = json.loads(out)["estimators"]
    assert list(result) == ["boir", "uniform"]
    boir = result["boir"]
    assert set(boir) == {"accuracy", "log_loss", "n", "trials"} and boir["n"] == 1
    assert boir["accuracy"]["sd"] is None and boir["log_loss"]["sd"] is None  # one trial
    assert boir["trials"] == [{"file": str(EXAMPLE), "accuracy": boir["accuracy"]["mean"],
                               "log_loss": boir["log_loss"]["mean"]}]
    assert result["uniform"]["accuracy"]["mean"] == pytest.approx(100 / 3)
    assert result["uniform"]["log_loss"]["mean"] == pytest.approx(math.log10(3))
    assert boir["accuracy"]["mean"] > 60 and boir["log_loss"]["mean"] < math.log10(3)
    assert json.loads(out)["parameters"] == {"boir": make_estimator("boir").get_params(), "uniform": {}}


def test_score_says_which_parameters_param_set(capsys):
    """As run and compare do: under the table, and in the JSON's parameters."""
    args = ["score", "--features", str(EXAMPLE), "-e", "boir", "--param", "boir.switch_prob=0.05"]
    code, out, _ = cli(capsys, *args)
    assert code == 0 and out.endswith("\nParameters set: boir switch_prob=0.05; the rest at their defaults.\n")
    code, out, _ = cli(capsys, *args, "--json")
    assert json.loads(out)["parameters"]["boir"] == {**make_estimator("boir").get_params(), "switch_prob": 0.05}


def test_score_several_files_gives_mean_and_sample_sd(capsys, tmp_path):
    second = rewrite(EXAMPLE, tmp_path / "second.csv", lambda rows: rows.__delitem__(slice(60, None)))
    code, out, _ = cli(capsys, "score", "--features", str(EXAMPLE), str(second), "-e", "min-angle", "--json")
    assert code == 0
    result = json.loads(out)["estimators"]["min-angle"]
    accs = [t["accuracy"] for t in result["trials"]]
    assert len(accs) == 2 and result["accuracy"]["sd"] == pytest.approx(np.std(accs, ddof=1))
    code, text, _ = cli(capsys, "score", "--features", str(EXAMPLE), "--features", str(second), "-e", "min-angle")
    assert code == 0 and "mean over 2 logs: accuracy" in text and str(second) in text


def test_score_with_a_world_uses_its_goals(capsys, tmp_path):
    code, out, _ = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "boir", "--world", "scenario1", "--json")
    assert code == 0 and json.loads(out)["estimators"]["boir"]["trials"]
    # scenario2 has goals a, b, c too, but elsewhere: the log's poses give that away.
    code, _, err = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "boir", "--world", "scenario2")
    assert code == 2 and "goal a is at (24.44, 12.73) in the log, (4.6, -13.3) in world scenario2" in err
    code, _, err = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "boir", "--world", "training2")
    assert code == 2 and "goals a, b, c are not world training2's goals (a, b, c, d, e, in this order)" in err


def test_score_quiet_hides_a_models_training_bars(tmp_path):
    """As run's and train's --quiet do: the progress bars and the trained-model line go (that
    they show without it is check's test; test_plugins checks that both pass `quiet` on)."""
    quiet = run_testbed("score", "--features", str(EXAMPLE), "-e", "mloii", "--param", "mloii.trials=6", "--world",
                        "scenario1", "--quiet", env={**os.environ, "XDG_CACHE_HOME": str(tmp_path)})
    assert quiet.returncode == 0 and quiet.stderr == "" and "mloii\n  " in quiet.stdout, quiet.stderr


def test_an_indication_without_poses_fails_boir_only_and_says_what_would_place_it(capsys, tmp_path):
    """An indication is a point in the map: without pose columns only --world places the goals.
    BOIR's AIRM cannot use it and fails saying so; an estimator that ignores it scores the log."""
    path = tmp_path / "nopose.csv"
    path.write_text("t,label,a.distance,a.bearing,a.angle,a.approach_speed,a.path_length,"
                    "b.distance,b.bearing,b.angle,b.approach_speed,b.path_length,indication_x,indication_y\n"
                    "0,a,1,0.5,0.5,0.1,2,2,-0.1,0.1,0.3,2.5,,\n"
                    "0.1,a,1,0.5,0.5,0.1,2,2,-0.1,0.1,0.3,2.5,3.0,4.0\n")
    code, out, _ = cli(capsys, "score", "--features", str(path), "-e", "boir", "-e", "uniform", "--json")
    scores = json.loads(out)["estimators"]
    assert code == 1 and scores["uniform"]["accuracy"]["mean"] == 50.0
    assert scores["boir"]["trials"][0]["error"].endswith("nothing places the goals there: score the feature log "
                                                         "with --world, or give it pose columns (x, y, yaw)")


def test_score_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = rewrite(EXAMPLE, tmp_path / "bad.csv", lambda rows: rows[9].__setitem__(2, "east"))
    run = subprocess.run([sys.executable, "-m", "testbed", "score", "--features", str(bad), "-e", "boir"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr == f"testbed: error: {bad}: row 10: column 'x': not a number ('east')\n"


def test_a_missing_log_or_a_folder_is_named_so(capsys, tmp_path):
    code, _, err = cli(capsys, "score", "--features", str(tmp_path / "absent.csv"), "-e", "boir")
    assert code == 2 and err == f"testbed: error: {tmp_path / 'absent.csv'}: no such feature log\n"
    code, _, err = cli(capsys, "score", "--features", str(tmp_path), "-e", "boir")
    assert code == 2 and err == f"testbed: error: {tmp_path}: is a folder, not a feature log\n"


def test_score_unknown_estimator_lists_the_known_ones(capsys):
    code, _, err = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "bior")
    assert code == 2 and "unknown estimator 'bior' (known estimators: boir, dragan, min-angle" in err


def test_the_example_log_is_what_the_generator_writes(tmp_path):
    out = tmp_path / "regenerated.csv"
    run = subprocess.run([sys.executable, str(ROOT / "tools/make_example_feature_log.py"), str(out)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    shipped, regenerated = read_feature_log(EXAMPLE), read_feature_log(out)
    np.testing.assert_array_equal(regenerated.labels, shipped.labels)
    np.testing.assert_array_equal(regenerated.pose, shipped.pose)
    for name, values in shipped.features.items():
        if name != "path_length":  # the one feature that depends on the maps module's grid
            np.testing.assert_array_equal(regenerated.features[name], values)
    np.testing.assert_allclose(regenerated.features["path_length"], shipped.features["path_length"], rtol=0.02)


def test_an_input_error_in_reset_is_bad_input_and_other_failures_stay_the_estimators():
    """A model for other goals is refused in reset when there is no world to check it against
    in prepare: an InputError, as from prepare; anything else (an estimator's bug) stays that
    estimator's failure, and so does an InputError while updating."""
    from testbed.estimator import Context, Estimator
    from testbed.runner import run_estimator

    class Refuses(Estimator):
        def __init__(self, error: Exception, when: str = "reset"):
            self.error, self.when = error, when

        def reset(self, goals, context):
            if self.when == "reset":
                raise self.error

        def update(self, step):
            raise self.error

    example = read_feature_log(EXAMPLE)
    steps, goals = list(example.iter_steps()), list(example.goals)
    with pytest.raises(InputError) as err:
        run_estimator("m", Refuses(InputError("m.npz: metadata.classes: for goals x, y")), steps, goals, Context())
    assert str(err.value) == "estimator 'm': m.npz: metadata.classes: for goals x, y"
    outcome = run_estimator("m", Refuses(ValueError("a bug")), steps, goals, Context())
    assert outcome.error == "failed in reset: ValueError: a bug"
    outcome = run_estimator("m", Refuses(InputError("odd"), when="update"), steps, goals, Context())
    assert outcome.error.startswith("failed in update at t=0: InputError: odd")


def test_score_drops_an_estimator_that_runs_over_the_timeout(tmp_path, monkeypatch, capsys):
    from fakeplugins import MISBEHAVING, install_plugin
    from testbed import plugins

    later = rewrite(EXAMPLE, tmp_path / "later.csv", lambda rows: rows.__delitem__(slice(1, 13)))  # from t = 1.2 s
    install_plugin(tmp_path, monkeypatch, "tb_misbehaving", MISBEHAVING)
    plugins.clear_cache()
    try:
        code, out, err = cli(capsys, "score", "--features", str(EXAMPLE), str(later), "-e", "sleeps", "-e", "boir",
                             "--timeout", "0.3", "--json")
        text_code, text, _ = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "sleeps", "--timeout", "0.3")
    finally:
        plugins.clear_cache()
    assert code == text_code == 1
    result = json.loads(out)["estimators"]
    none = {"mean": None, "sd": None}
    assert result["sleeps"] == {"accuracy": none, "log_loss": none, "n": 0, "trials": [
        {"file": str(EXAMPLE), "error": "ran over its 0.3 s time limit in update at t=1"},
        {"file": str(later), "error": "ran over its 0.3 s time limit in update at t=1.2"}]}
    assert result["boir"]["accuracy"]["mean"] > 0
    # the same failure at another time is one line
    assert err == ("testbed: estimator 'sleeps' ran over its 0.3 s time limit in update at t=1 (all 2 logs)\n"
                   "testbed: 1 estimator(s) failed: sleeps\n")
    assert text.splitlines() == ["sleeps", f"  {EXAMPLE}  error: ran over its 0.3 s time limit in update at t=1"]


def test_score_drops_only_the_logs_an_estimator_fails_on(tmp_path, monkeypatch, capsys):
    """As run drops only the trials an estimator fails in: its scores on the other logs stand."""
    from fakeplugins import MISBEHAVING, install_plugin
    from testbed import plugins

    short = rewrite(EXAMPLE, tmp_path / "short.csv", lambda rows: rows.__delitem__(slice(41, None)))  # t < 4 s
    install_plugin(tmp_path, monkeypatch, "tb_misbehaving", MISBEHAVING)
    plugins.clear_cache()
    try:
        code, out, err = cli(capsys, "score", "--features", str(EXAMPLE), str(short), "-e", "fails-late",
                             "-e", "uniform", "--json")
        text_code, text, _ = cli(capsys, "score", "--features", str(EXAMPLE), str(short), "-e", "fails-late")
    finally:
        plugins.clear_cache()
    assert code == text_code == 1
    result = json.loads(out)["estimators"]["fails-late"]
    assert result["n"] == 1 and result["accuracy"]["mean"] == pytest.approx(100 / 3) and result["accuracy"]["sd"] is None
    assert result["trials"][0] == {"file": str(EXAMPLE), "error": "failed in update at t=5: OverflowError: too late"}
    assert result["trials"][1]["file"] == str(short) and "error" not in result["trials"][1]
    assert err == (f"testbed: estimator 'fails-late' failed in update at t=5: OverflowError: too late (log {EXAMPLE})\n"
                   "testbed: 1 estimator(s) failed: fails-late\n")
    assert [line.split(None, 1) for line in text.splitlines()[1:2]] == [
        [str(EXAMPLE), "error: failed in update at t=5: OverflowError: too late"]]
    assert "mean over 1 log: accuracy 33.33 %" in text


def test_mloii_retrain_without_a_world_is_bad_input(capsys, tmp_path):
    code, _, err = cli(capsys, "score", "--features", str(EXAMPLE), "-e", "mloii", "--model",
                       str(tmp_path / "m.npz"), "--retrain")
    assert code == 2
    assert err == "testbed: error: estimator 'mloii': --retrain trains in a world: give it with --world\n"


def test_all_is_every_estimator_as_in_run(toy_bayes_model):
    """`-e all` was an unknown estimator here. Without --world it reaches mloii, which needs one:
    that stopped the whole command (exit 2), though mloii was not asked for by name; now mloii is
    reported and the others are scored (exit 1). Named, it is still bad input. (mloii-bayes's
    parameters pick the session's toy model, so that no test trains the full one.)"""
    toy = ["--param", f"mloii-bayes.trials={TOY_BAYES_TRIALS}", "--param", f"mloii-bayes.n_estimators={TOY_BAYES_TREES}"]
    r = subprocess.run([sys.executable, "-m", "testbed", "score", "--features", str(EXAMPLE), "-e", "all", *toy,
                        "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    results = json.loads(r.stdout)["estimators"]
    assert results["mloii"] == {"error": "estimator 'mloii' needs a world (--world) or a model file (--model)"}
    assert {"boir", "mloii-bayes", "nearest", "uniform"} <= set(results)
    assert all(results[n]["n"] == 1 for n in results if n != "mloii")
    assert r.stderr.splitlines()[-1] == "testbed: 1 estimator(s) failed: mloii"
    named = subprocess.run([sys.executable, "-m", "testbed", "score", "--features", str(EXAMPLE), "-e", "all", "-e",
                            "mloii", *toy], capture_output=True, text=True, timeout=300)
    assert named.returncode == 2 and named.stderr == (
        "testbed: error: estimator 'mloii': needs a world (--world) or a model file (--model)\n")