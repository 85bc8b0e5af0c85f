"""The plugin system: entry points loaded one by one, broken plugins reported, hooks documented."""

import ast
import inspect
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed import hookspecs, plugins
from testbed.errors import InputError, Terminated
from testbed_cli import run_testbed
from testbed.estimator import Context, Estimator
from testbed.features import Step
from testbed.world import load_world

from fakeplugins import GOOD, HOOK_RAISES, RAISES_ON_IMPORT, UPDATE_RAISES, fake_distribution, install_plugin

ROOT = Path(__file__).resolve().parent.parent
BUILTINS = {"boir", "nearest", "min-angle", "dragan", "uniform"}
EXAMPLE_LOG = ROOT / "docs/examples/scenario1-example.csv"


@pytest.fixture(autouse=True)
def fresh_registry():
    plugins.clear_cache()
    yield
    plugins.clear_cache()


WORLD = (ROOT / "worlds/scenario1.yaml").read_text().replace("name: scenario1", "name: plugged")


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    """A good, a broken-on-import, a failing-hook and a failing-update plugin on sys.path."""
    fake_distribution(tmp_path, "good-plugin", {"tb_good": GOOD})
    (tmp_path / "plugged.yaml").write_text(WORLD)
    fake_distribution(tmp_path, "broken-plugin", {"tb_broken": RAISES_ON_IMPORT, "tb_hook_raises": HOOK_RAISES})
    fake_distribution(tmp_path, "exploding-plugin", {"tb_explodes": UPDATE_RAISES})
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for module in ("tb_good", "tb_broken", "tb_hook_raises", "tb_explodes"):
        sys.modules.pop(module, None)


def run_cli(*args, env_extra=None):
    """`run_testbed` from the repository's root, with `env_extra` in its environment."""
    return run_testbed(*args, env=dict(os.environ, **(env_extra or {})), cwd=ROOT, timeout=120)


def test_builtins_are_listed_ok_from_this_distribution():
    infos = plugins.estimator_infos()
    assert BUILTINS <= set(infos)
    for name in BUILTINS:
        info = infos[name]
        assert info.status == "ok" and info.distribution == "testbed" and info.summary
    assert infos["boir"].parameters["switch_prob"] == 0.2 and infos["boir"].parameters["airm"] is True
    assert plugins.errors() == []


def test_hook_register_estimators(plugin_dir):
    infos = plugins.estimator_infos()
    fixed = infos["fixed"]
    assert (fixed.status, fixed.distribution, fixed.version) == ("ok", "good-plugin", "1.2.3")
    assert fixed.summary == "Always the first goal, mostly." and fixed.parameters == {"weight": 0.9}
    est = plugins.make_estimator("fixed", weight=0.5)
    est.reset(("a", "b"), Context())
    np.testing.assert_allclose(est.update(None), [0.5, 0.5])


def test_hook_register_worlds(plugin_dir):
    from testbed.world import world_files

    assert plugins.registered_worlds() == {"plugged": plugin_dir / "plugged.yaml"}
    assert "plugged" in world_files() and load_world("plugged").name == "plugged"


def test_a_plugin_world_that_does_not_load_is_listed_with_its_error(plugin_dir):
    """A misnamed or malformed world file: `testbed worlds` lists it with the error and the
    rest; `--world` refuses it in one line."""
    (plugin_dir / "plugged.yaml").write_text(WORLD.replace("name: plugged", "name: other"))
    listed = run_cli("worlds", "--json", env_extra={"PYTHONPATH": str(plugin_dir)})
    assert listed.returncode == 0, listed.stderr
    found = {w["name"]: w for w in json.loads(listed.stdout)["worlds"]}
    assert found["plugged"] == {"name": "plugged", "error": f"{plugin_dir / 'plugged.yaml'}: name: 'other', "
                                "but the file is registered as world 'plugged'", "distribution": "good-plugin"}
    assert found["scenario1"]["goals"] and found["scenario1"]["distribution"] == "testbed"
    (plugin_dir / "plugged.yaml").write_text("name: [plugged\n")
    listed = run_cli("worlds", env_extra={"PYTHONPATH": str(plugin_dir)})
    assert listed.returncode == 0 and "plugged\n  from plugin good-plugin\n  error: " in listed.stdout
    assert "invalid YAML" in listed.stdout
    refused = run_cli("run", "--world", "plugged", "-e", "boir", env_extra={"PYTHONPATH": str(plugin_dir)})
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "plugged.yaml" in refused.stderr and "invalid YAML" in refused.stderr


def test_worlds_lists_every_line_of_a_description_indented(plugin_dir):
    two_lines = re.sub(r"description: >\n(  .*\n)+", "description: |\n  First line.\n\n  Second line.\n", WORLD)
    (plugin_dir / "plugged.yaml").write_text(two_lines)
    listed = run_cli("worlds", env_extra={"PYTHONPATH": str(plugin_dir)})
    entry = listed.stdout.split("plugged\n", 1)[1].split("\n\n", 1)[0]
    assert entry.splitlines()[0] == "  from plugin good-plugin", listed.stdout
    assert entry.splitlines()[2:] == ["  First line.", "  Second line."], listed.stdout


def test_broken_plugins_are_reported_by_name_and_the_rest_still_load(plugin_dir):
    infos = plugins.estimator_infos()
    assert infos["tb_broken"].status == "error: failed to load: RuntimeError: this plugin is broken on purpose"
    assert infos["tb_broken"].distribution == "broken-plugin"
    assert "register_estimators raised ValueError: hook failed halfway" in infos["tb_hook_raises"].status
    assert "half-registered" not in infos  # a failing hook registers nothing
    with pytest.raises(InputError, match=r"unknown world 'gone' \(known worlds: .*; failed plugins, which may "
                                         r"register it: broken-plugin \(see 'testbed estimators'\)\)"):
        load_world("gone")
    with pytest.raises(InputError, match=r"unknown estimator 'gone' \(known estimators: .*; failed plugins, "
                                         r"which may register it: broken-plugin \(see 'testbed estimators'\)\)"):
        plugins.make_estimator("gone")
    listed = run_cli("worlds", "--json", env_extra={"PYTHONPATH": str(plugin_dir)})
    assert listed.returncode == 0, listed.stderr
    failed = json.loads(listed.stdout)["failed_plugins"]
    assert [(f["entry_point"], f["distribution"]) for f in failed] == [("tb_broken", "broken-plugin"),
                                                                       ("tb_hook_raises", "broken-plugin")]
    assert failed[0]["error"] == "failed to load: RuntimeError: this plugin is broken on purpose"
    text = run_cli("worlds", env_extra={"PYTHONPATH": str(plugin_dir)}).stdout
    assert ("plugin broken-plugin (tb_broken) did not load; any worlds it registers are missing:\n"
            "  error: failed to load: RuntimeError: this plugin is broken on purpose\n") in text
    assert BUILTINS | {"fixed", "explodes"} <= {n for n, i in infos.items() if i.status == "ok"}
    with pytest.raises(plugins.EstimatorFailure, match="tb_broken.*broken on purpose"):
        plugins.make_estimator("tb_broken")


def infos_with_one_plugin(tmp_path, monkeypatch, dist: str, module: str, hook: str, name: str) -> dict:
    """The estimator infos with one more installed plugin whose `hook` registers Uniform as `name`."""
    fake_distribution(tmp_path, dist, {module: f"""
        from testbed.hookspecs import hookimpl
        from estimators.baselines import Uniform

        @hookimpl
        def {hook}(register):
            register("{name}", Uniform)
    """})
    monkeypatch.syspath_prepend(str(tmp_path))
    infos = plugins.estimator_infos()
    sys.modules.pop(module, None)
    return infos


def test_a_taken_name_is_reported_against_the_later_plugin(tmp_path, monkeypatch):
    infos = infos_with_one_plugin(tmp_path, monkeypatch, "copycat", "tb_copycat", "register_estimators", "boir")
    assert infos["boir"].distribution == "testbed" and infos["boir"].status == "ok"
    assert "already registered by testbed" in infos["tb_copycat"].status


def test_a_hook_with_a_wrong_argument_name_is_reported_with_the_reason(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_wrongarg", """
        from estimators.baselines import Uniform
        from testbed.hookspecs import hookimpl

        @hookimpl
        def register_estimators(reg):
            reg("wrongarg", Uniform)
    """)
    status = plugins.estimator_infos()["tb_wrongarg"].status
    assert status.startswith("error: failed to load: PluginValidationError: Plugin 'tb-wrongarg:tb_wrongarg' "
                             "for hook 'register_estimators': Argument(s) {'reg'} are declared in the hookimpl "
                             "but can not be found in the hookspec"), status


def test_a_summary_is_the_estimators_own_docstring_not_the_base_classs(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_bare", """
        from estimators.baselines import Uniform
        from testbed.estimator import Estimator
        from testbed.hookspecs import hookimpl

        class Bare(Estimator):
            def reset(self, goals, context):
                self.n_ = len(goals)
            def update(self, step):
                return [1 / self.n_] * self.n_

        def documented():
            '''Uniform, built by a function.'''
            return Uniform()

        @hookimpl
        def register_estimators(register):
            register("bare", Bare)
            register("documented", documented)
    """)
    infos = plugins.estimator_infos()
    assert infos["bare"].status == "ok" and infos["bare"].summary == ""
    assert infos["documented"].summary == "Uniform, built by a function."


def test_a_misspelt_hook_is_reported_not_ignored(tmp_path, monkeypatch):
    infos = infos_with_one_plugin(tmp_path, monkeypatch, "typo", "tb_typo", "register_estimator", "typo")
    assert infos["tb_typo"].status == ("error: unknown hook 'register_estimator' "
                                       "(hooks: register_estimators, register_worlds)")


def test_a_plugin_without_a_hook_is_reported_not_ignored(tmp_path, monkeypatch):
    """A forgotten @hookimpl loaded the plugin, which registered nothing, without a word."""
    install_plugin(tmp_path, monkeypatch, "tb_undecorated", """
        from estimators.baselines import Uniform

        def register_estimators(register):
            register("undecorated", Uniform)
    """)
    infos = plugins.estimator_infos()
    assert "undecorated" not in infos and infos["boir"].status == "ok"
    assert infos["tb_undecorated"].status == ("error: has no hook: define register_estimators or register_worlds, "
                                              "decorated with @hookimpl")


@pytest.mark.parametrize("where", ["import", "hook"])
def test_a_plugin_that_exits_is_listed_with_its_error(tmp_path, monkeypatch, where):
    """sys.exit() in a plugin is its failure, not the command's exit."""
    exits = "raise SystemExit(3)\n"
    fake_distribution(tmp_path, "quitter", {"tb_quitter": f"""
        from testbed.hookspecs import hookimpl
        {exits if where == "import" else ""}
        @hookimpl
        def register_estimators(register):
            {exits if where == "hook" else "pass"}
    """})
    monkeypatch.syspath_prepend(str(tmp_path))
    infos = plugins.estimator_infos()
    sys.modules.pop("tb_quitter", None)
    assert infos["tb_quitter"].status.startswith("error: ") and "SystemExit: 3" in infos["tb_quitter"].status
    assert infos["boir"].status == "ok"


def test_testbed_plugins_restricts_the_distributions(plugin_dir, monkeypatch):
    def distributions():
        return {i.distribution for i in plugins.estimator_infos().values()}

    monkeypatch.setenv("TESTBED_PLUGINS", "")
    assert distributions() == {"testbed"} and BUILTINS <= set(plugins.estimator_infos())
    assert plugins.registered_worlds() == {}
    monkeypatch.setenv("TESTBED_PLUGINS", "Good_Plugin, exploding-plugin")
    assert distributions() == {"testbed", "good-plugin", "exploding-plugin"}
    assert {"fixed", "explodes"} <= set(plugins.estimator_infos())
    monkeypatch.delenv("TESTBED_PLUGINS")
    assert "tb_broken" in plugins.estimator_infos()


def test_testbed_plugins_naming_no_installed_distribution_is_reported(plugin_dir, monkeypatch):
    """A typo there would load nothing of that plugin; it is listed like a broken plugin."""
    monkeypatch.setenv("TESTBED_PLUGINS", "good-plugin,goood-plugin")
    infos = plugins.estimator_infos()
    assert infos["fixed"].status == "ok"
    assert infos["goood-plugin"].status == ("error: TESTBED_PLUGINS names it, but no installed distribution "
                                            "of that name has testbed.estimators entry points")
    with pytest.raises(InputError, match=r"unknown estimator 'gone' .*; failed plugins, which may register it: "
                                         r"goood-plugin \(see 'testbed estimators'\)\)"):
        plugins.make_estimator("gone")


def test_make_estimator_refuses_unknown_names_and_parameters():
    with pytest.raises(InputError, match=r"unknown estimator 'nope' \(known estimators: boir, dragan"):
        plugins.make_estimator("nope")
    with pytest.raises(InputError, match="unknown parameter 'w_speed'"):
        plugins.make_estimator("boir", w_speed=1.0)
    assert plugins.make_estimator("boir", w_angle=0.3).w_angle == 0.3


@pytest.mark.parametrize("name", ["boir", "dragan", "mloii", "mloii-bayes", "nearest", "uniform"])
def test_update_before_reset_says_to_call_reset(name):
    step = Step(0.0, ("a", "b"), np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2), np.ones(2),
                (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None, ())
    with pytest.raises(AttributeError, match=r"has no \w+_ yet: call reset\(goals, context\) before update\(step\)"):
        plugins.make_estimator(name).update(step)
    assert not hasattr(plugins.make_estimator(name), "belief_")  # still an AttributeError


def test_run_update_turns_raises_and_bad_outputs_into_named_failures():
    class Returns(Estimator):
        def __init__(self, value=None):
            self.value = value

        def reset(self, goals, context):
            pass

        def update(self, step):
            if isinstance(self.value, Exception):
                raise self.value
            return self.value

    s = Step(2.5, ("a", "b"), *[np.ones(2)] * 5)
    np.testing.assert_array_equal(plugins.run_update("ok", Returns([0.25, 0.75]), s), [0.25, 0.75])
    cases = {
        "failed in update at t=2.5: KeyError": Returns(KeyError("x")),
        "shape (3,), expected (2,)": Returns([0.2, 0.3, 0.5]),
        "not finite": Returns([np.nan, 1.0]),
        "negative probability": Returns([-0.5, 1.5]),
        "sums to 0.9": Returns([0.4, 0.5]),
        "not a float array": Returns(["a", "b"]),
        "None (update must return the probabilities)": Returns(None),
        "not a float array (Tensor: RuntimeError: needs grad)": Returns(Tensor()),
    }
    for message, est in cases.items():
        with pytest.raises(plugins.EstimatorFailure, match="estimator 'bad'") as caught:
            plugins.run_update("bad", est, s)
        assert message in str(caught.value) and caught.value.name == "bad"
    assert plugins.checked_probabilities([0.5, 0.5 + 5e-7], 2).dtype == np.float64


def test_run_reset_and_prepare_name_the_estimator():
    class Bad(Estimator):
        def prepare(self, world, **options):
            raise OSError("no model here")

        def reset(self, goals, context):
            raise RuntimeError("cannot start")

    with pytest.raises(plugins.EstimatorFailure, match="'b' failed in reset: RuntimeError: cannot start"):
        plugins.run_reset("b", Bad(), ("a",), Context())
    with pytest.raises(plugins.EstimatorFailure, match="'b' failed in prepare: OSError: no model here"):
        plugins.run_prepare("b", Bad(), None)


def test_bad_input_found_in_reset_stays_bad_input():
    """A model file for other goals may show only once the goals are known: bad input, as from
    prepare, not the estimator's failure."""
    class ModelForOtherGoals(Estimator):
        def reset(self, goals, context):
            raise InputError("m.npz: the model is for goals x, y")

    with pytest.raises(InputError) as err:
        plugins.run_reset("m", ModelForOtherGoals(), ("a", "b"), Context())
    assert str(err.value) == "estimator 'm': m.npz: the model is for goals x, y"


def hook_names() -> list[str]:
    tree = ast.parse(Path(hookspecs.__file__).read_text())
    return [node.name for node in tree.body if isinstance(node, ast.FunctionDef)
            and any(getattr(d, "id", None) == "hookspec" for d in node.decorator_list)]


def test_the_learned_estimator_of_the_docs_trains_and_passes_the_runners_checks():
    docs = (ROOT / "docs/plugins.md").read_text()
    section = docs[docs.index("## 5. A learned estimator"):docs.index("## 6. Testing a plugin")]
    code = section[section.index("```python\n") + len("```python\n"):section.index("\n```\n")]
    namespace: dict = {}
    exec(compile(code, "docs/plugins.md", "exec"), namespace)
    from testbed.driving import simulate_trial
    from testbed.maps import maps_for
    from testbed.observe import observe
    from testbed.runner import run_estimator

    world = load_world("scenario1")
    estimator = namespace["LearnedApproach"](trials=4)
    with pytest.raises(InputError, match="give --world"):
        estimator.prepare(None)
    plugins.run_prepare("learned-approach", estimator, world)
    maps = maps_for(world)
    obs = observe(simulate_trial(world, "p2", 5, lidar=False), maps)
    outcome = run_estimator("learned-approach", estimator, obs.steps, list(world.goals),
                            Context(positions=world.goals, world=world, maps=maps))
    assert outcome.ok, outcome.error
    assert (outcome.probabilities.argmax(axis=1) == obs.labels).mean() > 0.5


def test_every_hook_is_documented_and_tested():
    names = hook_names()
    assert names == ["register_estimators", "register_worlds"]
    docs = (ROOT / "docs/plugins.md").read_text()
    tests = "\n".join(p.read_text() for p in (ROOT / "tests").glob("test_*.py"))
    for name in names:
        assert f"`{name}(" in docs, f"hook {name} is not documented in docs/plugins.md"
        assert f"def test_hook_{name}(" in tests, f"hook {name} has no test_hook_{name}"


def test_cli_lists_broken_plugins_and_scores_the_rest(plugin_dir):
    env = {"PYTHONPATH": str(plugin_dir)}
    listed = run_cli("estimators", env_extra=env)
    assert listed.returncode == 0, listed.stderr
    assert "tb_broken  (broken-plugin 1.2.3)  error: failed to load: RuntimeError" in listed.stdout
    assert "fixed  (good-plugin 1.2.3)  ok" in listed.stdout
    scored = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "explodes", "-e", "boir",
                     "-e", "tb_broken", "--json", env_extra=env)
    assert scored.returncode == 1
    assert "2 estimator(s) failed: explodes, tb_broken" in scored.stderr
    assert "testbed: estimator 'tb_broken' " in scored.stderr and "broken on purpose" in scored.stderr
    result = json.loads(scored.stdout)["estimators"]
    assert result["explodes"]["n"] == 0
    assert result["explodes"]["trials"][0]["error"].startswith("failed in update at t=0.2: ZeroDivisionError")
    assert "testbed: estimator 'explodes' failed in update at t=0.2: ZeroDivisionError" in scored.stderr
    assert "broken on purpose" in result["tb_broken"]["error"]
    assert 0 <= result["boir"]["accuracy"]["mean"] <= 100


def test_example_plugin_installs_with_pip_and_runs(tmp_path):
    source = tmp_path / "src"
    shutil.copytree(ROOT / "examples/testbed-example-estimator", source)
    target = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--no-index", "--target", str(target), str(source)],
        capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr
    env = {"PYTHONPATH": str(target)}
    listed = json.loads(run_cli("estimators", "--json", env_extra=env).stdout)["estimators"]
    example = next(i for i in listed if i["name"] == "closing-speed")
    assert example["distribution"] == "testbed-example-estimator" and example["status"] == "ok"
    assert example["parameters"] == {"tau": 0.2, "smoothing": 0.7}
    assert "example-corridor" in run_cli("worlds", env_extra=env).stdout
    scored = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "closing-speed", "--json", env_extra=env)
    assert scored.returncode == 0, scored.stderr
    assert json.loads(scored.stdout)["estimators"]["closing-speed"]["accuracy"]["mean"] > 50
    sharper = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "closing-speed", "--param", "closing-speed.tau=0.05",
                      "--json", env_extra=env)
    assert sharper.returncode == 0, sharper.stderr
    assert (json.loads(sharper.stdout)["estimators"]["closing-speed"]["log_loss"]
            != json.loads(scored.stdout)["estimators"]["closing-speed"]["log_loss"])
    refused = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "closing-speed", "--param", "closing-speed.tau=0",
                      env_extra=env)
    assert refused.returncode == 2
    assert refused.stderr == ("testbed: error: estimator 'closing-speed': parameter tau: expected a number > 0, "
                              "got 0.0\n")
    only_builtins = run_cli("estimators", env_extra=dict(env, TESTBED_PLUGINS=""))
    assert "closing-speed" not in only_builtins.stdout and "boir" in only_builtins.stdout


class Bail(BaseException):
    """Neither an Exception nor SystemExit, as pytest's own Skipped is."""


def raising(what: str) -> str:
    return {"exit": "sys.exit(3)", "base": "raise tests_bail()"}[what]


@pytest.mark.parametrize("what", ["exit", "base"])
@pytest.mark.parametrize("where", ["import", "hook", "__init__", "prepare", "reset", "update"])
def test_whatever_a_plugin_raises_is_its_failure_alone(tmp_path, monkeypatch, where, what):
    """sys.exit() or a BaseException outside Exception, anywhere in a plugin, fails that plugin
    (or that estimator) only: the registry, the listing and the other estimators go on."""
    monkeypatch.setitem(sys.modules, "tests_bail", type(sys)("tests_bail"))
    sys.modules["tests_bail"].Bail = Bail
    raise_it = raising(what)
    install_plugin(tmp_path, monkeypatch, "tb_raiser", f"""
        import sys
        from tests_bail import Bail as tests_bail
        from testbed.estimator import Estimator
        from testbed.hookspecs import hookimpl
        {raise_it if where == "import" else ""}

        class Raiser(Estimator):
            def __init__(self):
                {raise_it if where == "__init__" else "pass"}
            def prepare(self, world, **options):
                {raise_it if where == "prepare" else "pass"}
            def reset(self, goals, context):
                {raise_it if where == "reset" else "pass"}
            def update(self, step):
                {raise_it if where == "update" else "pass"}
                return [0.5, 0.5]

        @hookimpl
        def register_estimators(register):
            {raise_it if where == "hook" else ""}
            register("raiser", Raiser)
    """)
    problem = "SystemExit: 3" if what == "exit" else "Bail"
    infos = plugins.estimator_infos()
    assert infos["boir"].status == "ok"
    if where in ("import", "hook", "__init__"):
        failed = infos["tb_raiser" if where != "__init__" else "raiser"]
        assert failed.status.startswith("error: ") and problem in failed.status
        if where == "__init__":
            with pytest.raises(plugins.EstimatorFailure, match=f"cannot be constructed: {problem}"):
                plugins.make_estimator("raiser")
        return
    est = plugins.make_estimator("raiser")
    with pytest.raises(plugins.EstimatorFailure, match=f"'raiser' failed in {where}.*{problem}"):
        plugins.run_prepare("raiser", est, None)
        plugins.run_reset("raiser", est, ("a", "b"), Context())
        plugins.run_update("raiser", est, Step(0.0, ("a", "b"), *[np.ones(2)] * 5))


@pytest.mark.parametrize("stop", [KeyboardInterrupt, Terminated])
def test_the_users_stop_is_never_taken_for_a_plugin_failure(stop):
    class Stopped(Estimator):
        def reset(self, goals, context):
            raise stop()

    with pytest.raises(stop):
        plugins.run_reset("s", Stopped(), ("a", "b"), Context())


def test_an_estimator_that_does_not_keep_its_parameters_is_listed_with_its_error(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "tb_forgetful", """
        from testbed.estimator import Estimator
        from testbed.hookspecs import hookimpl

        class Forgetful(Estimator):
            '''Stores its weight under another name.'''
            def __init__(self, weight=0.9):
                self.w = weight

        @hookimpl
        def register_estimators(register):
            register("forgetful", Forgetful)
    """)
    info = plugins.estimator_infos()["forgetful"]
    assert info.status == ("error: cannot report its parameters (get_params): AttributeError: Forgetful.__init__ "
                           "parameter 'weight' is not kept on self.weight, where get_params() reads it")
    assert info.parameters == {"weight": 0.9}


@pytest.mark.parametrize("hook, name, arg, error", [
    ("register_estimators", "42", "Uniform", "estimator name 42: expected up to 64 letters"),
    ("register_estimators", "'two words'", "Uniform", 'estimator name "two words": expected'),
    ("register_estimators", "''", "Uniform", 'estimator name "": expected'),
    ("register_estimators", "'all'", "Uniform", "estimator name 'all' is reserved"),
    ("register_worlds", "7", "'/x.yaml'", "world name 7: expected"),
    ("register_worlds", "'a/b'", "'/x.yaml'", 'world name "a/b": expected'),
    ("register_worlds", "'w'", "'w.yaml'", "world 'w': path 'w.yaml' is relative; give an absolute one"),
    ("register_worlds", "'w.yaml'", "'/w.yaml'", "world name 'w.yaml' ends in .yaml, which --world reads as a file's path"),
    ("register_worlds", "'w.yml'", "'/w.yml'", "world name 'w.yml' ends in .yml, which --world reads as a file's path"),
    ("register_worlds", "'w'", "3", "world 'w': path is a int, not a str or Path"),
])
def test_a_name_or_path_that_cannot_be_used_is_the_plugins_error(tmp_path, monkeypatch, hook, name, arg, error):
    install_plugin(tmp_path, monkeypatch, "tb_names", f"""
        from estimators.baselines import Uniform
        from testbed.hookspecs import hookimpl

        @hookimpl
        def {hook}(register):
            register({name}, {arg})
    """)
    infos = plugins.estimator_infos()
    assert error in infos["tb_names"].status and infos["boir"].status == "ok"
    assert plugins.registered_worlds() == {}


def test_a_world_name_taken_says_by_whom(tmp_path, monkeypatch):
    """"world name 'x' already taken" named no owner, where the estimators' message does."""
    world = tmp_path / "w.yaml"
    world.write_text("x")
    for module in ("tb_first", "tb_second"):
        install_plugin(tmp_path, monkeypatch, module, f"""
            from testbed.hookspecs import hookimpl

            @hookimpl
            def register_worlds(register):
                register("shared", {str(world)!r})
        """)
    install_plugin(tmp_path, monkeypatch, "tb_packaged", f"""
        from testbed.hookspecs import hookimpl

        @hookimpl
        def register_worlds(register):
            register("scenario1", {str(world)!r})
    """)
    infos = plugins.estimator_infos()
    assert infos["tb_second"].status == "error: register_worlds raised ValueError: world name 'shared' already registered by tb-first"
    assert infos["tb_packaged"].status == ("error: register_worlds raised ValueError: world name 'scenario1' already "
                                           "taken by testbed's packaged worlds")
    assert plugins.registered_worlds() == {"shared": world}


def test_complex_probabilities_are_refused_not_cast():
    with pytest.raises(ValueError, match="complex values"):
        plugins.checked_probabilities(np.array([0.5 + 0.1j, 0.5 - 0.1j]), 2)


def test_what_a_plugin_prints_goes_to_stderr_and_json_stays_json(tmp_path):
    fake_distribution(tmp_path, "chatty", {"tb_chatty": """
        print("chatty: imported")
        from estimators.baselines import Uniform
        from testbed.hookspecs import hookimpl

        class Chatty(Uniform):
            '''Prints everywhere.'''
            def __init__(self):
                print("chatty: built")
            def prepare(self, world, **options):
                print("chatty: prepared")
            def reset(self, goals, context):
                print("chatty: reset")
                super().reset(goals, context)
            def update(self, step):
                print("chatty: update")
                return super().update(step)
            def check_params(self):
                print("chatty: check_params")
            def get_params(self):
                print("chatty: get_params")
                return super().get_params()
            def __getstate__(self):
                print("chatty: pickled")
                return self.__dict__
            def __setstate__(self, state):
                print("chatty: unpickled")
                self.__dict__.update(state)

        @hookimpl
        def register_estimators(register):
            print("chatty: registering")
            register("chatty", Chatty)
    """})
    env = {"PYTHONPATH": str(tmp_path)}
    listed = run_cli("estimators", "--json", env_extra=env)
    assert json.loads(listed.stdout)["estimators"] and "chatty: registering" in listed.stderr
    assert "chatty: check_params" in listed.stderr and "chatty: get_params" in listed.stderr
    scored = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "chatty", "--json", env_extra=env)
    assert scored.returncode == 0, scored.stderr
    assert json.loads(scored.stdout)["estimators"]["chatty"]["accuracy"]["mean"] > 0
    for said in ("imported", "built", "check_params", "get_params", "prepared", "pickled", "unpickled", "reset",
                 "update"):
        assert f"chatty: {said}" in scored.stderr
    ran = run_cli("run", "--world", "scenario1", "-e", "chatty", "--operators", "p1,p2", "--trials-per-operator", "1",
                  "--jobs", "2", "--quiet", "--json", env_extra=env)
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout)["estimators"]["chatty"]["accuracy"]["mean"] > 0
    assert "chatty: update" in ran.stderr


def strict_json(text: str):
    """`text` parsed as JSON proper: Python's NaN and Infinity refused."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_every_json_output_is_strict_json_with_non_finite_defaults(tmp_path):
    fake_distribution(tmp_path, "tb-unbounded", {"tb_unbounded": """
        import numpy as np
        from testbed.estimator import Estimator
        from testbed.hookspecs import hookimpl

        class Unbounded(Estimator):
            "No horizon and no cap by default."
            def __init__(self, horizon=float("nan"), cap=float("inf"), weights=None):
                self.horizon, self.cap, self.weights = horizon, cap, weights
            def reset(self, goals, context):
                self.n_ = len(goals)
            def update(self, step):
                return np.full(self.n_, 1.0 / self.n_)

        @hookimpl
        def register_estimators(register):
            register("unbounded", Unbounded)
    """})
    env = {"PYTHONPATH": str(tmp_path)}
    listed = run_cli("estimators", "--json", env_extra=env)
    info = next(i for i in strict_json(listed.stdout)["estimators"] if i["name"] == "unbounded")
    assert info["parameters"] == {"horizon": None, "cap": None, "weights": None}
    scored = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "unbounded", "--json", env_extra=env)
    assert strict_json(scored.stdout)["parameters"] == {"unbounded": {"horizon": None, "cap": None, "weights": None}}
    checked = run_cli("check", "unbounded", "--json", "--quiet", env_extra=env)
    assert checked.returncode == 0, checked.stderr
    strict_json(checked.stdout)
    refused = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "unbounded", "--param",
                      "unbounded.weights=[1, NaN]", env_extra=env)
    assert refused.returncode == 2 and refused.stderr == (
        "testbed: error: --param unbounded.weights: expected finite numbers in the JSON value, got '[1, NaN]'\n")
    deep = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "unbounded", "--param",
                   f"unbounded.weights={'[' * 100}{']' * 100}", "--json", env_extra=env)  # the writers recurse
    assert deep.returncode == 0, deep.stderr[-500:]
    nested: list = []
    for _ in range(99):
        nested = [nested]
    assert strict_json(deep.stdout)["parameters"]["unbounded"]["weights"] == nested
    deeper = run_cli("score", "--features", str(EXAMPLE_LOG), "-e", "unbounded", "--param",
                     f"unbounded.weights={'[' * 101}{']' * 101}", env_extra=env)
    assert deeper.returncode == 2 and deeper.stderr.startswith(
        "testbed: error: --param unbounded.weights: expected at most 100 levels of nesting in the JSON value")


def test_an_estimator_that_cannot_be_unpickled_is_kept_out_of_the_workers():
    from pickle import loads

    from testbed.runner import Unavailable, shippable

    picky = NoUnpickling()
    picky.model_ = "state that __setstate__ gets back"
    shipped = {name: loads(blob) for name, blob in
               shippable({"picky": picky, "uniform": plugins.make_estimator("uniform")}).items()}
    assert isinstance(shipped["picky"], Unavailable) and "ValueError: not here" in shipped["picky"].problem
    assert not isinstance(shipped["uniform"], Unavailable)


class Tensor:
    """Converts to an array the way a torch tensor that requires grad does: it raises."""

    def __array__(self, dtype=None, copy=None):
        raise RuntimeError("needs grad")


class NoUnpickling(Estimator):
    def __setstate__(self, state):
        raise ValueError("not here")


def test_json_changes_stdout_only_and_quiet_hides_stderr_notes(tmp_path):
    """--json is the stdout format in every command; what goes to stderr (a model's training
    bars, passed to prepare as `quiet`, and `wrote ...`) is --quiet's alone. score and check
    used to take --json for --quiet, run and compare hid only the `wrote` line."""
    fake_distribution(tmp_path / "site", "telling", {"tb_telling": """
        import sys
        from estimators.baselines import Uniform
        from testbed.hookspecs import hookimpl

        class Telling(Uniform):
            '''Says how it was prepared.'''
            def prepare(self, world, **options):
                print(f"telling: quiet={options['quiet']}", file=sys.stderr)

        @hookimpl
        def register_estimators(register):
            register("telling", Telling)
    """})
    env = {"PYTHONPATH": str(tmp_path / "site")}
    short = ("--world", "scenario1", "-e", "telling", "--operators", "p1", "--trials-per-operator", "1")
    commands = {"score": ("score", "--features", str(EXAMPLE_LOG), "-e", "telling"),
                "check": ("check", "telling"),
                "run": ("run", *short, "--out", str(tmp_path / "run")),
                "compare": ("compare", *short, "--out", str(tmp_path / "compare"))}
    for name, args in commands.items():
        shown = run_cli(*args, "--json", env_extra=env)
        assert shown.returncode == 0, (name, shown.stderr)
        json.loads(shown.stdout)
        assert "telling: quiet=False" in shown.stderr, (name, shown.stderr)
        assert ("wrote " in shown.stderr) == (name in ("run", "compare")), (name, shown.stderr)
    hidden = run_cli(*commands["run"], "--json", "--quiet", env_extra=env)
    assert "telling: quiet=True" in hidden.stderr and "wrote " not in hidden.stderr, hidden.stderr


def test_parameter_values_for_json_keep_sequences_as_lists():
    """A tuple default was listed as the string "(1, 2)", like a string default nobody set."""
    assert plugins.jsonable((1, 2.5, "a")) == [1, 2.5, "a"] and plugins.jsonable([None, (True,)]) == [None, [True]]
    assert plugins.jsonable({1, 2}) == "{1, 2}" and plugins.jsonable(inspect.Parameter.empty) == "<required>"


def test_a_plugin_model_trains_into_a_model_file_not_there_yet(tmp_path):
    """`--model FILE` that does not exist yet is trained into by a plugin's cached_or_trained
    (cached=False), as plugins.md describes; 124ccb6 took every --model for an input and
    refused the write."""
    fake_distribution(tmp_path / "site", "learned", {"tb_learned": '''
        from pathlib import Path

        from sklearn.ensemble import RandomForestClassifier

        from estimators.baselines import Uniform
        from testbed.forest import export_forest
        from testbed.hookspecs import hookimpl
        from testbed.model_cache import cached_or_trained

        def train():
            forest = RandomForestClassifier(n_estimators=2, random_state=0).fit([[0.0], [1.0]], [0, 1])
            return export_forest(forest, ["no", "yes"], ["x"])

        class Learned(Uniform):
            """Trains a tiny forest into --model."""
            def prepare(self, world, *, model_path=None, retrain=False, quiet=False):
                cached_or_trained(Path(model_path), "learned", train, lambda m: "a forest", retrain=retrain,
                                  quiet=quiet, cached=model_path is None)

        @hookimpl
        def register_estimators(register):
            register("learned", Learned)
    '''})
    model = tmp_path / "new.npz"
    done = run_cli("run", "--world", "scenario1", "-e", "learned", "--model", str(model), "--operators", "p1",
                   "--trials-per-operator", "1", "--out", str(tmp_path / "out"), "--json",
                   env_extra={"PYTHONPATH": str(tmp_path / "site")})
    assert done.returncode == 0, done.stderr
    assert f"learned: trained model {model}: a forest" in done.stderr and model.is_file()
