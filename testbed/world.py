"""World files: load, validate and look up the YAML worlds (see docs/worlds.md)."""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import yaml

from testbed.errors import InputError
from testbed.readonly import ReadOnlyDict
from testbed.values import MAX_MAGNITUDE, finite_number, in_range, show_value, shown

if TYPE_CHECKING:
    import numpy as np

TOP_LEVEL_FIELDS = {"name", "description", "arena", "obstacles", "goals", "start", "task"}
# A world's name is part of file names (bags, cached maps and models): no path separators,
# no leading dot, nothing a file system could refuse.
# not starting with "." (hidden files) or "-" (a bag named -rf-p1-s0-000.bag reads as options)
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,63}")
NAME_RULE = "up to 64 letters, digits, '-', '_' or '.', not starting with '.' or '-'"
# The maps (0.05 m cells) take about 2 KB of memory per cell to build: an 80 m x 80 m arena
# (2.6 million cells) 5.5 GB, the largest packaged world (22 m x 18 m) 0.34 GB.
MAX_ARENA_SIDE = 80.0
MIN_ARENA_SIDE = 1.0  # the Husky is 0.99 m x 0.67 m; a single row of cells has no gradient for the operators
# An obstacle's sizes, radius and height (m) and a URDF's scale: far beyond any room, and small
# enough for the drawing and the physics (a radius of 1e20 m held `testbed show` for ever).
MAX_OBSTACLE_SIZE = 1000.0
MAX_YAML_BYTES = 16 * 2**20  # a world or goals file: the packaged ones are a few KB


@dataclass(frozen=True)
class Box:
    """An axis-aligned-then-rotated box obstacle: centre [x, y], size [sx, sy], yaw, height."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0
    height: float = 1.0


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder obstacle."""

    center: tuple[float, float]
    radius: float
    height: float = 1.0


@dataclass(frozen=True)
class UrdfObstacle:
    """A URDF model placed at pose [x, y, yaw]; its footprint comes from its collision AABB."""

    path: str
    pose: tuple[float, float, float]
    scale: float = 1.0


Obstacle = Box | Cylinder | UrdfObstacle


REACH_RADIUS = 0.7
"""A goal counts as reached (m): a task moves on from it there, and a trial ends at its last."""


@dataclass(frozen=True)
class Task:
    """The operator's task: the intended goals in order and when the intent moves on.

    `goals` is a tuple of goal names, or empty with `random` > 0 for a random ordered tuple of
    that many distinct goals. `switch` is "reach" (move on when the goal is reached) or a
    fraction in (0, 1): move on once that fraction of the path to the current goal is covered.
    """

    goals: tuple[str, ...] = ()
    random: int = 0
    switch: str | float = "reach"


@dataclass(frozen=True)
class Start:
    """Start pose [x, y, yaw] and uniform +- jitter on each component."""

    pose: tuple[float, float, float]
    jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class World:
    """A validated world: arena, obstacles, ordered goals, start pose and task."""

    name: str
    description: str
    arena_min: tuple[float, float]
    arena_max: tuple[float, float]
    walls: bool
    obstacles: tuple[Obstacle, ...]
    goals: dict[str, tuple[float, float]]
    start: Start
    task: Task
    source: str = ""
    digest: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        # Read-only: one World is handed to every estimator's prepare and context, and trains models.
        object.__setattr__(self, "goals", ReadOnlyDict(self.goals))

    @property
    def goal_names(self) -> list[str]:
        """The goal names, in goal order."""
        return list(self.goals)

    @property
    def where(self) -> str:
        """What an error about this world names: its file, or its name when it was built in memory."""
        return self.source or self.name

    @property
    def goal_array(self) -> "np.ndarray":
        """The goal positions (n_goals, 2), in goal order."""
        import numpy as np

        return np.array([self.goals[g] for g in self.goals], dtype=float)

    def summary(self) -> dict[str, Any]:
        """Name, description and goals, as `testbed worlds --json` prints them."""
        return {
            "name": self.name,
            "description": self.description,
            "goals": {k: list(v) for k, v in self.goals.items()},
        }


class _Fields:
    """Validation helpers that name the file and the field in every error."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str) -> InputError:
        return InputError(f"{self.source}: {where}: {problem}")

    def mapping(self, value: Any, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a mapping, got {show_value(value)}")
        return value

    def number(self, value: Any, where: str, *, positive: bool = False) -> float:
        if not finite_number(value):
            raise self.fail(where, f"expected a finite number, got {show_value(value)}{_text_number_hint([value])}")
        if positive and value <= 0:
            raise self.fail(where, f"expected a positive number, got {show_value(value)}")
        return float(value)

    def size(self, value: Any, where: str) -> float:
        """A positive number up to MAX_OBSTACLE_SIZE."""
        number = self.number(value, where, positive=True)
        if number > MAX_OBSTACLE_SIZE:
            raise self.fail(where, f"expected at most {MAX_OBSTACLE_SIZE:g}, got {show_value(value)}")
        return number

    def vector(self, value: Any, where: str, n: int, names: str) -> tuple[float, ...]:
        ok = isinstance(value, (list, tuple)) and len(value) == n and all(finite_number(v) for v in value)
        if not ok:
            hint = _text_number_hint(value) if isinstance(value, (list, tuple)) else ""
            raise self.fail(where, f"expected [{names}] numbers, got {show_value(value)}{hint}")
        return tuple(float(v) for v in value)

    def angle(self, value: float, where: str) -> float:
        """An angle in radians: at most 2 pi either way (a larger one is degrees, by mistake)."""
        if abs(value) > 2 * math.pi:
            raise self.fail(where, f"expected radians, at most 2 pi either way, got {value:g} (degrees? {value:g} "
                                   f"degrees is {math.radians(value):.4g} rad)")
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(where, f"expected a non-empty string, got {show_value(value)}")
        return value

    def only(self, value: dict, where: str, allowed: set[str]) -> None:
        for key in value:
            if key not in allowed:
                prefix = f"{where}." if where else ""
                raise self.fail(f"{prefix}{_key(key)}", f"unknown field (expected one of {', '.join(sorted(allowed))})")


# m: how far a goal may be from where it is expected (a feature log's goal positions, found
# from its poses, or a model's, against the world's) and still count as the same place
GOAL_TOLERANCE = 0.05


def misplaced_goal(expected: Mapping[str, tuple[float, float]],
                   found: Mapping[str, tuple[float, float]]) -> str | None:
    """The first goal of `found` farther than GOAL_TOLERANCE from its place in `expected`, or None."""
    for goal, (x, y) in found.items():
        ex, ey = expected[goal]
        if math.hypot(x - ex, y - ey) > GOAL_TOLERANCE:
            return goal
    return None


# YAML 1.1 reads a number with an exponent as a float only with a decimal point and a signed
# exponent (6.0e+0); 6e0, 6.0e0 and 6e+0 stay text, though Python and JSON read them as numbers.
EXPONENT_AS_TEXT = re.compile(r"[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")


def _text_number_hint(values: Any) -> str:
    """A hint when YAML read a number with an exponent as text (see EXPONENT_AS_TEXT)."""
    for v in values:
        if isinstance(v, str) and EXPONENT_AS_TEXT.fullmatch(v):
            return (f" (YAML reads {v} as text: give it a decimal point and a signed exponent, e.g. 6.0e+0,"
                    " or write it as a plain number)")
    return ""


BOOLEAN_HINT = " (yes, no, on and off are booleans in YAML 1.1: quote a name, e.g. \"no\")"


def _key(key: Any) -> str:
    """A mapping key as part of a field path: plain words as they are, anything else quoted."""
    return key if isinstance(key, str) and re.fullmatch(r"[A-Za-z0-9_-]{1,40}", key) else show_value(key, 40)


def parse_world(document: Any, source: str) -> World:
    """Validate a parsed YAML document and build a World; raise InputError naming the field."""
    f = _Fields(source)
    doc = f.mapping(document, "document")
    f.only(doc, "", TOP_LEVEL_FIELDS)
    for required in ("name", "arena", "goals", "start"):
        if required not in doc:
            raise f.fail(required, "missing required field")
    name = f.text(doc["name"], "name")
    if not NAME_PATTERN.fullmatch(name):
        raise f.fail("name", f"expected {NAME_RULE}, got {show_value(name)}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise f.fail("description", f"expected a string, got {show_value(description)}")

    arena = f.mapping(doc["arena"], "arena")
    f.only(arena, "arena", {"min", "max", "walls"})
    for key in ("min", "max"):
        if key not in arena:
            raise f.fail(f"arena.{key}", "missing required field")
    amin = f.vector(arena["min"], "arena.min", 2, "x, y")
    amax = f.vector(arena["max"], "arena.max", 2, "x, y")
    if not (amax[0] > amin[0] and amax[1] > amin[1]):
        raise f.fail("arena", f"max {list(amax)} must exceed min {list(amin)} in x and y")
    size = (amax[0] - amin[0], amax[1] - amin[1])
    if min(size) < MIN_ARENA_SIDE:
        raise f.fail("arena", f"{size[0]:.10g} m x {size[1]:.10g} m is smaller than the {MIN_ARENA_SIDE:g} m per side "
                              "an arena needs (the Husky is 0.99 m long)")
    if max(size) > MAX_ARENA_SIDE:
        raise f.fail("arena", f"{size[0]:.10g} m x {size[1]:.10g} m is larger than the {MAX_ARENA_SIDE:g} m per side "
                              "an arena may have")
    walls = arena.get("walls", True)
    if not isinstance(walls, bool):
        raise f.fail("arena.walls", f"expected true or false, got {show_value(walls)}")

    obstacles = tuple(_parse_obstacle(f, o, f"obstacles[{i}]", source) for i, o in enumerate(_list(f, doc.get("obstacles", []), "obstacles")))

    goals = parse_goals(doc["goals"], f.source)
    for key, xy in goals.items():
        _inside(f, xy, amin, amax, f"goals.{key}")

    start_doc = f.mapping(doc["start"], "start")
    f.only(start_doc, "start", {"pose", "jitter"})
    if "pose" not in start_doc:
        raise f.fail("start.pose", "missing required field")
    pose = f.vector(start_doc["pose"], "start.pose", 3, "x, y, yaw")
    f.angle(pose[2], "start.pose.yaw")
    _inside(f, pose[:2], amin, amax, "start.pose")
    jitter = f.vector(start_doc.get("jitter", [0, 0, 0]), "start.jitter", 3, "dx, dy, dyaw")
    f.angle(jitter[2], "start.jitter.dyaw")
    if any(j < 0 for j in jitter):
        raise f.fail("start.jitter", f"expected non-negative ranges, got {list(jitter)}")
    size = (amax[0] - amin[0], amax[1] - amin[1])
    if jitter[0] > size[0] or jitter[1] > size[1]:  # wider draws would all land outside the arena
        raise f.fail("start.jitter", f"expected dx, dy up to the arena's {size[0]:.10g} m x {size[1]:.10g} m, "
                                     f"got {list(jitter[:2])}")

    task = _parse_task(f, doc.get("task", {"random": 1}), goals)
    # The URDF files' contents are part of the world: the same YAML with another block.urdf
    # is another world (cached maps and models are keyed by the digest). Their paths as written
    # are in the document; where the file was found (which depends on how the world's path was
    # typed, or where it is installed) is not.
    text = yaml.safe_dump(document, sort_keys=True) + "".join(
        f"\nurdf {file_sha256(o.path)}" for o in obstacles if isinstance(o, UrdfObstacle))
    return World(
        name=name,
        description=description.strip(),
        arena_min=amin,  # type: ignore[arg-type]
        arena_max=amax,  # type: ignore[arg-type]
        walls=walls,
        obstacles=obstacles,
        goals=goals,
        start=Start(pose, jitter),  # type: ignore[arg-type]
        task=task,
        source=source,
        digest=hashlib.sha256(text.encode()).hexdigest()[:16],
    )


def urdf_file(path: str) -> Path | None:
    """The URDF file PyBullet will load for `path`: as given, or in pybullet_data (where it looks
    too); None when neither is a file (a folder or a missing file, which PyBullet cannot load)."""
    import pybullet_data

    for candidate in (Path(path), Path(pybullet_data.getDataPath()) / path):
        if candidate.is_file():
            return candidate
    return None


def file_sha256(path: str) -> str:
    """The SHA-256 of a URDF file (see `urdf_file`); "missing" when there is none (loading it
    will then say so)."""
    found = urdf_file(path)
    return hashlib.sha256(found.read_bytes()).hexdigest() if found else "missing"


def _list(f: _Fields, value: Any, where: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise f.fail(where, f"expected a list, got {show_value(value)}")
    return value


def _inside(f: _Fields, xy: tuple[float, ...], amin: tuple, amax: tuple, where: str) -> None:
    """The point lies in the arena: min <= x, y < max (the maps' cells cover [min, max), so a
    point on an upper edge would lie in no cell)."""
    if not (amin[0] <= xy[0] < amax[0] and amin[1] <= xy[1] < amax[1]):
        on_edge = ((xy[0] == amax[0] and amin[1] <= xy[1] <= amax[1])
                   or (xy[1] == amax[1] and amin[0] <= xy[0] <= amax[0]))
        edge = " (on its upper edge, which lies outside it)" if on_edge else ""
        raise f.fail(where, f"{list(xy[:2])} lies outside the arena {list(amin)}..{list(amax)}{edge}")


def _parse_obstacle(f: _Fields, value: Any, where: str, source: str) -> Obstacle:
    o = f.mapping(value, where)
    kind = o.get("type")
    if kind == "box":
        f.only(o, where, {"type", "center", "size", "yaw", "height"})
        size = f.vector(o.get("size"), f"{where}.size", 2, "sx, sy")
        if min(size) <= 0:
            raise f.fail(f"{where}.size", f"expected positive sizes, got {list(size)}")
        if max(size) > MAX_OBSTACLE_SIZE:
            raise f.fail(f"{where}.size", f"expected sizes of at most {MAX_OBSTACLE_SIZE:g} m, got {list(size)}")
        return Box(
            center=f.vector(o.get("center"), f"{where}.center", 2, "x, y"),  # type: ignore[arg-type]
            size=size,  # type: ignore[arg-type]
            yaw=f.angle(f.number(o.get("yaw", 0.0), f"{where}.yaw"), f"{where}.yaw"),
            height=f.size(o.get("height", 1.0), f"{where}.height"),
        )
    if kind == "cylinder":
        f.only(o, where, {"type", "center", "radius", "height"})
        return Cylinder(
            center=f.vector(o.get("center"), f"{where}.center", 2, "x, y"),  # type: ignore[arg-type]
            radius=f.size(o.get("radius"), f"{where}.radius"),
            height=f.size(o.get("height", 1.0), f"{where}.height"),
        )
    if kind == "urdf":
        f.only(o, where, {"type", "path", "pose", "scale"})
        path = f.text(o.get("path"), f"{where}.path")
        if "\x00" in path:
            raise f.fail(f"{where}.path", f"expected a file path, got {show_value(path)}")
        if source and not Path(path).is_absolute() and (Path(source).parent / path).exists():
            path = str(Path(source).parent / path)
        pose = f.vector(o.get("pose"), f"{where}.pose", 3, "x, y, yaw")
        f.angle(pose[2], f"{where}.pose.yaw")
        return UrdfObstacle(
            path=path,
            pose=pose,  # type: ignore[arg-type]
            scale=f.size(o.get("scale", 1.0), f"{where}.scale"),
        )
    raise f.fail(f"{where}.type", f"expected box, cylinder or urdf, got {show_value(kind)}")


def _parse_task(f: _Fields, value: Any, goals: dict) -> Task:
    t = f.mapping(value, "task")
    f.only(t, "task", {"goals", "random", "switch"})
    switch = t.get("switch", "reach")
    if switch != "reach":
        s = f.number(switch, "task.switch") if not isinstance(switch, str) else None
        if s is None or not 0.0 < s < 1.0:
            raise f.fail("task.switch", f"expected 'reach' or a fraction in (0, 1), got {show_value(switch)}")
        switch = s
    if "goals" in t and "random" in t:
        raise f.fail("task", "give either goals or random, not both")
    if "goals" in t:
        names = t["goals"]
        if not isinstance(names, list) or not names:
            raise f.fail("task.goals", f"expected a non-empty list of goal names, got {show_value(names)}")
        for i, g in enumerate(names):
            if not isinstance(g, str) or g not in goals:
                hint = BOOLEAN_HINT if isinstance(g, bool) else ""
                raise f.fail(f"task.goals[{i}]", f"unknown goal {show_value(g)} (goals are {', '.join(goals)}){hint}")
            if i and g == names[i - 1]:
                raise f.fail(f"task.goals[{i}]", f"{g} again right after {g}, which is reached already")
        return Task(goals=tuple(names), switch=switch)
    count = t.get("random", 1)
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(goals):
        raise f.fail("task.random", f"expected a whole number from 1 to {len(goals)}, got {show_value(count)}")
    return Task(random=count, switch=switch)


def parse_goals(value: Any, source: str) -> dict[str, tuple[float, float]]:
    """A `goals` mapping (a world's, or a goals file's): at least two goals, identifier names,
    finite [x, y] each within MAX_MAGNITUDE; InputError naming `source` and the field."""
    f = _Fields(source)
    goals_doc = f.mapping(value, "goals")
    if len(goals_doc) < 2:
        raise f.fail("goals", f"expected at least 2 goals, got {len(goals_doc)}")
    goals: dict[str, tuple[float, float]] = {}
    for key, xy in goals_doc.items():
        if isinstance(key, bool):  # YAML 1.1 reads yes, no, on and off (and true, false) so
            raise f.fail("goals", f"a goal name YAML reads as {str(key).lower()}{BOOLEAN_HINT}")
        if not isinstance(key, str) or not key.isidentifier():
            raise f.fail(f"goals.{_key(key)}", "goal names must be short identifiers such as a, b, c")
        goals[key] = f.vector(xy, f"goals.{key}", 2, "x, y")  # type: ignore[assignment]
        if not all(map(in_range, goals[key])):  # a goals file's: a world's lie in its arena
            raise f.fail(f"goals.{key}", f"{list(goals[key])} is beyond ±{MAX_MAGNITUDE:g} m, no robot's goal")
        same = [other for other, there in goals.items() if other != key and there == goals[key]]
        if same:  # no motion could tell the two apart
            raise f.fail(f"goals.{key}", f"{list(goals[key])} is goal {same[0]}'s position too")
    return goals


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last one
    silently: a second `a:` under `goals` would replace the first goal), and that reports a
    value its tag cannot read (a date 2001-13-01, an integer of more than 4300 digits) at its line,
    where PyYAML raises a bare ValueError."""

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep=deep)
        except ValueError as exc:
            kind = node.tag.rsplit(":", 1)[-1]
            reason = str(exc).split(";")[0].split(":")[0]
            raise yaml.constructor.ConstructorError(None, None, f"cannot read {show_value(node.value, 40)} as "
                                                    f"{kind} ({reason})", node.start_mark) from None

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class says so
                break
            if duplicate:
                hint = BOOLEAN_HINT if isinstance(key, bool) else ""
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {shown(key)}{hint}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml(path: str | Path, what: str) -> Any:
    """The document of a YAML file (`what` it is, for the message); InputError naming the file
    when it cannot be read or is not YAML (nested too deeply included)."""
    from testbed.files import read_input

    path = Path(path)
    try:
        text = read_input(path, what, MAX_YAML_BYTES).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: cannot read {what} ({exc.__class__.__name__}: {exc})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:
        raise InputError(f"{path}: document: invalid YAML (nested too deeply)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "document"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"{path}: {where}: invalid YAML ({problem})") from None


def load_world_file(path: str | Path) -> World:
    """Read and validate one YAML world file."""
    return parse_world(read_yaml(path, "world file"), str(path))



def packaged_world_files() -> dict[str, Path]:
    """The world files shipped in the `worlds` package, by file stem. The package is found
    beside this one (installed or editable), not by importing `worlds`: with an editable
    install, a folder named worlds in the current directory would be imported instead."""
    root = Path(__file__).resolve().parent.parent / "worlds"
    return {p.stem: p for p in sorted(root.iterdir()) if p.name.endswith(".yaml")}


def world_files() -> dict[str, Path]:
    """Every known world file by name: the packaged ones plus those plugins register."""
    from testbed import plugins

    found = packaged_world_files()
    found.update(plugins.registered_worlds())
    return found


def as_world(world: World | str | os.PathLike) -> World:
    """`world` itself, or the world a name or path loads (`load_world`): what every stage that
    takes a world accepts from Python."""
    if isinstance(world, World):
        return world
    if isinstance(world, (str, os.PathLike)):
        return load_world(os.fspath(world))
    raise InputError(f"world: expected a World, a world name or a file path, got {type(world).__name__}")


def load_world(name_or_path: str | Path) -> World:
    """Load a world by packaged/plugin name or by path to a YAML file."""
    text = str(name_or_path)
    if not text or "\x00" in text:  # "" would be the current folder
        raise InputError(f"--world: expected a world name or file path, got {text!r}")
    # not a folder: `record --world scenario1 --out scenario1` makes one of that name (a pipe,
    # --world <(...), is read as a file)
    if text.endswith((".yaml", ".yml")) or (Path(text).exists() and not Path(text).is_dir()):
        return load_world_file(text)
    known = world_files()
    if text not in known:
        from testbed.plugins import failed_plugins_note

        raise InputError(f"--world: unknown world {text!r} (known worlds: {', '.join(sorted(known))}{failed_plugins_note()})")
    world = load_world_file(known[text])
    if world.name != text:
        raise InputError(f"{known[text]}: name: {world.name!r}, but the file is registered as world {text!r}")
    return world
