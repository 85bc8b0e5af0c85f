"""Fixtures for tests against a real ROS 1 master: `rosmaster --core` on a free 127.0.0.1 port.

Import the fixtures into a test module (``from ros_fixtures import ros_master, ros_node``).
`ros_node` initialises rospy in the test process, which rospy allows once per process, so
only one test module may use it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pytest
from testbed_cli import default_sigint


def free_port() -> int:
    """A TCP port nobody listens on at 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def master_answers(uri: str) -> bool:
    """True when the master at `uri` answers getPid."""
    try:
        with xmlrpc.client.ServerProxy(uri) as proxy:
            return proxy.getPid("/probe")[0] == 1
    except OSError:
        return False


@dataclass
class RosMaster:
    """A running master: its URI and an environment that points ROS clients at it."""

    uri: str
    env: dict[str, str]
    home: Path

    def call(self, method: str, *args, uri: str | None = None):
        """One XML-RPC call to the master (or to the node at `uri`) as the caller "/probe"."""
        with xmlrpc.client.ServerProxy(uri or self.uri) as proxy:
            return getattr(proxy, method)("/probe", *args)

    def published_topics(self) -> dict[str, str]:
        """Topic name -> type of everything published now."""
        return dict(self.call("getPublishedTopics", "")[2])

    def node_registered(self, name: str) -> bool:
        """True while a node of that name publishes, subscribes or serves anything."""
        publishers, subscribers, services = self.call("getSystemState")[2]
        return any(name in nodes for _, nodes in publishers + subscribers + services)

    def subscriptions(self, node: str) -> set[str]:
        """The topics `node` subscribes to."""
        subscribers = self.call("getSystemState")[2][1]
        return {topic for topic, nodes in subscribers if node in nodes}

    def sends(self, node: str, topic: str) -> bool:
        """True once `node` has an outbound connection on `topic` (its publisher's side of the
        handshake done: a subscriber counts its connection a moment before the publisher does,
        and a message published in between never reaches it)."""
        code, _, uri = self.call("lookupNode", node)
        if code != 1:
            return False
        bus = self.call("getBusInfo", uri=uri)[2]
        return any(entry[4] == topic and entry[2] == "o" for entry in bus)

    def param(self, name: str):
        """A parameter's value, or None when it is not set."""
        code, _, value = self.call("getParam", name)
        return value if code == 1 else None


def ros_env(uri: str, home: Path) -> dict[str, str]:
    """os.environ pointed at `uri`, with ROS's files under `home` and everything on 127.0.0.1."""
    return {**os.environ, "ROS_MASTER_URI": uri, "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log"),
            "ROS_IP": "127.0.0.1", "PYTHONUNBUFFERED": "1"}


@contextlib.contextmanager
def running_master(home: Path, port: int | None = None) -> Iterator[tuple[RosMaster, subprocess.Popen]]:
    """`rosmaster --core -p PORT` (a free port unless given) with its files in `home`; stopped
    (and waited for) afterwards."""
    port = port or free_port()
    uri = f"http://127.0.0.1:{port}/"
    env = ros_env(uri, home)
    with open(home / "master.log", "wb") as log:
        proc = subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=log,
                                stderr=subprocess.STDOUT, preexec_fn=default_sigint)
    deadline = time.monotonic() + 20
    while not master_answers(uri):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"rosmaster did not start: {(home / 'master.log').read_text()[-2000:]}")
        time.sleep(0.1)
    try:
        yield RosMaster(uri, env, home), proc
    finally:
        proc.send_signal(signal.SIGCONT)  # a test may have stopped it
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def ros_master(tmp_path_factory) -> Iterator[RosMaster]:
    """A master for the whole module (`running_master`)."""
    with running_master(tmp_path_factory.mktemp("ros_home")) as (master, _):
        yield master


@pytest.fixture(scope="module")
def ros_node(ros_master):
    """rospy initialised in this process as an anonymous test node on `ros_master`."""
    import rospy

    saved = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_IP")}
    os.environ.update({k: ros_master.env[k] for k in saved})
    rospy.init_node("bridge_test", anonymous=True, disable_signals=True)
    yield rospy
    rospy.signal_shutdown("tests done")
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


class Bridge:
    """`testbed bridge ...` as a subprocess, its output in files (no pipe can fill up)."""

    def __init__(self, master: RosMaster, *args: str, env: dict[str, str] | None = None):
        self.out = master.home / f"bridge-{free_port()}.log"
        self.args = args
        with open(self.out, "wb") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "testbed", "bridge", *args], env=env or master.env,
                                         stdout=log, stderr=subprocess.STDOUT, preexec_fn=default_sigint)

    def output(self) -> str:
        return self.out.read_text(errors="replace")

    def stop(self, timeout: float = 15.0, sig: int = signal.SIGINT) -> int:
        """`sig`, then the exit code (the process is killed if it does not stop in time)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"bridge ignored signal {sig} for {timeout} s:\n{self.output()[-3000:]}") from None


def wait_until(predicate, timeout: float, what: str, poll: float = 0.05):
    """Poll `predicate` until it returns something truthy; fail naming `what` after `timeout`."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)
