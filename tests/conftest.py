"""Fixtures shared by several test modules."""

from __future__ import annotations

import os
import signal
import warnings
from pathlib import Path
from types import ModuleType
from typing import Iterator

import pytest

# A suite started in the background of a non-interactive shell inherits SIGINT ignored: give it
# Python's usual Ctrl-C, which the tests of Ctrl-C handling (in this process) count on.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _cache_home_in(home: Path) -> Iterator[Path]:
    """XDG_CACHE_HOME set to `home` while the fixture lasts, then as it was."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(home)
    yield home
    if old is None:
        del os.environ["XDG_CACHE_HOME"]
    else:
        os.environ["XDG_CACHE_HOME"] = old


@pytest.fixture(scope="session", autouse=True)
def fresh_cache(tmp_path_factory):
    """The whole session (subprocesses too) caches maps and models in a folder of its own, as on
    a fresh machine: what this machine has cached must not decide a test. pytest-xdist's workers
    share it (their temporary folders have this run's folder as parent), so a session model is
    trained once, by the first worker that asks; the others wait on the cache's lock."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        home = tmp_path_factory.getbasetemp().parent / "xdg-session"
        home.mkdir(exist_ok=True)
    else:
        home = tmp_path_factory.mktemp("xdg-session")
    yield from _cache_home_in(home)


@pytest.fixture(scope="module")
def cache_home(tmp_path_factory):
    """XDG_CACHE_HOME in a temporary folder for the whole module (maps and models land there)."""
    yield from _cache_home_in(tmp_path_factory.mktemp("xdg"))


# A small mloii-bayes model: the trials per training world and the trees.
TOY_BAYES_TRIALS, TOY_BAYES_TREES = 3, 4


@pytest.fixture(scope="session")
def toy_bayes_model(fresh_cache) -> Path:
    """The small mloii-bayes model, trained once into the session's cache (where the
    subprocesses and the other xdist workers that ask for one with the same options find it too)."""
    from estimators.mloii_bayes import MLOIIBayes

    from testbed.world import load_world

    est = MLOIIBayes(trials=TOY_BAYES_TRIALS, n_estimators=TOY_BAYES_TREES)
    est.prepare(load_world("scenario1"), quiet=True)  # for an evaluation world: trained in the training worlds
    return est.model_path_


@pytest.fixture(scope="session")
def toy_mloii_model(fresh_cache, tmp_path_factory) -> Path:
    """A small MLOII model of scenario1 in a file of its own, as `testbed train --out` writes one."""
    from estimators.mloii import MLOII

    from testbed.world import load_world

    path = tmp_path_factory.mktemp("toy-mloii") / "scenario1.npz"
    MLOII(trials=8).prepare(load_world("scenario1"), model_path=path, retrain=True, quiet=True)
    return path


@pytest.fixture
def stock_rosbag() -> ModuleType:
    """Debian's python3-rosbag (installed by tools/test.sh). Its bag.py has a '\\d' in a plain
    string, a DeprecationWarning when a fresh machine compiles it on the first import."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            import rosbag
        except ImportError:
            pytest.skip("Debian's python3-rosbag is not installed")
    return rosbag
