"""mloii-bayes end to end: training in the training worlds only (a few trials), the update
checked against the filter formula, one model for 3, 4 and 5 goals, and bad model files."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from conftest import TOY_BAYES_TREES, TOY_BAYES_TRIALS
from estimators.mloii_bayes import MLOIIBayes, cache_path, check_goal_model
from testbed import goal_training
from testbed.driving import simulate_trial
from testbed.errors import InputError
from testbed.estimator import Context
from testbed.forest import ForestModel, load_model, save_model
from testbed.goal_features import FEATURES
from testbed.intent_filter import update as filter_update
from testbed.maps import maps_for
from testbed.observe import observe
from testbed.plugins import estimator_infos
from testbed.runner import trial_seed
from testbed.world import load_world
from testbed_cli import run_testbed

TRIALS, TREES = TOY_BAYES_TRIALS, TOY_BAYES_TREES


@pytest.fixture(scope="module")
def trained(cache_home, toy_bayes_model):
    """The session's toy model, found in this module's own cache."""
    path = cache_path(trials=TRIALS, seed=0, n_estimators=TREES)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(toy_bayes_model, path)
    est = MLOIIBayes(trials=TRIALS, n_estimators=TREES)
    est.prepare(load_world("scenario1"), quiet=True)
    return est


def steps_of(world_name: str, seed: int = 3):
    world = load_world(world_name)
    maps = maps_for(world)
    trial = simulate_trial(world, "p2", seed, lidar=False, max_time=12.0)
    obs = observe(trial, maps, 10.0)
    return obs, Context(positions=dict(trial.goals), world=world, maps=maps)


def test_registered_through_the_entry_point():
    info = estimator_infos()["mloii-bayes"]
    assert info.status == "ok"


def test_trained_in_the_training_worlds_only_and_cached(trained, cache_home, monkeypatch):
    path = cache_path(trials=TRIALS, seed=0, n_estimators=TREES)
    assert trained.model_path_ == path and path.is_file()
    assert str(path).startswith(str(cache_home))
    meta = load_model(path).metadata
    assert sorted(meta["training"]["worlds"]) == ["training1", "training2", "training3"]
    assert meta["training"]["trials"] == 3 * TRIALS
    assert 0.0 <= meta["filter"]["switch_prob"] <= goal_training.MAX_SWITCH_PROB
    # The same model whatever world it is prepared for: no training in the evaluation world.
    monkeypatch.setattr(goal_training, "train_goal_model", lambda **kw: pytest.fail("trained again"))
    other = MLOIIBayes(trials=TRIALS, n_estimators=TREES)
    other.prepare(load_world("scenario4"), quiet=True)
    assert other.model_path_ == path


def test_training_seeds_never_meet_evaluation_seeds():
    plan = goal_training.plan_goal_training(TRIALS, ["p1", "p2"], seed=0)
    assert {t.world for t in plan} == set(goal_training.TRAINING_WORLDS)
    assert all(2**31 <= t.seed < 2**32 for t in plan)
    assert all(trial_seed(s, "p1", k) < 2**31 for s in range(3) for k in range(20))
    assert len({t.seed for t in plan}) == len(plan)
    assert {len(t.sequence) for t in goal_training.plan_goal_training(12, ["p1"], seed=1)} >= {1, 2}


@pytest.mark.parametrize("trials, operators", [(3, ["p1", "p2", "p3", "p4"]), (2, ["p1", "p2", "p3"]),
                                               (5, ["p1", "p2"]), (3, ["p2", "p2", "p4"])])
def test_the_filter_is_fitted_on_scores_for_drivers_the_half_forest_never_saw(trials, operators):
    """The out-of-fold halves split the operators whatever the trial count (index parity put
    p1-p3 in both halves with 3 trials per world)."""
    plan = goal_training.plan_goal_training(trials, operators, seed=0)
    halves = [{plan[i].operator for i in half} for half in goal_training.out_of_fold_halves(plan)]
    assert halves[0] and halves[1] and not halves[0] & halves[1]
    assert halves[0] | halves[1] == {t.operator for t in plan}


def test_one_operator_splits_alternately_and_only_a_single_trial_is_refused():
    """One operator, as with one trial per world (all the first operator's), alternates in plan
    order; only a single trial cannot be split."""
    alone = goal_training.plan_goal_training(2, ["p1"], seed=0)
    assert [[alone[i].index for i in half] for half in goal_training.out_of_fold_halves(alone)] == [[0, 0, 0], [1, 1, 1]]
    single = goal_training.plan_goal_training(1, ["p1", "p2", "p3", "p4"], seed=0)
    assert {t.operator for t in single} == {"p1"} and goal_training.out_of_fold_halves(single) == [[0, 2], [1]]
    with pytest.raises(InputError, match="^the filter is fitted on half .* one trial cannot be split; use more trials"):
        goal_training.train_goal_model(trials=1, operators=["p1"], worlds=["training1"], n_estimators=2)


def test_update_is_the_filter_formula(trained):
    obs, context = steps_of("scenario1")
    trained.reset(list(context.positions), context)
    f = trained.filter_
    belief = np.full(3, 1.0 / 3)
    probe = MLOIIBayes(trials=TRIALS, n_estimators=TREES)
    probe._use(load_model(trained.model_path_), trained.model_path_)
    probe.reset(list(context.positions), context)
    for step in obs.steps[:40]:
        s = np.clip(probe.scores(step), f["score_clip"], 1 - f["score_clip"])
        log_l = f["alpha"] * np.log(s / (1 - s)) - f["path_weight"] * step.path_length - f["angle_weight"] * step.angle
        belief = filter_update(belief, log_l, f["switch_prob"])
        assert trained.update(step) == pytest.approx(belief, abs=1e-12)


def test_the_model_points_at_the_intended_goal(trained):
    """On evaluation trials, far above chance (1/3), even this small model: one reading the
    forest's other class column would score near 0."""
    from testbed.runner import protocol_specs, run_trials

    specs = protocol_specs("scenario1", ["p1", "p2", "p3", "p4"], 1, seed=0)
    accuracy = [r.score("mloii-bayes").accuracy for r in run_trials(specs, {"mloii-bayes": trained})]
    assert min(accuracy) > 0.7


def test_score_runs_it_on_a_feature_log_of_any_world(trained, tmp_path):
    """A feature log without --world: the one model needs none (docs/feature-logs.md); its
    times may be seconds since 1970."""
    import csv
    from pathlib import Path

    log = Path(__file__).resolve().parent.parent / "docs/examples/scenario1-example.csv"
    rows = list(csv.reader(log.open(newline="")))
    for row in rows[1:]:
        row[0] = repr(1.7e9 + float(row[0]))
    with (tmp_path / "epoch.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    accuracy = []
    for path in (log, tmp_path / "epoch.csv"):
        r = run_testbed("score", "--features", str(path), "-e", "mloii-bayes", "--model", str(trained.model_path_),
                        "--json")
        assert r.returncode == 0, r.stderr
        accuracy.append(json.loads(r.stdout)["estimators"]["mloii-bayes"]["accuracy"]["mean"])
    assert accuracy[0] > 70.0 and accuracy[1] == pytest.approx(accuracy[0], abs=2.0)


def test_the_filter_fit_scores_a_trial_as_the_estimator_does(trained):
    """The fit's vectorised filter (filtered_log_loss, over the training rows) and the online
    update (over the steps) are two codings of one filter: on one trial, the same log-loss."""
    obs, context = steps_of("scenario1")
    assert (obs.labels >= 0).all()
    trained.reset(list(context.positions), context)
    rows = [trained.features_.rows(step) for step in obs.steps]
    scores = np.stack([trained.forest_.predict_proba(r)[:, trained._goal_column] for r in rows])
    groups = goal_training.filter_groups([(np.stack(rows), obs.labels, obs.t[-1])], [scores])
    fitted = goal_training.filtered_log_loss(trained.filter_, groups)
    trained.reset(list(context.positions), context)
    beliefs = np.array([trained.update(step) for step in obs.steps])
    online = np.mean(-np.log10(np.clip(beliefs[np.arange(len(obs.labels)), obs.labels], 1e-15, 1.0)))
    assert fitted == pytest.approx(online, rel=1e-9)


@pytest.mark.parametrize("world_name, n", [("scenario1", 3), ("unseen4", 4), ("scenario4", 5)])
def test_one_model_serves_any_goal_count(trained, world_name, n):
    obs, context = steps_of(world_name)
    trained.reset(list(context.positions), context)
    out = np.array([trained.update(step) for step in obs.steps])
    assert out.shape == (len(obs.steps), n)
    assert np.isfinite(out).all() and np.allclose(out.sum(axis=1), 1.0)


def test_filter_fit_improves_on_its_starting_point():
    rng = np.random.default_rng(0)
    trials, scores = [], []
    for _ in range(6):
        labels = np.repeat(rng.integers(3), 30)
        rows = np.zeros((30, 3, len(FEATURES)), dtype=np.float32)
        s = np.clip(rng.normal(0.3, 0.1, (30, 3)), 0.01, 0.99)
        s[np.arange(30), labels] += 0.3
        trials.append((rows, labels, 3.0))
        scores.append(s)
    groups = goal_training.filter_groups(trials, scores)
    start = goal_training.filtered_log_loss(goal_training.FILTER_START, groups)
    params, loss = goal_training.fit_filter(groups)
    assert loss < start and loss == pytest.approx(goal_training.filtered_log_loss(params, groups))


def tampered(trained, tmp_path, **changes) -> str:
    model = load_model(trained.model_path_)
    meta = json.loads(json.dumps(model.metadata))
    for key, value in changes.items():
        target = meta
        *parents, last = key.split(".")
        for p in parents:
            target = target[p]
        target[last] = value
    path = tmp_path / "model.npz"
    save_model(ForestModel(model.tree_offsets, model.children_left, model.children_right, model.feature,
                           model.threshold, model.value, meta), path)
    return str(path)


@pytest.mark.parametrize("change, message", [
    ({"estimator": "mloii"}, "metadata.estimator: expected 'mloii-bayes'"),
    ({"filter.switch_prob": 0.9}, "metadata.filter.switch_prob: expected a number in (0, 0.5], got 0.9"),
    ({"filter.switch_prob": 0}, "metadata.filter.switch_prob: expected a number in (0, 0.5], got 0"),
    ({"filter.path_weight": 0}, "metadata.filter.path_weight: expected a number > 0, got 0"),
    ({"filter.score_clip": 0}, "metadata.filter.score_clip: expected a number in [1e-15, 0.5), got 0"),
    ({"filter.score_clip": 1e-20}, "metadata.filter.score_clip: expected a number in [1e-15, 0.5), got 1e-20"),
    ({"filter.alpha": "x"}, "metadata.filter.alpha: expected a finite number"),
    ({"filter.alpha": True}, "metadata.filter.alpha: expected a finite number >= 0, got true"),
    ({"filter.path_weight": 10**400}, "metadata.filter.path_weight: expected a finite number >= 0, got 1000"),
])
def test_bad_model_files_are_refused_in_one_line(trained, tmp_path, change, message):
    path = tampered(trained, tmp_path, **change)
    with pytest.raises(InputError, match=re.escape(message)):
        check_goal_model(load_model(path), path)
    result = run_testbed("run", "--world", "scenario1", "--estimator", "mloii-bayes", "--model", path,
                         "--trials-per-operator", "1", "--operators", "p1", "--quiet")
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_run_command_scores_with_a_given_model(trained, tmp_path):
    result = run_testbed("run", "--world", "unseen4", "--estimator", "mloii-bayes", "--estimator", "boir",
                         "--model", str(trained.model_path_), "--trials-per-operator", "1", "--operators", "p1",
                         "--quiet", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)["estimators"]
    assert set(summary) == {"mloii-bayes", "boir"}
    assert summary["mloii-bayes"]["accuracy"]["mean"] > 25.0  # above chance with four goals, even this small model


def test_train_command_writes_a_model_run_can_use(cache_home, tmp_path):
    out = tmp_path / "bayes.npz"
    result = run_testbed("train", "--estimator", "mloii-bayes", "--trials", "2", "--operators", "p1,p3",
                         "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "trained mloii-bayes" in result.stdout and "training1, training2, training3" in result.stdout
    model = load_model(out)
    check_goal_model(model, str(out))
    assert model.metadata["training"]["trials"] == 6 and model.metadata["training"]["operators"] == ["p1", "p3"]


@pytest.mark.parametrize("args, message", [
    (("--estimator", "mloii-bayes", "--world", "scenario1"), "--world: mloii-bayes trains in the training worlds only"),
    (("--estimator", "mloii"), "--world: mloii trains in the world it is for"),
    (("--estimator", "mloii-bayes", "--trials", "0"), "--trials: expected 1 to 100,000, got 0"),
    (("-e", "mloii-bayes", "--trials", "0"), "--trials: expected 1 to 100,000, got 0"),  # -e, as in run
])
def test_train_command_refuses_bad_options_in_one_line(args, message):
    result = run_testbed("train", *args)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
