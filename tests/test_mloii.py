"""MLOII end to end: training on a few trials, the model cache under XDG_CACHE_HOME, the
estimator's updates, seeds disjoint from evaluation, and the train / score commands."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import re
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from estimators import mloii
from estimators.mloii import MLOII, cache_path
from testbed import model_cache, training, training_plan
from testbed.cli import cli
from testbed.errors import InputError
from testbed.estimator import Context
from testbed.features import FeatureStage
from testbed.forest import load_model, save_model
from testbed.maps import maps_for
from testbed.runner import trial_seed
from testbed.training import balance, feature_names, plan_training, training_seed
from testbed.training_plan import uniform_start
from testbed.world import load_world
from testbed_cli import run_testbed

TRIALS = 12
EXAMPLE_LOG = Path(__file__).resolve().parents[1] / "docs" / "examples" / "scenario1-example.csv"


@pytest.fixture(scope="module")
def world():
    return load_world("scenario1")


@pytest.fixture(scope="module")
def trained(cache_home, world):
    """MLOII trained on first use, on TRIALS trials, into the cache."""
    est = MLOII(trials=TRIALS)
    est.prepare(world, quiet=True)
    return est


def test_cache_lives_under_xdg_cache_home(cache_home, trained, world):
    assert model_cache.cache_dir() == cache_home / "testbed" / "models"
    path = cache_path(world, trials=TRIALS, seed=0, n_estimators=50)
    assert trained.model_path_ == path and path.is_file()
    model = load_model(path)
    t = model.metadata["training"]
    assert model.classes == ["a", "b", "c"] and model.metadata["features"] == feature_names(["a", "b", "c"])
    assert model.metadata["world"]["digest"] == world.digest
    assert t["trials"] == TRIALS and t["rows_balanced"] == 3 * min(t["rows_per_goal"])
    assert 0.0 <= t["test_accuracy_random_split"] <= 1.0 and 0.0 <= t["test_accuracy_by_trial"] <= 1.0
    assert model.metadata["sklearn_version"] and model.n_trees == 50


def test_fit_measures_both_test_accuracies():
    """`fit`'s two held-out accuracies are measured, not assumed: steps whose first column is
    their goal score 1 on both splits, steps of noise score near chance (1/3)."""
    rng = np.random.default_rng(0)
    trials = np.repeat(np.arange(30), 40)
    y = trials % 3
    plan = [training.TrainingTrial(i, i, "p1", "abc"[i % 3], (0.0, 0.0, 0.0)) for i in range(30)]
    noise = rng.normal(size=(len(y), 9))
    for X, low, high in ((np.column_stack([y, noise[:, 1:]]), 1.0, 1.0), (noise, 0.2, 0.5)):
        summary = training.fit(training.TrainingData(X, y, trials, 0.0, plan), 3, n_estimators=10).summary
        for key in ("test_accuracy_random_split", "test_accuracy_by_trial"):
            assert low <= summary[key] <= high, (key, summary[key])


def test_training_that_misses_a_goal_says_so_without_naming_an_option():
    """`fit` runs for `train --trials` and for an estimator's `trials` parameter alike: the
    message names neither (it said `--trials:` in `run --param mloii.trials=1`)."""
    plan = [training.TrainingTrial(i, i, "p1", "a", (0.0, 0.0, 0.0)) for i in range(2)]
    data = training.TrainingData(np.zeros((20, 9)), np.zeros(20, dtype=int), np.repeat([0, 1], 10), 0.0, plan)
    with pytest.raises(InputError, match=r"^the 2 training trials reached only 1 of 3 goals; use more trials$"):
        training.fit(data, 3, n_estimators=2)


def test_a_training_that_fails_clears_its_bar_before_the_error_line(cache_home, tmp_path):
    """The fit's bar was left open: the error line ran on after "? fit/s]" on the bar's line."""
    done = run_testbed("train", "--world", "scenario1", "--trials", "1", "--out", str(tmp_path / "m.npz"), timeout=120)
    assert done.returncode == 2
    assert "\ntestbed: error: the 1 training trials reached only 1 of 3 goals; use more trials\n" in done.stderr
    assert "]testbed" not in done.stderr  # (text mode reads tqdm's carriage returns as line ends)


def test_the_model_points_at_the_intended_goal(trained):
    """On evaluation trials it never saw, far above chance (1/3): a model whose classes or labels
    were off by one goal would score near 0."""
    from testbed.runner import protocol_specs, run_trials

    specs = protocol_specs("scenario1", ["p1", "p2", "p3", "p4"], 1, seed=0)
    accuracy = [r.score("mloii").accuracy for r in run_trials(specs, {"mloii": trained})]
    assert min(accuracy) > 0.6


def test_second_prepare_loads_the_cache_and_retrain_trains(trained, world, monkeypatch):
    calls = []

    def counting(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    original = training.train_model
    monkeypatch.setattr(training, "train_model", counting)
    again = MLOII(trials=TRIALS)
    again.prepare(world, quiet=True)
    assert calls == []
    x = np.linspace(0.5, 8.0, 9)
    assert np.array_equal(again.forest_.predict_proba_row(x), trained.forest_.predict_proba_row(x))
    stamp = trained.model_path_.stat().st_mtime_ns
    MLOII(trials=TRIALS).prepare(world, retrain=True, quiet=True)
    assert len(calls) == 1 and trained.model_path_.stat().st_mtime_ns != stamp


def test_corrupt_cache_is_trained_again(trained, world, capsys):
    path = trained.model_path_
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 3])
    est = MLOII(trials=TRIALS)
    est.prepare(world, quiet=True)  # a damaged cache is a problem to report, not progress to hide
    err = capsys.readouterr().err
    assert err.startswith(f"mloii: cached model unusable ({path}: ") and "training it now" in err
    load_model(path)  # whole again


def test_another_goal_order_has_its_own_cached_model(trained, world, capsys):
    """The world digest hashes the sorted document, blind to goal order, which the model's
    classes follow: the order is in the cache key, and a cached model for another order is
    trained again rather than refused."""
    reordered = dataclasses.replace(world, goals={g: world.goals[g] for g in ("c", "b", "a")})
    path = cache_path(reordered, trials=TRIALS, seed=0, n_estimators=50)
    assert path != trained.model_path_
    path.write_bytes(trained.model_path_.read_bytes())  # a model for a, b, c where c, b, a's goes
    est = MLOII(trials=TRIALS)
    est.prepare(reordered)
    assert "cached model unusable" in capsys.readouterr().err and est.classes_ == ["c", "b", "a"]
    assert load_model(path).classes == ["c", "b", "a"] and load_model(trained.model_path_).classes == ["a", "b", "c"]


def _train_into_cache(path: str, log: str) -> None:
    """A process that wants the model at `path`; each training it does is a line in `log`."""
    from sklearn.ensemble import RandomForestClassifier

    from testbed.forest import export_forest

    def train():
        with open(log, "a") as f:
            f.write("trained\n")
        time.sleep(1.0)  # long enough for the other process to come asking meanwhile
        forest = RandomForestClassifier(n_estimators=2, random_state=0).fit([[0.0], [1.0]], [0, 1])
        return export_forest(forest, ["no", "yes"], ["x"])

    model = model_cache.cached_or_trained(Path(path), "unit", train, lambda m: "a forest", retrain=False, quiet=True)
    assert model.classes == ["no", "yes"]



def test_the_trained_line_says_where_the_model_went_and_what_describe_says(tmp_path, capsys):
    """describe(model) takes the model only, as plugins.md's own models use it; the line names
    the file, or 'for this run only' where the cache cannot be written."""
    from sklearn.ensemble import RandomForestClassifier

    from testbed.forest import export_forest

    def train():
        return export_forest(RandomForestClassifier(n_estimators=2, random_state=0).fit([[0.0], [1.0]], [0, 1]),
                             ["no", "yes"], ["x"])

    path = tmp_path / "models" / "m.npz"
    model_cache.cached_or_trained(path, "unit", train, lambda m: f"{m.n_trees} trees", retrain=False, quiet=False)
    assert f"unit: trained model {path}: 2 trees" in capsys.readouterr().err and path.is_file()
    (tmp_path / "file").write_text("")
    blocked = tmp_path / "file" / "m.npz"
    model_cache.cached_or_trained(blocked, "unit", train, lambda m: f"{m.n_trees} trees", retrain=False, quiet=False)
    assert "unit: trained model for this run only: 2 trees" in capsys.readouterr().err


def test_processes_wanting_the_same_model_train_it_once(tmp_path):
    path, log = tmp_path / "models" / "m.npz", tmp_path / "trainings.log"
    fork = multiprocessing.get_context("fork")
    workers = [fork.Process(target=_train_into_cache, args=(str(path), str(log))) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(60)
    assert [w.exitcode for w in workers] == [0, 0]
    assert log.read_text() == "trained\n" and load_model(path).classes == ["no", "yes"]


def test_an_unwritable_cache_trains_for_this_run_only(world, monkeypatch, tmp_path, capsys):
    blocked = tmp_path / "cache"
    (blocked / "testbed").mkdir(parents=True)
    (blocked / "testbed" / "models").write_text("a file where the models folder goes")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    est = MLOII(trials=TRIALS)
    est.prepare(world)
    err = capsys.readouterr().err
    assert "training it now for this run only" in err and "output folder cannot be made: it is a file" in err
    assert "mloii: trained model for this run only: test accuracy" in err  # it named the cache file it never wrote
    assert est.forest_.n_trees == 50  # a model to run with, though it could not be cached
    assert (blocked / "testbed" / "models").is_file()


def test_updates_are_distributions_and_follow_the_goal_order(trained, world):
    stage = FeatureStage(world.goals, maps_for(world))
    context = Context(positions=dict(world.goals), world=world, maps=maps_for(world))
    trained.reset(["a", "b", "c"], context)
    poses = [(28.7, 5.3 + 0.5 * k, 1.55) for k in range(10)]
    probs = np.array([trained.update(stage.step(0.1 * k, p, (0.0, 0.5, 0.0))) for k, p in enumerate(poses)])
    assert probs.shape == (10, 3) and np.all(probs >= 0) and np.allclose(probs.sum(axis=1), 1.0)
    # The same steps with the goals listed in another order: the same probabilities, permuted.
    order = ["c", "a", "b"]
    reordered = dataclasses.replace(world, goals={g: world.goals[g] for g in order})
    stage2 = FeatureStage(reordered.goals, maps_for(reordered))
    trained.reset(order, dataclasses.replace(context, maps=maps_for(reordered)))
    permuted = np.array([trained.update(stage2.step(0.1 * k, p, (0.0, 0.5, 0.0))) for k, p in enumerate(poses)])
    assert np.allclose(permuted, probs[:, [2, 0, 1]], atol=1e-15)
    with pytest.raises(InputError, match="for goals a, b, c"):
        trained.reset(["a", "b", "d"], context)


def test_model_for_other_goals_is_refused(trained):
    other = load_world("scenario4")  # goals a .. e
    with pytest.raises(InputError, match="the model is for goals a, b, c"):
        MLOII().prepare(other, model_path=trained.model_path_)
    with pytest.raises(InputError, match="needs a world"):
        MLOII().prepare(None)


def test_another_estimators_model_is_refused(trained, tmp_path):
    model = load_model(trained.model_path_)
    path = save_model(dataclasses.replace(model, metadata={**model.metadata, "estimator": "mloii-bayes"}),
                      tmp_path / "bayes.npz")
    message = f"{path}: metadata.estimator: expected 'mloii', got 'mloii-bayes'"
    with pytest.raises(InputError) as err:
        MLOII().prepare(None, model_path=path)
    assert str(err.value) == message
    result = CliRunner().invoke(cli, ["score", "--features", str(EXAMPLE_LOG), "--estimator", "mloii", "--model", str(path)])
    assert isinstance(result.exception, InputError) and str(result.exception) == f"estimator 'mloii': {message}"


def test_a_model_for_other_goals_is_refused_in_one_line_with_or_without_a_world(trained, tmp_path):
    """Without --world the goals are known only when the trial starts (reset): still bad input."""
    model = load_model(trained.model_path_)
    xyz = {"classes": ["x", "y", "z"], "features": feature_names(["x", "y", "z"])}
    path = save_model(dataclasses.replace(model, metadata={**model.metadata, **xyz}), tmp_path / "xyz.npz")
    message = f"estimator 'mloii': {path}: metadata.classes: the model is for goals x, y, z, not a, b, c"
    for world in ([], ["--world", "scenario1"]):
        result = run_testbed("score", "--features", str(EXAMPLE_LOG), "-e", "mloii", "-e", "boir",
                             "--model", str(path), *world)
        assert result.returncode == 2 and result.stderr == f"testbed: error: {message}\n", result.stderr


def test_a_model_with_another_feature_layout_is_refused_without_a_world_too(trained, tmp_path):
    model = load_model(trained.model_path_)
    renamed = [f"f{i}" for i in range(model.n_features)]
    path = save_model(dataclasses.replace(model, metadata={**model.metadata, "features": renamed}), tmp_path / "f.npz")
    with pytest.raises(InputError, match=re.escape(f"{path}: metadata.features: the model's feature layout f0, f1")):
        MLOII().prepare(None, model_path=path)


def with_world_record(trained, path: Path, **record) -> Path:
    """The trained model with its metadata.world changed (None: removed)."""
    model = load_model(trained.model_path_)
    world = {**model.metadata["world"], **record}
    world = {k: v for k, v in world.items() if v is not None}
    return save_model(dataclasses.replace(model, metadata={**model.metadata, "world": world}), path)


def test_a_model_is_refused_where_its_goals_were_elsewhere(trained, world, tmp_path):
    """The goal names are not enough: a model trained with goal a 1 m away is refused (naming
    both places), with a world in prepare and without one, from a log's poses, in reset."""
    goals = {g: list(xy) for g, xy in world.goals.items()}
    moved = with_world_record(trained, tmp_path / "moved.npz", name="other",
                              goals={**goals, "a": [goals["a"][0] + 1.0, goals["a"][1]]})
    message = (f"{moved}: metadata.world.goals: goal a is at (25.44, 12.73) in the model's world other, "
               "(24.44, 12.73) in world scenario1")
    with pytest.raises(InputError) as err:
        MLOII().prepare(world, model_path=moved)
    assert str(err.value) == message
    result = run_testbed("run", "--world", "scenario1", "-e", "mloii", "--model", str(moved), "--quiet")
    assert result.returncode == 2 and result.stderr == f"testbed: error: estimator 'mloii': {message}\n"
    result = run_testbed("score", "--features", str(EXAMPLE_LOG), "-e", "mloii", "--model", str(moved))
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1, result.stderr
    assert "goal a is at (25.44, 12.73) in the model's world other, (24.44, 12.73) in this trial" in result.stderr
    # Another world with the same goals in the same places (other obstacles, say) is fine
    # (docs/mloii.md), and so is a goal within GOAL_TOLERANCE of its place.
    near = with_world_record(trained, tmp_path / "near.npz", name="other", digest="0" * 16,
                             goals={**goals, "a": [goals["a"][0] + 0.03, goals["a"][1]]})
    MLOII().prepare(world, model_path=near)


@pytest.mark.parametrize("record, message", [
    ({"goals": None}, "metadata.world.goals: missing, so the model's goal positions cannot be checked against "
                      "world scenario1"),
    ({"goals": [[0, 0]] * 3}, "metadata.world.goals: expected each goal's position, {name: [x, y]}"),
    ({"goals": {"a": [0, 0], "b": [0, 0]}}, "metadata.world.goals: no position for goal c"),
    ({"goals": {"a": [0, 0], "b": [0, 0], "c": [0]}}, "metadata.world.goals.c: expected [x, y]"),
    ({"goals": {"a": [0, 0], "b": [0, 0], "c": [0, 10**400]}},
     "metadata.world.goals.c: expected a finite number, got 1000"),
    ({"goals": {"a": [0, 0], "b": [0, 0], "c": [0, True]}}, "metadata.world.goals.c: expected a finite number, got true"),
])
def test_a_model_without_usable_goal_positions_is_refused(trained, world, tmp_path, record, message):
    path = with_world_record(trained, tmp_path / "m.npz", **record)
    with pytest.raises(InputError, match=re.escape(f"{path}: {message}")):
        MLOII().prepare(world, model_path=path)


def test_training_seeds_never_meet_evaluation_seeds():
    train = {training_seed(s, k) for s in range(5) for k in range(300)}
    evaluation = {trial_seed(s, op, k) for s in range(5) for op in ("p1", "p2", "p3", "p4") for k in range(20)}
    assert min(train) >= 2**31 > max(evaluation) and len(train) == 1500
    assert not train & evaluation


def test_balance_downsamples_to_the_smallest_class():
    y = np.array([0] * 50 + [1] * 20 + [2] * 35)
    kept = balance(y, np.random.default_rng(0))
    assert np.bincount(y[kept]).tolist() == [20, 20, 20] and len(set(kept)) == 60


def test_fixed_start_worlds_draw_starts_over_free_reachable_space(world):
    maps = maps_for(world)
    plan = plan_training(world, maps, 12, ["p1", "p2"], seed=3)
    starts = np.array([t.start for t in plan])
    assert [t.operator for t in plan[:4]] == ["p1", "p2", "p1", "p2"]
    assert sorted(t.goal for t in plan) == sorted(["a", "b", "c"] * 4)
    assert all(maps.grid.is_free(x, y) for x, y, _ in starts)
    assert np.ptp(starts[:, 0]) > 5.0 and np.ptp(starts[:, 1]) > 5.0 and np.ptp(starts[:, 2]) > 3.0
    for t in plan:
        g = ["a", "b", "c"].index(t.goal)
        assert maps.path_lengths(t.start[0], t.start[1])[g] >= training_plan.MIN_START_PATH
    again = plan_training(world, maps, 12, ["p1", "p2"], seed=3)
    assert again == plan
    rng = np.random.default_rng(0)
    assert uniform_start(world, maps, 0, rng) != uniform_start(world, maps, 0, rng)


def test_train_and_score_commands(cache_home, tmp_path):
    runner = CliRunner()
    out = tmp_path / "s1.npz"
    result = runner.invoke(cli, ["train", "--world", "scenario1", "--trials", str(TRIALS), "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    assert f"model {out}" in result.output and "random 70/30 split" in result.output and "split by trial" in result.output
    assert "note:" not in result.stderr  # a model named with --out is used with --model anyway
    result = runner.invoke(cli, ["score", "--features", str(EXAMPLE_LOG), "--world", "scenario1",
                                 "--estimator", "mloii", "--model", str(out), "--json"])
    assert result.exit_code == 0, result.output
    scores = json.loads(result.output)["estimators"]["mloii"]
    assert scores["accuracy"]["mean"] > 70.0 and scores["log_loss"]["mean"] >= 0.0


def test_train_into_the_cache_with_other_operators_says_how_to_use_the_model(cache_home):
    """The cache key holds the operators, which no estimator parameter sets: `run` trained a
    model of its own, and nothing said so."""
    result = CliRunner().invoke(cli, ["train", "--world", "scenario1", "--trials", "3", "--operators", "p1,p2,p3",
                                      "--quiet"])
    assert result.exit_code == 0, result.output
    assert result.stderr == ("note: run and score use this model only when given it with --model: the estimators "
                             "train with p1,p2,p3,p4\n")


def test_train_bad_options():
    runner = CliRunner()
    result = runner.invoke(cli, ["train", "--world", "scenario1", "--trials", "0"])
    assert isinstance(result.exception, InputError) and "--trials" in str(result.exception)
    result = runner.invoke(cli, ["train", "--world", "scenario1", "--operators", "p9"])
    assert isinstance(result.exception, InputError) and "p9" in str(result.exception)
    # The forest's random_state takes up to 2**32 - 1: a larger seed failed after the trials were driven.
    result = runner.invoke(cli, ["train", "--world", "scenario1", "--seed", str(2**32)])
    assert result.exit_code == 2 and "--seed" in result.output and "4294967295" in result.output
    with pytest.raises(InputError, match=r"^--seed: expected 0 to 4294967295, got 4294967296$"):
        training_plan.check_plan(1, ["p1"], 2**32)


def test_an_unwritable_model_file_is_refused_before_training(tmp_path):
    in_the_way = tmp_path / "a-file"
    in_the_way.write_text("")
    model = str(in_the_way / "m.npz")
    for args in (["train", "--world", "scenario1", "--out", model],
                 ["score", "--features", str(EXAMPLE_LOG), "--world", "scenario1", "-e", "mloii", "--retrain",
                  "--model", model]):
        result = CliRunner().invoke(cli, args)
        assert isinstance(result.exception, InputError), result.output
        assert str(result.exception) == f"{in_the_way}: output folder cannot be made: it is a file"
        assert "trained" not in result.output


def test_fit_in_memory_matches_scikit_learn(world):
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(0, 12, (600, 3)), rng.uniform(-3, 3, (600, 3)), rng.uniform(-1, 1, (600, 3))])
    X = X[:, [0, 3, 6, 1, 4, 7, 2, 5, 8]]  # per goal: distance, bearing, approach speed
    y = np.argmin(X[:, 0::3] - X[:, 2::3], axis=1)
    est = MLOII(seed=4).fit(X, y, ["a", "b", "c"])
    reference = RandomForestClassifier(n_estimators=50, random_state=4).fit(X, y)
    stage = FeatureStage(world.goals)
    est.reset(["a", "b", "c"], Context(positions=dict(world.goals)))
    step = stage.step(0.0, (27.0, 8.0, 0.3), (0.2, 0.4, 0.0))
    row = np.column_stack([step.distance, step.bearing, step.approach_speed]).ravel()
    assert np.abs(est.update(step) - reference.predict_proba(row[None])[0]).max() <= 1e-12


def test_registered_through_the_entry_point():
    from testbed.plugins import make_estimator

    assert isinstance(make_estimator("mloii"), mloii.MLOII)


def test_a_start_jitter_that_never_leaves_a_goal_is_refused():
    """The start used to come back after 100 draws however close to the goal it was."""
    from testbed.world import parse_world

    world = parse_world({"name": "cramped", "arena": {"min": [0, 0], "max": [10, 8]},
                         "goals": {"a": [2.0, 2.0], "b": [8.0, 6.0]},
                         "start": {"pose": [2.5, 2.5, 0.0], "jitter": [0.3, 0.3, 0.0]}}, "cramped.yaml")
    with pytest.raises(InputError, match=r"^cramped\.yaml: start\.jitter: no start in it is 2\.5 m or more from goal a"):
        plan_training(world, maps_for(world), 2, ["p1"], 0)


def test_a_world_with_no_start_far_enough_from_a_goal_is_named_by_its_file():
    """A fixed-start world draws training starts over its free space; the error named the
    world's `name:` (`world tiny:`), not the file the user gave."""
    from testbed.world import parse_world

    world = parse_world({"name": "tiny", "arena": {"min": [0, 0], "max": [2, 2]},
                         "goals": {"a": [0.5, 0.5], "b": [1.5, 1.5]}, "start": {"pose": [1.0, 1.0, 0.0]}}, "my-room.yaml")
    with pytest.raises(InputError, match=r"^my-room\.yaml: no free start 2\.5 m or more from goal [ab]$"):
        plan_training(world, maps_for(world), 2, ["p1"], 0)
