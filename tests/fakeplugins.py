"""Fake installed plugin distributions for the plugin and runner tests."""

import sys
import textwrap
from pathlib import Path


def fake_distribution(root: Path, dist: str, modules: dict[str, str]) -> Path:
    """A minimal installed distribution under `root`: dist-info with one entry point per module."""
    info = root / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    points = "".join(f"{module} = {module}\n" for module in modules)
    (info / "entry_points.txt").write_text(f"[testbed.estimators]\n{points}")
    for module, source in modules.items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))
    return root


def install_plugin(tmp_path, monkeypatch, module: str, source: str) -> None:
    """One more installed plugin distribution, `module`, importable in this process."""
    fake_distribution(tmp_path, module.replace("_", "-"), {module: source})
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, module, raising=False)


GOOD = """
    import numpy as np
    from pathlib import Path
    from testbed.estimator import Estimator
    from testbed.hookspecs import hookimpl

    class Fixed(Estimator):
        '''Always the first goal, mostly.'''
        def __init__(self, weight: float = 0.9):
            self.weight = weight
        def reset(self, goals, context):
            self.n_ = len(goals)
        def update(self, step):
            p = np.full(self.n_, (1 - self.weight) / (self.n_ - 1))
            p[0] = self.weight
            return p

    @hookimpl
    def register_estimators(register):
        register("fixed", Fixed)

    @hookimpl
    def register_worlds(register):
        register("plugged", Path(__file__).with_name("plugged.yaml"))
"""
RAISES_ON_IMPORT = "raise RuntimeError('this plugin is broken on purpose')\n"
HOOK_RAISES = """
    from testbed.hookspecs import hookimpl
    from estimators.baselines import Uniform

    @hookimpl
    def register_estimators(register):
        register("half-registered", Uniform)
        raise ValueError("hook failed halfway")
"""
UPDATE_RAISES = """
    from testbed.estimator import Estimator
    from testbed.hookspecs import hookimpl

    class Explodes(Estimator):
        '''Raises on its third update.'''
        def reset(self, goals, context):
            self.calls_ = 0
        def update(self, step):
            self.calls_ += 1
            if self.calls_ == 3:
                raise ZeroDivisionError("kaboom")
            return [1.0 / len(step.goals)] * len(step.goals)

    @hookimpl
    def register_estimators(register):
        register("explodes", Explodes)
"""
MISBEHAVING = """
    import os
    import sys
    import threading
    import time

    from testbed.estimator import Estimator
    from testbed.hookspecs import hookimpl

    class Uniformish(Estimator):
        def reset(self, goals, context):
            self.n_ = len(goals)
        def update(self, step):
            return [1.0 / self.n_] * self.n_

    class ResetRaises(Uniformish):
        '''Raises in reset.'''
        def reset(self, goals, context):
            raise KeyError("no such goal")

    class Exits(Uniformish):
        '''Calls sys.exit in update.'''
        def update(self, step):
            sys.exit(3)

    class Locked(Uniformish):
        '''Holds a lock after prepare: cannot be pickled.'''
        def prepare(self, world, **options):
            self.lock_ = threading.Lock()

    class CannotBuild(Uniformish):
        '''Its constructor raises.'''
        def __init__(self):
            raise ValueError("ctor boom")

    class Homebound(Uniformish):
        '''Unpickles only in the process that prepared it, like a plugin a worker lacks.'''
        def prepare(self, world, **options):
            self.home_ = os.getpid()
        def __setstate__(self, state):
            if state["home_"] != os.getpid():
                raise ModuleNotFoundError("No module named 'tb_homebound'")
            self.__dict__.update(state)

    class Sleeps(Uniformish):
        '''Hangs in a blocking call from t = 1 s on.'''
        def update(self, step):
            if step.t >= 1.0:
                time.sleep(3600)
            return super().update(step)

    class FailsLate(Uniformish):
        '''Raises from t = 5 s on: a short log scores, a long one fails.'''
        def update(self, step):
            if step.t >= 5.0:
                raise OverflowError("too late")
            return super().update(step)

    class Spins(Uniformish):
        '''Loops for ever in reset, swallowing every Exception.'''
        def reset(self, goals, context):
            while True:
                try:
                    sum(range(1000))
                except Exception:
                    pass

    @hookimpl
    def register_estimators(register):
        register("sleeps", Sleeps)
        register("fails-late", FailsLate)
        register("spins", Spins)
        register("reset-raises", ResetRaises)
        register("homebound", Homebound)
        register("exits", Exits)
        register("locked", Locked)
        register("cannot-build", CannotBuild)
"""
MEDDLING = """
    import os

    import numpy as np

    from testbed.errors import InputError
    from testbed.estimator import Estimator, check_number
    from testbed.hookspecs import hookimpl

    class Uniformish(Estimator):
        def reset(self, goals, context):
            self.n_ = len(goals)
        def update(self, step):
            return [1.0 / self.n_] * self.n_

    class Leaky(Uniformish):
        '''Does not clear, in reset, how many trials it has run: surer of the first goal each trial.'''
        def reset(self, goals, context):
            self.trials_ = getattr(self, "trials_", 0) + 1
            super().reset(goals, context)
        def update(self, step):
            p = np.ones(self.n_)
            p[0] += self.trials_
            return p / p.sum()

    class WritesMaps(Uniformish):
        def reset(self, goals, context):
            context.maps.values[:] = 0.0

    class WritesMapsGoals(Uniformish):
        def reset(self, goals, context):
            context.maps.goals.clear()

    class WritesPositions(Uniformish):
        def reset(self, goals, context):
            context.positions[goals[0]] = (0.0, 0.0)

    class WritesGoals(Uniformish):
        def prepare(self, world, **options):
            world.goals[next(iter(world.goals))] = (0.0, 0.0)

    class WritesScan(Uniformish):
        def update(self, step):
            step.scan[:] = 0.0

    class WantsFloat32Scans(Uniformish):
        '''Reads scans, and refuses any but the 720 float32 ranges plugins.md promises.'''
        def update(self, step):
            if step.scan is not None and (step.scan.dtype != np.float32 or step.scan.shape != (720,)):
                raise TypeError(f"scan of {step.scan.dtype} {step.scan.shape}")
            return super().update(step)

    class ClaimsNoScan(Uniformish):
        '''Says it never reads scans, then does: a run would give it none.'''
        uses_scan = False
        def update(self, step):
            float(np.min(step.scan))
            return super().update(step)

    class Doubles(Uniformish):
        '''Keeps twice the tau it is given: a clone built from get_params() is not the same.'''
        def __init__(self, tau=1.0):
            self.tau = 2 * tau

    class NoDeep(Uniformish):
        '''Its own get_params, without scikit-learn's `deep`: sklearn.base.clone cannot call it.'''
        def get_params(self):
            return {}

    class PrepareFails(Uniformish):
        '''Cannot prepare (a model it cannot find).'''
        def prepare(self, world, **options):
            raise RuntimeError("no model here")

    class Counted(Uniformish):
        '''Its constructor leaves a file behind, to tell whether it was built.'''
        def __init__(self):
            open(os.environ["TB_BUILT"], "a").close()

    class PrepareMarks(Uniformish):
        '''Its prepare (where a learned estimator trains) leaves a file behind, to tell whether it ran.'''
        def prepare(self, world, **options):
            open(os.environ["TB_PREPARED"], "a").close()

    class Crashes(Uniformish):
        '''Segfaults in a process it runs in other than the one that prepared it.'''
        def prepare(self, world, **options):
            self.home_ = os.getpid()
        def update(self, step):
            if os.getpid() != self.home_:
                import ctypes
                ctypes.string_at(0)  # reads address 0: SIGSEGV
            return super().update(step)

    class FirstGoal(Uniformish):
        weight_ = 0.5
        def update(self, step):
            p = np.full(self.n_, (1 - self.weight_) / (self.n_ - 1))
            p[0] = self.weight_
            return p

    def first_goal(weight: float = 0.5):
        '''The first goal with `weight`, built by a function.'''
        estimator = FirstGoal()
        estimator.weight_ = weight
        return estimator

    class KeepsFirstDistances(Uniformish):
        '''Takes the first distances it is given as the start's and keeps them into the next trial.'''
        def update(self, step):
            if not hasattr(self, "start_"):
                self.start_ = np.array(step.distance, dtype=float)
            gained = np.maximum(self.start_ - step.distance, 0.0) + 1.0
            return gained / gained.sum()

    class AutoTau(Uniformish):
        '''Replaces its parameter in prepare.'''
        def __init__(self, tau="auto"):
            self.tau = tau
        def prepare(self, world, **options):
            if self.tau == "auto":
                self.tau = 0.5

    class Unseeded(Uniformish):
        '''Draws from numpy's global generator.'''
        def update(self, step):
            p = np.random.random(self.n_) + 0.5
            return p / p.sum()

    class RefusesItsDefaults(Uniformish):
        def __init__(self, tau: float = 0.0):
            self.tau = tau
        def check_params(self):
            check_number("tau", self.tau, 0.0, above=True)

    class ResetRefusesInput(Uniformish):
        def reset(self, goals, context):
            raise InputError("model.npz: trained for other goals")

    class HashOrdered(Uniformish):
        '''Weighs the goals by their names' hash(): the same in one process, not in another.'''
        def reset(self, goals, context):
            super().reset(goals, context)
            self.weights_ = np.array([1.0 + hash(g) % 7 for g in goals])
        def update(self, step):
            return self.weights_ / self.weights_.sum()

    class Indicated(Uniformish):
        '''Fails at the operator's first indication.'''
        def update(self, step):
            if step.events:
                raise ValueError(f"saw {len(step.events)} indication(s)")
            return super().update(step)

    @hookimpl
    def register_estimators(register):
        register("leaky", Leaky)
        register("writes-maps", WritesMaps)
        register("writes-maps-goals", WritesMapsGoals)
        register("writes-positions", WritesPositions)
        register("writes-goals", WritesGoals)
        register("writes-scan", WritesScan)
        register("claims-no-scan", ClaimsNoScan)
        register("wants-float32-scans", WantsFloat32Scans)
        register("prepare-marks", PrepareMarks)
        register("doubles", Doubles)
        register("no-deep", NoDeep)
        register("prepare-fails", PrepareFails)
        register("counted", Counted)
        register("crashes", Crashes)
        register("first-goal", first_goal)
        register("keeps-first-distances", KeepsFirstDistances)
        register("auto-tau", AutoTau)
        register("unseeded", Unseeded)
        register("refuses-its-defaults", RefusesItsDefaults)
        register("reset-refuses-input", ResetRefusesInput)
        register("indicated", Indicated)
        register("hash-ordered", HashOrdered)
"""

