"""Watching the ROS master while the bridge runs, for what rospy only writes to its log file.

A publisher whose type is not a subscriber's is refused by rospy at the connection, logged in
``$ROS_LOG_DIR`` alone, so the bridge would wait for ever on a topic that carries messages. A
master that stops answering, or restarts and no longer knows the node (rospy does not register
again; roscpp does), leaves the bridge running with the connections it has but out of reach of
every node started later. The watch says so on stderr, once each.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import xmlrpc.client
from typing import Any, Sequence

from bridges.ros import TimeoutTransport

PERIOD = 2.0  # s between two looks at the master
CALL_TIMEOUT = 2.0  # s: a master that takes longer has not answered this look
SILENT_LOOKS = 3  # looks in a row without an answer before the master counts as gone (about 10 s)


class MasterWatch:
    """Every `PERIOD` s: the publishers on the subscribed topics, and whether the master knows the node."""

    def __init__(self, uri: str, node: str, subscribers: Sequence[Any]):
        self.uri = uri
        self.node = node
        self.expected = {sub.resolved_name: sub.type for sub in subscribers}
        self.warned_types: set[tuple[str, str]] = set()
        self.seen = False  # the master has listed the node (it registers as it starts)
        self.unanswered = 0  # looks in a row the master did not answer
        self.state = "ok"  # or "silent" (the master does not answer), "unknown" (it does not know the node)

    def look(self) -> None:
        """One look at the master; warns of what is newly wrong, and says when the master is back."""
        proxy = xmlrpc.client.ServerProxy(self.uri, transport=TimeoutTransport(CALL_TIMEOUT))
        try:
            node: Any = proxy.lookupNode(self.node, self.node)  # the master's [code, status message, value]
            known = node[0] == 1
            topics: Any = proxy.getPublishedTopics(self.node, "") if known else [1, "", []]
            published = [(str(topic), str(msg_type)) for topic, msg_type in topics[2]]
        except Exception as exc:  # noqa: BLE001 - whatever a master that is gone, or is no master, gives
            self.unanswered += 1
            if self.unanswered >= SILENT_LOOKS:
                self._now("silent", f"the ROS master at {self.uri} stopped answering ({type(exc).__name__}: {exc}); "
                                    "the bridge goes on with the connections it has, and nodes started now cannot "
                                    "find it")
            return
        self.unanswered = 0
        if known or not self.seen:
            self.seen = self.seen or known
            self._now("ok", f"the ROS master at {self.uri} answers again" if self.state == "silent" else "")
        else:
            self._now("unknown", f"the ROS master at {self.uri} no longer knows this node (it was restarted, and "
                                 "rospy does not register again): nodes started now cannot find the bridge; restart it")
        for topic, msg_type in published:
            wanted = self.expected.get(topic)
            if wanted and msg_type != wanted and (topic, msg_type) not in self.warned_types:
                self.warned_types.add((topic, msg_type))
                print(f"testbed: {topic}: published as {msg_type}, but the bridge takes {wanted} there: rospy "
                      "refuses those publishers, so none of their messages arrive", file=sys.stderr, flush=True)

    def _now(self, state: str, warning: str = "") -> None:
        """Move to `state`, saying `warning` if that is a change."""
        if state != self.state and warning:
            print(f"testbed: {warning}", file=sys.stderr, flush=True)
        self.state = state


def watch_master(subscribers: Sequence[Any], stop: threading.Event) -> MasterWatch:
    """A `MasterWatch` of this node's `subscribers`, looking every `PERIOD` s in a daemon thread
    until `stop` is set."""
    import rosgraph
    import rospy

    watch = MasterWatch(rosgraph.get_master_uri(), rospy.get_name(), subscribers)

    def loop() -> None:
        while not stop.wait(PERIOD):
            with contextlib.suppress(OSError):  # stderr gone with a closed terminal: nobody to tell
                watch.look()

    threading.Thread(target=loop, name="testbed-master-watch", daemon=True).start()
    return watch
