"""ROS names for the bridge's intent topics, and the goal-name label of a probabilities array.

Pure functions, no ROS import: estimator names such as ``min-angle`` are not valid ROS graph
names (``[A-Za-z][A-Za-z0-9_]*`` per path segment), so they are mapped to ``min_angle``.
"""

from __future__ import annotations

import re

from testbed.errors import InputError

_INVALID = re.compile(r"[^A-Za-z0-9_]")
# A legal ROS graph name (rosgraph.names.is_legal_name): a letter, "/" or "~" first, then
# letters, digits, "_" and "/", never "//".
_GRAPH_NAME = re.compile(r"[~/A-Za-z][A-Za-z0-9_/]*")


_BASE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
# A tf frame id as tf2 takes it: no leading "/" (tf2 refuses it), no spaces, no empty part.
_FRAME_ID = re.compile(r"[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*")


def check_remapping(arg: str) -> None:
    """InputError naming `arg` unless it is a ROS remapping rospy can apply: NAME:=NAME with
    both legal names, `__name:=` a base name, `__ns:=` a namespace (other `__` keys, such as
    `__master` or `__ip`, are rospy's own and passed on)."""
    key, _, value = arg.partition(":=")
    if key == "__name":
        if not _BASE_NAME.fullmatch(value):
            raise InputError(f"{arg}: {value!r} is not a ROS node name (a letter first, then letters, digits and '_')")
    elif key == "__ns":
        check_namespace(arg, value)
    elif not key.startswith("__"):
        for name in (key, value):
            check_topic(arg, name)


def check_namespace(where: str, namespace: str) -> None:
    """InputError naming `where` unless rospy can put the node in `namespace` (`__ns:=` or
    ROS_NAMESPACE): empty or "/", or a topic name that is not private ("~")."""
    if namespace not in ("", "/"):
        if namespace.startswith("~"):
            raise InputError(f"{where}: {namespace!r} is not a ROS namespace (a private name, '~' first)")
        check_topic(where, namespace.removesuffix("/"))


def check_frame(option: str, frame: str) -> str:
    """`frame` if tf2 takes it as a frame id; else InputError naming `option`."""
    if not _FRAME_ID.fullmatch(frame):
        raise InputError(f"{option}: {frame!r} is not a tf frame id (letters, digits, '_', '.', '-' and '/' between "
                         "parts, no leading '/': e.g. map or robot1/odom)")
    return frame


def check_topic(option: str, name: str) -> str:
    """`name` if it is a legal ROS topic name; else InputError naming `option`."""
    if not _GRAPH_NAME.fullmatch(name) or "//" in name or name.endswith("/") or name == "~":
        raise InputError(f"{option}: {name!r} is not a ROS topic name (a letter, '/' or '~' first, then "
                         "letters, digits, '_' and '/', not ending in '/')")
    return name


def ros_name(estimator: str) -> str:
    """A valid ROS name segment for an estimator name: invalid characters become ``_``.

    A name that does not start with a letter gets an ``e_`` prefix (``2x`` -> ``e_2x``).
    """
    name = _INVALID.sub("_", estimator)
    return name if name[:1].isalpha() else f"e_{name}"


def intent_namespaces(estimators: list[str]) -> dict[str, str]:
    """Map each estimator name to its topic namespace ``intent/<ros_name>``; reject clashes."""
    spaces: dict[str, str] = {}
    owner: dict[str, str] = {}
    for estimator in estimators:
        space = f"intent/{ros_name(estimator)}"
        if space in owner and owner[space] != estimator:
            raise InputError(
                f"--estimator: {estimator!r} and {owner[space]!r} map to the same ROS topic /{space}"
            )
        if space in owner:
            raise InputError(f"--estimator: {estimator!r} given twice")
        owner[space] = estimator
        spaces[estimator] = space
    return spaces


def goals_label(goal_names: list[str]) -> str:
    """The layout label of a probabilities array: the goal names in order, comma-separated."""
    return ",".join(goal_names)
