"""The ROS 1 bridge's shared parts: finding rospy, reaching the master, the node's lifetime,
and the intent topics every mode publishes.

rospy is imported lazily, here only: ``require_ros()`` first, then everything else. The two
modes live in ``bridges.ros_sim`` (the PyBullet simulation as a ROS node) and
``bridges.ros_live`` (estimators for odometry from a real robot or a bag); ``bridges.ros_watch``
looks at the master while either runs.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
import time
import xmlrpc.client
from typing import Any, Callable, Iterator, Sequence
from urllib.parse import urlparse

import numpy as np

from testbed.errors import InputError
from testbed.files import silence_closed_terminal

NODE_NAME = "testbed_bridge"
OWN_SHUTDOWN = "testbed bridge stopping"  # the reason the bridge gives rospy when it stops itself
NAME_TAKEN = "new node registered with same name"  # the master's reason when another node takes ours
SHUTDOWN_WAIT = 5.0  # s: how long a shutdown rospy began on its own may take to record its reason
STOP_GRACE = 10.0  # s: how long the bridge may take to stop once asked (a master may not answer)
ROS_PACKAGES = (
    "ros-core python3-rospy python3-std-msgs python3-geometry-msgs python3-nav-msgs "
    "python3-sensor-msgs python3-visualization-msgs python3-tf2-msgs python3-rosbag"
)
ROS_MODULES = (
    "rospy", "rosgraph", "std_msgs.msg", "geometry_msgs.msg", "nav_msgs.msg", "sensor_msgs.msg",
    "visualization_msgs.msg", "tf2_msgs.msg", "rosgraph_msgs.msg",
)


class RosMissing(Exception):
    """rospy or a message package cannot be imported; the message says how to install ROS 1."""


def install_hint(problem: str) -> str:
    """One line: what is missing, and how to install ROS 1 from Debian/Ubuntu packages and make
    a venv see it (Debian's own python3: another interpreter does not see its packages)."""
    return (f"the bridge needs ROS 1 (rospy): {problem}; install it with 'sudo apt-get install {ROS_PACKAGES}' "
            "and run testbed from /usr/bin/python3 or a venv made with "
            "'/usr/bin/python3 -m venv --system-site-packages' (docs/ros.md)")


def require_ros() -> None:
    """Import rospy and the message packages the bridge uses; RosMissing if one is absent."""
    for module in ROS_MODULES:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise RosMissing(install_hint(f"cannot import {module} ({exc})")) from None


class TimeoutTransport(xmlrpc.client.Transport):
    """An XML-RPC transport whose connections give up after `timeout` seconds (a master that
    accepts the connection and never answers would hang the call)."""

    def __init__(self, timeout: float):
        super().__init__()
        self.timeout = timeout

    def make_connection(self, host: Any) -> Any:
        """The transport's connection to `host`, with the timeout set."""
        connection = super().make_connection(host)
        connection.timeout = self.timeout
        return connection


def check_master_uri(uri: str) -> None:
    """InputError unless `uri` is an http://HOST[:PORT] address (a malformed one made the URL
    parsers raise in the first getPid)."""
    try:
        parts = urlparse(uri)
        good = parts.scheme == "http" and bool(parts.hostname) and parts.port != 0
    except ValueError:  # a bad IPv6 bracket, a port that is not a number or out of range
        good = False
    if not good or not uri.isprintable() or " " in uri:
        raise InputError(f"ROS master URI (ROS_MASTER_URI or __master:=): expected http://HOST:PORT, got {uri!r}")


def wait_for_master(uri: str, timeout: float) -> None:
    """Return once the master at `uri` answers getPid; InputError after `timeout` seconds."""
    check_master_uri(uri)
    deadline = time.monotonic() + timeout
    problem = "no answer"
    while True:
        remaining = deadline - time.monotonic()
        try:
            proxy = xmlrpc.client.ServerProxy(uri, transport=TimeoutTransport(max(0.1, min(remaining, 1.0))))
            reply: Any = proxy.getPid(f"/{NODE_NAME}")  # the master's [code, status message, pid]
            code, _, _ = reply
            if code == 1:
                return
            problem = f"getPid returned code {code}"
        except (OSError, xmlrpc.client.Error) as exc:
            problem = f"{type(exc).__name__}: {exc}"
        if time.monotonic() >= deadline:
            raise InputError(
                f"ROS master {uri} unreachable after {timeout:g} s ({problem}); start one with "
                "`roscore` or set ROS_MASTER_URI (--master-timeout sets the wait)"
            )
        time.sleep(0.2)


def master_ready(timeout: float, *, sim_time: bool) -> Any:
    """The master at ROS_MASTER_URI once it answers (`wait_for_master`), as a rosgraph.Master;
    with `sim_time`, InputError if some node already publishes ``/clock`` on it."""
    import rosgraph

    uri = rosgraph.get_master_uri()
    wait_for_master(uri, timeout)
    master = rosgraph.Master(f"/{NODE_NAME}", master_uri=uri)
    if sim_time:
        clocks = [nodes for topic, nodes in master.getSystemState()[0] if topic == "/clock"]
        if clocks and clocks[0]:
            raise InputError(f"/clock is already published on this master by {', '.join(clocks[0])} (another "
                             "simulation bridge, or rosbag play --clock): run this bridge on a master of its own")
    return master


@contextlib.contextmanager
def ros_node(ros_args: Sequence[str], *, master_timeout: float, sim_time: bool) -> Iterator[threading.Event]:
    """Init the bridge's node; yield an Event set by SIGINT/SIGTERM (or a rospy shutdown).

    With `sim_time`, ``/use_sim_time`` is set true before the node starts (so the node and
    every node started later follow ``/clock``) and restored to its former state on exit; a
    master where some node already publishes ``/clock`` (another simulation bridge, ``rosbag
    play --clock``) is refused first, since two clocks would fight and the two bridges would
    undo each other's ``/use_sim_time``.
    """
    import rosgraph
    import rospy

    master = master_ready(master_timeout, sim_time=sim_time)
    previous = None
    if sim_time:
        previous = master.getParam("/use_sim_time") if master.hasParam("/use_sim_time") else None
        master.setParam("/use_sim_time", True)
    stop = threading.Event()
    # rospy's calls to the master have no timeout (each log line asks it for a parameter, the
    # shutdown unregisters every topic), so a master that stopped answering would hold the
    # exit for ever: a second signal, or STOP_GRACE seconds after the first, ends the process.
    watchdog: list[threading.Timer] = []

    def give_up(signum: int, why: str) -> None:
        print(f"testbed: {why}; stopped without unregistering from the ROS master", file=sys.stderr, flush=True)
        os._exit(128 + signum)

    def on_signal(signum: int, _frame: Any) -> None:
        if signum == signal.SIGHUP:  # a closed terminal: rospy's log lines there would fail with EIO
            silence_closed_terminal()
        if watchdog:
            give_up(signum, "asked to stop again")
        why = f"the bridge had not stopped {STOP_GRACE:g} s after it was asked to (does the ROS master answer?)"
        watchdog.append(threading.Timer(STOP_GRACE, give_up, args=(signum, why)))
        watchdog[0].daemon = True
        watchdog[0].start()
        stop.set()

    stops = [signal.SIGINT, signal.SIGTERM] + ([signal.SIGHUP] if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN
                                                else [])  # a closed terminal, unless started under nohup
    handlers = {sig: signal.signal(sig, on_signal) for sig in stops}
    reasons: list[str] = []  # why rospy shut down, the first one first
    try:
        rospy.init_node(NODE_NAME, argv=["testbed", *ros_args], disable_signals=True)
        rospy.core.add_preshutdown_hook(reasons.append)
        rospy.on_shutdown(stop.set)
        yield stop
    finally:
        rospy.signal_shutdown(OWN_SHUTDOWN)  # returns at once when rospy is already shutting down:
        # rospy sets `stop` (a client hook) before it calls the pre-shutdown hooks that record
        # why, so wait for those to have run (rospy.core.is_shutdown) before reading `reasons`.
        deadline = time.monotonic() + SHUTDOWN_WAIT
        while not rospy.core.is_shutdown() and time.monotonic() < deadline:
            time.sleep(0.01)
        if sim_time:
            with contextlib.suppress(OSError, rosgraph.MasterException):
                if previous is None:
                    master.deleteParam("/use_sim_time")
                else:
                    master.setParam("/use_sim_time", previous)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        for timer in watchdog:
            timer.cancel()
    if reasons and NAME_TAKEN in reasons[0]:
        raise InputError(f"ROS shut the bridge down: {reasons[0]} (a second bridge on the same master needs "
                         f"its own name, e.g. __name:={NODE_NAME}2)")
    if reasons and reasons[0] != OWN_SHUTDOWN:  # asked to stop, e.g. by `rosnode kill`: a normal end
        print(f"testbed: ROS shut the bridge down: {reasons[0]}", file=sys.stderr)


def publish(publisher: Any, message: Any) -> bool:
    """Publish; False, and nothing raised, when the node is shutting down. rospy closes the
    topics in a pre-shutdown hook, before `rospy.is_shutdown()` turns true, so a subscriber's
    callback still running then (odometry arriving as Ctrl-C stops the bridge) would otherwise
    get "publish() to a closed topic"."""
    import rospy

    try:
        publisher.publish(message)
    except rospy.ROSException:
        if rospy.core.is_shutdown_requested() or rospy.is_shutdown():
            return False
        raise
    return True


class IntentTopics:
    """Run the estimators on each feature step and publish their probabilities.

    Per estimator ``intent/<ros_name>/probabilities`` (Float64MultiArray, dim[0].label = the goal
    names comma-separated) and ``intent/<ros_name>/most_probable`` (String). An estimator that
    raises or returns invalid probabilities is logged by name and dropped; the others go on.
    """

    def __init__(self, estimators: dict[str, Any], goals: Sequence[str], context: Any):
        import rospy
        from std_msgs.msg import Float64MultiArray, String

        from bridges.ros_names import intent_namespaces

        self.goals = list(goals)
        self.context = context
        self.estimators = dict(estimators)
        self.publishers: dict[str, tuple[Any, Any]] = {}
        for name, space in intent_namespaces(list(estimators)).items():
            probabilities = rospy.Publisher(f"{space}/probabilities", Float64MultiArray, queue_size=10)
            self.publishers[name] = (probabilities, rospy.Publisher(f"{space}/most_probable", String, queue_size=10))
            where = probabilities.resolved_name.rsplit("/", 1)[0]  # under __ns:=, and remapped, as it is
            rospy.loginfo("estimator %s -> %s/{probabilities,most_probable}", name, where)
        self.reset()

    def reset(self) -> None:
        """Start every estimator afresh (at start, and when time goes backwards)."""
        from testbed.plugins import EstimatorFailure, run_reset

        for name in list(self.estimators):
            try:
                run_reset(name, self.estimators[name], self.goals, self.context)
            except EstimatorFailure as exc:
                self._drop(name, exc)

    def update(self, step: Any) -> dict[str, np.ndarray]:
        """Update every live estimator with `step`, publish, and return the probabilities."""
        from bridges.ros_messages import most_probable, probabilities
        from testbed.plugins import EstimatorFailure, run_update

        out: dict[str, np.ndarray] = {}
        for name in list(self.estimators):
            try:
                probs = run_update(name, self.estimators[name], step)
            except EstimatorFailure as exc:
                self._drop(name, exc)
                continue
            probs_pub, best_pub = self.publishers[name]
            if not (publish(probs_pub, probabilities(self.goals, probs))
                    and publish(best_pub, most_probable(self.goals, probs))):
                break
            out[name] = probs
        return out

    def _drop(self, name: str, exc: Exception) -> None:
        import rospy

        rospy.logerr("%s; it is dropped, the other estimators go on", exc)
        self.estimators.pop(name)


def make_estimators(names: Sequence[str], world: Any, model_path: str | None = None,
                    params: dict[str, dict] | None = None, before_prepare: Callable[[], Any] | None = None
                    ) -> dict[str, Any]:
    """Build the named estimators, with their `params` if any, and prepare them for `world`
    (None: no world), learned ones from `model_path` when given. `before_prepare` is called
    in between: the bridges check the ROS master there, since preparing can train a model for
    minutes (an error `prepare` would find at once then waits for the master, the price)."""
    from bridges.ros_names import intent_namespaces
    from testbed.plugins import check_model_options, make_estimator, run_prepare

    intent_namespaces(list(names))  # reject names that clash as ROS topics before any work
    estimators = {name: make_estimator(name, **(params or {}).get(name, {})) for name in names}
    check_model_options(estimators, model_path)
    if before_prepare is not None:
        before_prepare()
    for name, estimator in estimators.items():
        run_prepare(name, estimator, world, model_path=model_path)
    return estimators


def check_first_reset(estimators: dict[str, Any], goals: Sequence[str], context: Any) -> None:
    """Reset each estimator once before the node starts, so that bad input found only once the
    goals are known (a model file trained for other goals) is a one-line error before anything
    registers on the master. Other failures are left to IntentTopics, which logs and drops."""
    from testbed.plugins import EstimatorFailure, run_reset

    for name, estimator in estimators.items():
        try:
            run_reset(name, estimator, list(goals), context)
        except EstimatorFailure:
            continue


class RateGate:
    """Which message times get an update at a rate of message time: updates keep to a grid of
    the period, so stamps that jitter (a message due at t stamped t - 1 ms) skip no period; a
    tenth of a period early counts. After a gap the grid starts again from the message; time going
    back more than a period (and a tenth) behind the last update restarts it, less is skipped as
    a message out of order. `next_ns` puts the first update on a grid of its own (None: at the
    first message); `early_ns` is how early a message may come (None: a tenth of the period)."""

    def __init__(self, period_ns: int, next_ns: int | None = None, early_ns: int | None = None):
        self.period_ns = period_ns
        self.next_ns = next_ns
        self.early_ns = period_ns // 10 if early_ns is None else early_ns

    def last_update_ns(self) -> int | None:
        """The grid time of the last update (its message time to within `early_ns`); before
        the first, None, or one period before `next_ns` for a gate made with one."""
        return None if self.next_ns is None else self.next_ns - self.period_ns

    def admit(self, ns: int) -> bool | str:
        """True to update at `ns`, False to skip it, "restart" (also an update) when time went back."""
        early = self.early_ns
        # the first, or more than a period behind the last update (at next_ns - period): time went back
        if self.next_ns is None or ns < self.next_ns - 2 * self.period_ns - early:
            restart = self.next_ns is not None
            self.next_ns = ns + self.period_ns
            return "restart" if restart else True
        if ns < self.next_ns - early:
            return False
        gap = ns >= self.next_ns + self.period_ns  # the grid starts again from this message
        self.next_ns = (ns if gap else self.next_ns) + self.period_ns
        return True
