"""Estimator parameters: `--param ESTIMATOR.NAME=VALUE` and each estimator's `check_params`."""

import json
import math
import os
from pathlib import Path

import pytest

from fakeplugins import fake_distribution, install_plugin
from testbed import plugins
from testbed.errors import InputError
from testbed.estimator_params import parse_params
from testbed.runner import Unavailable, prepare_estimators
from testbed_cli import run_testbed

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_LOG = ROOT / "docs/examples/scenario1-example.csv"
SHORT_RUN = ("--world", "scenario1", "--operators", "p1", "--trials-per-operator", "1", "--quiet")

TYPED = """
    import numpy as np
    from testbed.estimator import Estimator
    from testbed.hookspecs import hookimpl

    class Typed(Estimator):
        '''One parameter of each kind.'''
        def __init__(self, flag=True, count=3, weight=0.5, label="x", extra=None):
            self.flag, self.count, self.weight, self.label, self.extra = flag, count, weight, label, extra
        def reset(self, goals, context):
            self.n_ = len(goals)
        def update(self, step):
            return np.full(self.n_, 1.0 / self.n_)

    class Checked(Typed):
        '''Refuses a negative weight; a count of 13 breaks its check.'''
        def check_params(self):
            from testbed.estimator import check_number
            if self.count == 13:
                raise RuntimeError("unlucky")
            check_number("weight", self.weight, 0.0)

    class Named(Typed):
        '''A parameter called `name`, as make_estimator's own first argument is.'''
        def __init__(self, name="x"):
            self.name = name

    def made(gain=1.0):
        '''A factory function, not a class.'''
        est = Typed()
        est.gain = gain
        return est

    def made_kw(**kwargs):
        '''A factory that passes everything on.'''
        return Typed(**kwargs)

    class Gained(Typed):
        '''A gain with no default.'''
        def __init__(self, gain):
            self.gain = gain

    def make_gained(**kwargs):
        '''A factory that cannot be built without its gain.'''
        return Gained(**kwargs)

    @hookimpl
    def register_estimators(register):
        register("typed", Typed)
        register("gained", make_gained)
        register("checked", Checked)
        register("made", made)
        register("made-kw", made_kw)
        register("named", Named)
"""


@pytest.fixture
def typed_plugin(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_typed", TYPED)
    plugins.clear_cache()
    yield
    plugins.clear_cache()


def test_values_take_the_type_of_the_parameters_default(typed_plugin):
    params = parse_params(["typed.flag=false", "typed.count=7", "typed.weight=2", "typed.label=0.5",
                           "typed.extra=[1, 2]", "boir.airm=yes"], ["typed", "boir"])
    assert params == {"typed": {"flag": False, "count": 7, "weight": 2.0, "label": "0.5", "extra": [1, 2]},
                      "boir": {"airm": True}}
    assert type(params["typed"]["weight"]) is float
    assert parse_params(["typed.extra=some text"], ["typed"]) == {"typed": {"extra": "some text"}}
    assert plugins.make_estimator("typed", **params["typed"]).get_params() == params["typed"]


def test_a_parameter_may_be_called_name(typed_plugin):
    """make_estimator(name, name=...) was a TypeError: a traceback from every command."""
    assert parse_params(["named.name=5"], ["named"]) == {"named": {"name": "5"}}
    assert plugins.make_estimator("named", name="y").get_params() == {"name": "y"}


def test_a_factory_functions_parameters_are_its_own(typed_plugin):
    assert parse_params(["made.gain=2"], ["made"]) == {"made": {"gain": 2.0}}
    with pytest.raises(InputError, match=r"made has no parameter 'count' \(parameters: gain\)"):
        parse_params(["made.count=2"], ["made"])
    # one that takes **kwargs also takes the parameters of what it builds
    assert parse_params(["made-kw.count=4"], ["made-kw"]) == {"made-kw": {"count": 4}}
    listed = plugins.estimator_infos()
    assert listed["made"].parameters == {"gain": 1.0}
    assert listed["made-kw"].parameters == {"flag": True, "count": 3, "weight": 0.5, "label": "x", "extra": None}


@pytest.mark.parametrize("value, names, message", [
    ("boir", ["boir"], "--param 'boir': expected ESTIMATOR.NAME=VALUE, e.g. boir.switch_prob=0.1"),
    ("switch_prob=0.1", ["boir"], "--param 'switch_prob=0.1': expected ESTIMATOR.NAME=VALUE"),
    (".x=1", ["boir"], "--param '.x=1': expected ESTIMATOR.NAME=VALUE"),
    ("boir.=1", ["boir"], "--param 'boir.=1': expected ESTIMATOR.NAME=VALUE"),
    ("mloii.trials=3", ["boir"], "--param mloii.trials: estimator 'mloii' is not run here (add --estimator mloii; "
                                 "running: boir)"),
    ("boir.speed=1", ["boir"], "--param boir.speed: boir has no parameter 'speed' (parameters: switch_prob, "),
    ("uniform.x=1", ["uniform"], "--param uniform.x: uniform has no parameter 'x' (parameters: none)"),
    ("boir.switch_prob=abc", ["boir"], "--param boir.switch_prob: expected a finite number, got 'abc'"),
    ("boir.switch_prob=inf", ["boir"], "--param boir.switch_prob: expected a finite number, got 'inf'"),
    ("boir.airm_steps=2.5", ["boir"], "--param boir.airm_steps: expected an integer, got '2.5'"),
    ("boir.switch_prob=1_0", ["boir"], "--param boir.switch_prob: expected a finite number, got '1_0'"),
    ("boir.switch_prob=\uff10.\uff11", ["boir"], "--param boir.switch_prob: expected a finite number, got '\uff10.\uff11'"),
    ("boir.airm_steps=1_0", ["boir"], "--param boir.airm_steps: expected an integer, got '1_0'"),
    ("boir.airm_steps=\u0661", ["boir"], "--param boir.airm_steps: expected an integer, got '\u0661'"),
    ("boir.airm=maybe", ["boir"], "--param boir.airm: expected true or false, got 'maybe'"),
])
def test_bad_values_name_the_option_and_the_problem(value, names, message):
    with pytest.raises(InputError) as raised:
        parse_params([value], names)
    assert str(raised.value).startswith(message)


def test_a_parameter_given_twice_is_refused():
    with pytest.raises(InputError, match=r"^--param boir.w_path: given twice$"):
        parse_params(["boir.w_path=0.1", "boir.w_path=0.2"], ["boir"])


def test_a_broken_plugins_parameters_are_kept_as_given_for_the_run_to_drop_it(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_gone", "raise RuntimeError('broken on purpose')\n")
    plugins.clear_cache()
    try:
        assert parse_params(["tb_gone.x=1", "tb_gone.y=a b"], ["tb_gone"]) == {"tb_gone": {"x": 1, "y": "a b"}}
        with pytest.raises(InputError, match=r"^--param tb_gone.x: given twice$"):
            parse_params(["tb_gone.x=1", "tb_gone.x=2"], ["tb_gone"])
        built = prepare_estimators(["tb_gone"], None, params={"tb_gone": {"x": 1}})
    finally:
        plugins.clear_cache()
    assert isinstance(built["tb_gone"], Unavailable) and "is unavailable (tb-gone: " in built["tb_gone"].problem


@pytest.mark.parametrize("name, params, message", [
    ("boir", {"switch_prob": 1.5}, "parameter switch_prob: expected a number in [0, 1], got 1.5"),
    ("boir", {"w_angle": 0.0}, "parameter w_angle: expected a number > 0, got 0.0"),
    ("boir", {"max_path": -1.0}, "parameter max_path: expected a number > 0, got -1.0"),
    ("boir", {"airm": 1}, "parameter airm: expected true or false, got 1"),
    ("boir", {"airm_steps": 0}, "parameter airm_steps: expected an integer >= 1, got 0"),
    ("boir", {"airm_belief": float("nan")}, "parameter airm_belief: expected a number in [0, 1], got nan"),
    ("nearest", {"c": -1.0}, "parameter c: expected a number >= 0, got -1.0"),
    ("min-angle", {"tau": 0.0}, "parameter tau: expected a number > 0, got 0.0"),
    ("dragan", {"beta": "1"}, "parameter beta: expected a number >= 0, got '1'"),
    ("mloii", {"trials": 0}, "parameter trials: expected an integer in [1, 100000], got 0"),
    ("mloii", {"trials": 10**8}, "parameter trials: expected an integer in [1, 100000], got 100000000"),
    ("mloii", {"n_estimators": 2.0}, "parameter n_estimators: expected an integer in [1, 10000], got 2.0"),
    ("mloii-bayes", {"n_estimators": 10**8}, "parameter n_estimators: expected an integer in [1, 10000], got 100000000"),
    ("mloii-bayes", {"seed": -1}, "parameter seed: expected an integer in [0, 4294967295], got -1"),
    ("mloii", {"seed": 2**32}, "parameter seed: expected an integer in [0, 4294967295], got 4294967296"),
    ("boir", {"airm_steps": 10**400}, "parameter airm_steps: expected an integer >= 1, got an integer too large for a float"),
    ("nearest", {"c": 10**400}, "parameter c: expected a number >= 0, got an integer too large for a float"),
])
def test_builtin_estimators_refuse_values_out_of_range(name, params, message):
    with pytest.raises(InputError) as raised:
        plugins.make_estimator(name, **params)
    assert str(raised.value) == f"estimator {name!r}: {message}"


@pytest.mark.parametrize("name", ["boir", "dragan", "min-angle", "mloii", "mloii-bayes", "nearest", "uniform"])
def test_builtin_defaults_pass_their_own_checks(name):
    plugins.make_estimator(name).check_params()


def test_a_value_out_of_range_is_refused_before_any_estimator_prepares(monkeypatch):
    from estimators.mloii_bayes import MLOIIBayes

    prepared = []
    monkeypatch.setattr(MLOIIBayes, "prepare", lambda self, world, **kw: prepared.append(world))
    with pytest.raises(InputError, match="estimator 'boir': parameter switch_prob"):
        prepare_estimators(["mloii-bayes", "boir"], None, params={"boir": {"switch_prob": 2.0}})
    assert prepared == []  # no training started for a run that could not go on


def test_values_the_estimator_refuses_stop_the_command_before_any_work(typed_plugin, tmp_path):
    with pytest.raises(InputError, match=r"^estimator 'checked': parameter weight: expected a number >= 0, got -1.0$"):
        parse_params(["checked.weight=-1"], ["checked"])
    out = tmp_path / "results"
    done = run_testbed("run", *SHORT_RUN, "-e", "boir", "--param", "boir.airm_radius=-2", "--out", str(out), cwd=ROOT)
    assert done.returncode == 2 and not out.exists()  # refused before the output folder is made
    assert done.stderr == "testbed: error: estimator 'boir': parameter airm_radius: expected a number >= 0, got -2.0\n"


def test_values_for_a_factory_without_readable_defaults_are_typed_as_json(typed_plugin):
    """Its defaults cannot be read (it cannot be built without a value), so a number given
    reached it as the text "2.5"."""
    params = parse_params(["gained.gain=2.5"], ["gained"])
    assert params == {"gained": {"gain": 2.5}}
    built = prepare_estimators(["gained"], None, params=params)
    assert built["gained"].gain == 2.5


def test_a_plugin_whose_check_raises_is_that_estimators_failure(typed_plugin):
    """Not bad input, even for values given: the plugin's bug drops it, and the others run."""
    params = parse_params(["checked.count=13", "checked.flag=no"], ["checked", "uniform"])
    assert params == {"checked": {"count": 13, "flag": False}}
    built = prepare_estimators(["checked", "uniform"], None, params=params)
    assert built["checked"] == Unavailable("cannot check its parameters (check_params): RuntimeError: unlucky")
    assert not isinstance(built["uniform"], Unavailable)


def test_score_drops_an_estimator_whose_plugin_fails_on_the_values_given(tmp_path):
    site = fake_distribution(tmp_path / "site", "tb-typed", {"tb_typed": TYPED})
    env = dict(os.environ, PYTHONPATH=str(site))
    done = run_testbed("score", "--features", str(EXAMPLE_LOG), "-e", "checked", "-e", "nearest",
                       "--param", "checked.count=13", "--json", cwd=ROOT, env=env)
    assert done.returncode == 1
    assert done.stderr == ("testbed: estimator 'checked' cannot check its parameters (check_params): "
                           "RuntimeError: unlucky\ntestbed: 1 estimator(s) failed: checked\n")
    assert json.loads(done.stdout)["estimators"]["nearest"]["accuracy"]["mean"] > 0


def test_a_plugin_whose_defaults_fail_its_check_is_listed_with_the_error(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_strict", TYPED.replace('"checked", Checked', '"strict", Strict')
                   + "\n    class Strict(Checked):\n        def __init__(self, weight=-1.0):\n"
                     "            self.weight = weight\n            self.count = 0\n")
    plugins.clear_cache()
    try:
        info = plugins.estimator_infos()["strict"]
    finally:
        plugins.clear_cache()
    assert info.status == "error: refuses its own defaults: parameter weight: expected a number >= 0, got -1.0"
    assert info.parameters == {"weight": -1.0}


def test_run_uses_the_parameter_and_records_every_parameter_in_its_json():
    default = run_testbed("run", *SHORT_RUN, "-e", "nearest", "--json", cwd=ROOT)
    flat = run_testbed("run", *SHORT_RUN, "-e", "nearest", "--param", "nearest.c=0", "--json", cwd=ROOT)
    assert default.returncode == 0 and flat.returncode == 0, flat.stderr
    flat_json, default_json = json.loads(flat.stdout), json.loads(default.stdout)
    assert flat_json["parameters"] == {"nearest": {"switch_prob": 0.2, "c": 0.0}}
    assert default_json["parameters"] == {"nearest": {"switch_prob": 0.2, "c": 5.5}}
    # with c = 0 the likelihood is flat: the belief stays uniform, log-loss log10(3)
    assert flat_json["estimators"]["nearest"]["log_loss"]["mean"] == pytest.approx(math.log10(3), abs=1e-9)
    assert default_json["estimators"]["nearest"]["log_loss"]["mean"] != pytest.approx(math.log10(3), abs=1e-3)


def test_run_tables_say_which_parameters_were_set():
    done = run_testbed("run", *SHORT_RUN, "-e", "boir", "-e", "nearest", "--param", "nearest.c=3",
                       "--param", "boir.airm=no", "--param", "boir.w_path=0.5", cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == ("Parameters set: nearest c=3.0; boir airm=false, w_path=0.5; "
                                            "the rest at their defaults.")
    plain = run_testbed("run", *SHORT_RUN, "-e", "boir", cwd=ROOT)
    assert "Parameters" not in plain.stdout


def test_compare_records_the_parameters_and_bad_ones_stop_it_before_any_world_runs(tmp_path):
    done = run_testbed("compare", *SHORT_RUN, "-e", "nearest", "-e", "uniform", "--param", "nearest.c=0",
                       "--out", str(tmp_path / "out"), cwd=ROOT)
    assert done.returncode == 0, done.stderr
    written = json.loads((tmp_path / "out/compare.json").read_text())
    assert written["parameters"] == {"nearest": {"switch_prob": 0.2, "c": 0.0}, "uniform": {}}
    table = (tmp_path / "out/compare.md").read_text()
    assert table.endswith("too few trials for a 95 % interval.\n\n"
                          "Parameters set: nearest c=0.0; the rest at their defaults.\n")
    bad = run_testbed("compare", *SHORT_RUN, "-e", "boir", "--param", "boir.switch_prob=-0.1", cwd=ROOT)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr == "testbed: error: estimator 'boir': parameter switch_prob: expected a number in [0, 1], got -0.1\n"


def test_score_uses_the_parameter():
    done = run_testbed("score", "--features", str(EXAMPLE_LOG), "-e", "nearest", "--param", "nearest.c=0",
                       "--json", cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["estimators"]["nearest"]["log_loss"]["mean"] == pytest.approx(math.log10(3), abs=1e-9)
    bad = run_testbed("score", "--features", str(EXAMPLE_LOG), "-e", "nearest", "--param", "nearest.k=0", cwd=ROOT)
    assert bad.returncode == 2
    assert bad.stderr == "testbed: error: --param nearest.k: nearest has no parameter 'k' (parameters: switch_prob, c)\n"


def test_set_params_and_clone_as_scikit_learn_has_them():
    from testbed.estimator import clone

    boir = plugins.make_estimator("boir")
    assert boir.set_params(switch_prob=0.1) is boir and boir.get_params()["switch_prob"] == 0.1
    with pytest.raises(ValueError, match=r"BOIR has no parameter 'nope' \(parameters: "):
        boir.set_params(switch_prob=0.3, nope=1)
    assert boir.get_params()["switch_prob"] == 0.1  # nothing set when one name is wrong
    with pytest.raises(InputError, match=r"^parameter switch_prob: expected a number in \[0, 1\], got 5.0$"):
        boir.set_params(w_path=0.5, switch_prob=5.0)  # it gave negative "probabilities" unchecked
    assert boir.get_params()["switch_prob"] == 0.1 and boir.get_params()["w_path"] != 0.5
    copy = clone(boir)
    assert type(copy) is type(boir) and copy is not boir and copy.get_params() == boir.get_params()


@pytest.mark.parametrize("name", ["boir", "mloii", "mloii-bayes", "nearest", "min-angle", "dragan", "uniform"])
def test_scikit_learns_own_clone_takes_every_built_in(name):
    from sklearn.base import clone

    estimator = plugins.make_estimator(name)
    copy = clone(estimator)  # calls get_params(deep=False)
    assert type(copy) is type(estimator) and copy is not estimator
    assert repr(copy.get_params(deep=True)) == repr(estimator.get_params())
