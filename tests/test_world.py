"""World loader: packaged worlds load, bad files give one-line errors naming file and field
(through the CLI: exit 2, no traceback), and random documents only ever raise InputError."""

from __future__ import annotations

import copy
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from testbed.errors import InputError
from testbed.world import Box, Cylinder, load_world, load_world_file, packaged_world_files, parse_world

VALID = {
    "name": "tiny",
    "description": "A test world.",
    "arena": {"min": [0, 0], "max": [10, 8], "walls": True},
    "obstacles": [
        {"type": "box", "center": [5, 4], "size": [1, 2], "yaw": 0.3},
        {"type": "cylinder", "center": [2, 6], "radius": 0.5},
    ],
    "goals": {"a": [8, 6], "b": [8, 2]},
    "start": {"pose": [1, 1, 0], "jitter": [0.5, 0.5, 0.1]},
    "task": {"goals": ["b", "a"], "switch": 0.5},
}


def test_every_packaged_world_loads():
    names = set(packaged_world_files())
    assert {"scenario1", "scenario2", "scenario3", "scenario4", "training1", "training2", "training3"} <= names
    for name in names:
        world = load_world(name)
        assert world.name == name
        assert len(world.goals) >= 2 and world.digest


def test_goals_are_a_read_only_dict_that_still_serialises():
    """What every estimator is handed cannot be changed, and is still a dict: JSON, pickle,
    deep copies and dataclasses.asdict take the world, its maps, a context and a reset BOIR
    (a mapping proxy refused every one)."""
    import dataclasses
    import json
    import pickle

    from testbed.estimator import Context
    from testbed.maps import maps_for
    from testbed.plugins import make_estimator

    world = load_world("scenario1")
    maps = maps_for(world)
    context = Context(positions=world.goals, world=world, maps=maps)
    boir = make_estimator("boir")
    boir.reset(world.goal_names, context)
    for goals in (world.goals, maps.goals, context.positions):
        assert isinstance(goals, dict) and json.loads(json.dumps(goals)) == {"a": [24.44, 12.73], "b": [29.08, 12.85],
                                                                           "c": [33.76, 12.6]}
        with pytest.raises(TypeError, match="'ReadOnlyDict' object cannot be changed"):
            goals["d"] = (0.0, 0.0)
        with pytest.raises(TypeError):
            goals.clear()
        with pytest.raises(TypeError):  # dict.__init__ again would add the items
            goals.__init__({"z": (0.0, 0.0)})
        assert dict(goals) == goals and type(goals.copy()) is dict
    for thing in (world, maps, context, boir):
        for again in (pickle.loads(pickle.dumps(thing)), copy.deepcopy(thing)):
            assert type(again) is type(thing)
    assert pickle.loads(pickle.dumps(world)) == world and type(pickle.loads(pickle.dumps(world)).goals).__name__ == "ReadOnlyDict"
    assert dataclasses.asdict(world)["goals"] == world.goals


def test_scenario_coordinates_are_the_original_ones():
    s2 = load_world("scenario2")
    assert s2.goals == {"a": (4.60, -13.30), "b": (6.87, -9.14), "c": (4.70, -4.81)}
    assert s2.start.pose == (15.2, -9.2, 3.05)
    assert s2.task.goals == ("c",)
    s3 = load_world("scenario3")
    assert list(s3.goals) == ["a", "b", "c"] and s3.task.goals == ("a", "b", "c")
    assert load_world("scenario1").task.switch == 0.5
    s4 = load_world("scenario4")
    assert s4.task.random == 2 and s4.task.switch == "reach" and len(s4.goals) == 5


def test_valid_document_round_trip(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(VALID))
    w = load_world(str(path))
    assert w.goals == {"a": (8.0, 6.0), "b": (8.0, 2.0)}
    assert isinstance(w.obstacles[0], Box) and w.obstacles[0].yaw == 0.3
    assert isinstance(w.obstacles[1], Cylinder)
    assert w.start.jitter == (0.5, 0.5, 0.1)
    assert w.task.goals == ("b", "a") and w.task.switch == 0.5
    moved = copy.deepcopy(VALID)
    moved["goals"]["a"] = [8, 5]
    assert parse_world(moved, "x").digest != w.digest
    assert parse_world(copy.deepcopy(VALID), "y").digest == w.digest


def test_an_arena_of_80_m_per_side_loads():
    doc = _with(("arena",), {"min": [-40, -40], "max": [40, 40]})
    assert parse_world(doc, "x").arena_max == (40.0, 40.0)


def test_an_arena_narrower_than_the_robot_is_refused():
    """A 5 cm strip (one row of map cells) passed, and `run` failed with numpy's traceback."""
    doc = _with(("arena",), {"min": [0.0, 0.0], "max": [10.0, 0.05], "walls": False})
    with pytest.raises(InputError, match=r"x: arena: 10 m x 0.05 m is smaller than the 1 m per side an arena needs"):
        parse_world(doc, "x")
    corridor = {"name": "corridor", "arena": {"min": [0.0, 0.0], "max": [10.0, 1.0], "walls": False},
                "goals": {"a": [1.0, 0.5], "b": [9.0, 0.5]}, "start": {"pose": [5.0, 0.5, 0.0]}}
    assert parse_world(corridor, "x").arena_max == (10.0, 1.0)


def test_default_task_is_one_random_goal():
    doc = copy.deepcopy(VALID)
    del doc["task"]
    task = parse_world(doc, "x").task
    assert task.goals == () and task.random == 1 and task.switch == "reach"


BAD = [
    (("goals", "a"), [1, "x"], 'goals.a: expected [x, y] numbers, got [1, "x"]'),
    (("goals", "a"), [1, 2, 3], "goals.a: expected [x, y] numbers, got [1, 2, 3]"),
    (("goals", "a"), [50, 2], "goals.a: [50.0, 2.0] lies outside the arena"),
    (("arena", "max"), [-1, 8], "arena: max [-1.0, 8.0] must exceed min"),
    (("arena", "max"), [80.5, 8], "arena: 80.5 m x 8 m is larger than the 80 m per side an arena may have"),
    (("arena", "max"), [80.00001, 8], "arena: 80.00001 m x 8 m is larger than the 80 m per side"),
    (("arena", "min"), [-1.0e300, 0], "arena: 1e+300 m x 8 m is larger than the 80 m per side"),
    (("arena", "walls"), "yes please", 'arena.walls: expected true or false, got "yes please"'),
    (("start", "pose"), [1, 1], "start.pose: expected [x, y, yaw] numbers, got [1, 1]"),
    (("start", "jitter"), [1, -1, 0], "start.jitter: expected non-negative ranges"),
    (("start", "jitter"), [1.0e300, 1, 0], "start.jitter: expected dx, dy up to the arena's 10 m x 8 m, got [1e+300, 1.0]"),
    (("task", "switch"), 1.5, "task.switch: expected 'reach' or a fraction in (0, 1), got 1.5"),
    (("task", "goals"), ["a", "z"], 'task.goals[1]: unknown goal "z"'),
    (("task", "goals"), [["a"]], 'task.goals[0]: unknown goal ["a"]'),
    (("name",), "", 'name: expected a non-empty string, got ""'),
    (("name",), "../../escaped", "name: expected up to 64 letters, digits, '-', '_' or '.', not starting with '.' "
                                 'or \'-\', got "../../escaped"'),
    (("name",), "/tmp/abs", 'not starting with \'.\' or \'-\', got "/tmp/abs"'),
    (("name",), ".hidden", 'got ".hidden"'),
    (("name",), "-rf", 'got "-rf"'),
    (("name",), "a\x00b", 'got "a\\u0000b"'),
    (("name",), "x" * 65, "name: expected up to 64 letters"),
    (("colour",), "red", "colour: unknown field"),
    (("obstacles",), [{"type": "cone"}], 'obstacles[0].type: expected box, cylinder or urdf, got "cone"'),
    (("obstacles",), [{"type": "box", "center": [1, 1], "size": [0, 1]}], "obstacles[0].size: expected positive sizes"),
    (("obstacles",), [{"type": "cylinder", "center": [1, 1]}], "obstacles[0].radius: expected a finite number, got null"),
    (("obstacles",), [{"type": "cylinder", "center": [1, 1], "radius": 1e300}],
     "obstacles[0].radius: expected at most 1000, got 1e+300"),
    (("obstacles",), [{"type": "box", "center": [1, 1], "size": [1, 2000]}],
     "obstacles[0].size: expected sizes of at most 1000 m, got [1.0, 2000.0]"),
    (("obstacles",), [{"type": "box", "center": [1, 1], "size": [1, 1], "height": 5000}],
     "obstacles[0].height: expected at most 1000, got 5000"),
    (("obstacles",), [{"type": "urdf", "path": "table/table.urdf", "pose": [1, 1, 0], "scale": 1e6}],
     "obstacles[0].scale: expected at most 1000, got 1000000"),
    (("obstacles",), [{"type": "box", "center": [1, 10**400], "size": [1, 1]}], "obstacles[0].center: expected [x, y] numbers"),
    (("goals",), {"a": [1, 1]}, "goals: expected at least 2 goals, got 1"),
    (("goals",), {"a": [8, 6], "b": [8.0, 6.0]}, "goals.b: [8.0, 6.0] is goal a's position too"),
    (("task", "goals"), ["a", "b", "b"], "task.goals[2]: b again right after b, which is reached already"),
    # degrees by mistake: accepted as radians, silently
    (("obstacles",), [{"type": "box", "center": [5, 4], "size": [1, 2], "yaw": 17}],
     "obstacles[0].yaw: expected radians, at most 2 pi either way, got 17 (degrees? 17 degrees is 0.2967 rad)"),
    (("obstacles",), [{"type": "urdf", "path": "table/table.urdf", "pose": [1, 1, -90]}],
     "obstacles[0].pose.yaw: expected radians, at most 2 pi either way, got -90"),
    (("start", "pose"), [1, 1, 90], "start.pose.yaw: expected radians, at most 2 pi either way, got 90"),
    (("start", "jitter"), [0.3, 0.3, 45], "start.jitter.dyaw: expected radians, at most 2 pi either way, got 45"),
    # YAML 1.1 reads `no:` as false: the error named a field "goals.false" the file does not have
    (("goals",), {False: [8, 6], "b": [8, 2]}, 'goals: a goal name YAML reads as false (yes, no, on and off are '
                                               'booleans in YAML 1.1: quote a name, e.g. "no")'),
    (("task", "goals"), ["a", True], 'task.goals[1]: unknown goal true (goals are a, b) (yes, no, on and off are '
                                     'booleans in YAML 1.1: quote a name, e.g. "no")'),
]


def _with(path: tuple[str, ...], value):
    doc = copy.deepcopy(VALID)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


@pytest.mark.parametrize("path,value,message", BAD)
def test_bad_fields_are_named(path, value, message):
    with pytest.raises(InputError) as err:
        parse_world(_with(path, value), "worlds/x.yaml")
    assert str(err.value).startswith("worlds/x.yaml: ")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True, timeout=60)


def test_bad_world_file_through_the_cli(tmp_path):
    bad = tmp_path / "x.yaml"
    bad.write_text(yaml.safe_dump(_with(("goals", "a"), [1, "x"])))
    out = tmp_path / "x.png"
    result = _cli("show", "--world", str(bad), "--out", str(out))
    assert result.returncode == 2
    assert result.stderr.strip() == f'testbed: error: {bad}: goals.a: expected [x, y] numbers, got [1, "x"]'
    assert result.stdout == "" and not out.exists()


def test_a_name_that_is_no_file_name_is_refused_before_anything_is_written(tmp_path):
    bad = tmp_path / "x.yaml"
    bad.write_text(yaml.safe_dump(_with(("name",), "../escaped")))
    result = _cli("record", "--world", str(bad), "--out", str(tmp_path / "bags"), "--no-scan", "--quiet")
    assert result.returncode == 2
    assert result.stderr.startswith(f'testbed: error: {bad}: name: expected up to 64 letters')
    assert len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.yaml"]


def test_invalid_yaml_and_unknown_world_through_the_cli(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: x\ngoals: [1, 2\n")
    result = _cli("show", "--world", str(bad), "--out", str(tmp_path / "b.png"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "invalid YAML" in lines[0]
    result = _cli("show", "--world", "no_such_world", "--out", str(tmp_path / "c.png"))
    assert result.returncode == 2 and "unknown world 'no_such_world'" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = _cli("show", "--world", "scenario1", "--out", str(tmp_path / "d.png"), "--field", "q")
    assert result.returncode == 2 and result.stderr.startswith("testbed: error: --field: unknown goal 'q'")


def test_show_draws_a_goals_field_and_the_routes(tmp_path):
    """--field shades one goal's path lengths, --routes draws the start's route to every goal:
    each a picture other than the plain one."""
    pictures = []
    for extra in ((), ("--field", "a"), ("--routes",)):
        out = tmp_path / f"{len(pictures)}.png"
        result = _cli("show", "--world", "scenario1", "--out", str(out), *extra)
        assert result.returncode == 0 and result.stdout.strip() == str(out), result.stderr
        pictures.append(out.read_bytes())
    assert all(p[:4] == b"\x89PNG" for p in pictures) and len(set(pictures)) == 3


@pytest.mark.parametrize("name, shown", [("", "''"), ("a\x00b", "'a\\x00b'")])
def test_a_world_option_that_is_no_name_or_path(name, shown):
    with pytest.raises(InputError) as err:
        load_world(name)
    assert str(err.value) == f"--world: expected a world name or file path, got {shown}"


@pytest.mark.parametrize("command", ["run", "compare", "record", "show", "train"])
def test_an_empty_world_option_is_one_line_in_every_command(command):
    """run took '' for no --world at all, and failed with a traceback further on."""
    extra = {"run": ["-e", "boir"], "compare": ["-e", "boir"], "record": ["--out", "x"], "show": ["--out", "x.png"]}
    result = _cli(command, "--world", "", *extra.get(command, []))
    assert result.returncode == 2 and result.stderr == "testbed: error: --world: expected a world name or file path, got ''\n"


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError) as err:
        load_world_file(tmp_path / "absent.yaml")
    assert str(err.value) == f"{tmp_path / 'absent.yaml'}: no such world file"
    with pytest.raises(InputError) as err:
        load_world_file(tmp_path)
    assert str(err.value) == f"{tmp_path}: is a folder, not a world file"
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError) as err:  # a file where a folder should be
        load_world_file(tmp_path / "f" / "x.yaml")
    assert str(err.value) == f"{tmp_path / 'f' / 'x.yaml'}: no such world file"


# ---------------------------------------------------------------- random documents

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**500, max_value=10**500),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.sampled_from(["box", "cylinder", "urdf", "reach", "a", "b", "c", "\x00", "cube.urdf"]),
    st.dates(),
)
keys = st.one_of(st.sampled_from(["name", "arena", "min", "max", "walls", "obstacles", "goals", "start", "pose",
                                  "jitter", "task", "random", "switch", "type", "center", "size", "radius",
                                  "yaw", "height", "path", "scale", "a", "b", "description"]),
                 st.text(max_size=4), st.integers(-3, 3), st.booleans(), st.none())
documents = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(keys, inner, max_size=5)),
                         max_leaves=25)


def _paths(doc, prefix=()):
    """Every (container, key) location in a nested document."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated_worlds(draw):
    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        locations = list(_paths(doc))
        where = draw(st.sampled_from(locations))
        node = doc
        for key in where[:-1]:
            node = node[key]
        action = draw(st.sampled_from(["replace", "delete", "wrap"]))
        if action == "delete":
            del node[where[-1]]
        elif action == "wrap":
            node[where[-1]] = [node[where[-1]]]
        else:
            node[where[-1]] = draw(documents)
    return doc


def _load_text(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            load_world_file(path)
        except InputError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(documents, mutated_worlds()))
def test_random_documents_raise_only_input_errors(doc):
    try:
        world = parse_world(doc, "fuzz.yaml")
    except InputError as exc:
        assert str(exc).startswith("fuzz.yaml: ") and "\n" not in str(exc)
    else:
        assert len(world.goals) >= 2
    try:
        text = yaml.safe_dump(doc, allow_unicode=True)
    except yaml.YAMLError:
        return
    _load_text(text)


@settings(max_examples=150, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("abxy:[]{},-'\"\n #&*!|>%@`0123456789.\t")), max_size=80))
def test_random_yaml_text_raises_only_input_errors(text):
    _load_text(text)


def test_the_documented_example_is_a_valid_world():
    text = (Path(__file__).resolve().parents[1] / "docs" / "worlds.md").read_text()
    example = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    world = parse_world(yaml.safe_load(example), "docs/worlds.md")
    assert [type(o).__name__ for o in world.obstacles] == ["Box", "Cylinder", "UrdfObstacle"]
    assert world.task.goals == ("b", "a") and world.task.switch == 0.5
    from testbed.maps import maps_for

    maps_for(world, use_disk=False)  # a world trials can be driven in: free start and goals, all reachable


def test_a_folder_named_like_a_packaged_world_does_not_hide_it(tmp_path, monkeypatch):
    """`testbed record --world scenario1 --out scenario1`, then --world scenario1 read the folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenario1").mkdir()
    assert load_world("scenario1").source.endswith("scenario1.yaml")


def test_a_key_given_twice_is_refused_with_its_line(tmp_path):
    """PyYAML keeps the last of two `a:` goals silently."""
    path = tmp_path / "twice.yaml"
    path.write_text(yaml.safe_dump(VALID).replace("goals:\n", "goals:\n  a: [1.0, 1.0]\n", 1))
    with pytest.raises(InputError) as err:
        load_world(path)
    line = path.read_text().splitlines().index("  a: [1.0, 1.0]") + 2  # the second a, 1-based
    assert str(err.value) == f"{path}: line {line}: invalid YAML (duplicate key 'a')"


@pytest.mark.parametrize("value, problem", [
    ("2001-13-01", 'cannot read "2001-13-01" as timestamp (month must be in 1..12)'),
    ("!!int 12x", 'cannot read "12x" as int (invalid literal for int() with base 10)'),
    ("1" + "0" * 4400, "as int (Exceeds the limit (4300 digits) for integer string conversion)"),
])
def test_a_value_its_yaml_tag_cannot_read_is_refused_with_its_line(tmp_path, value, problem):
    """PyYAML raises a bare ValueError for these (a traceback from the CLI)."""
    path = tmp_path / "tag.yaml"
    doc = {k: v for k, v in VALID.items() if k != "description"}
    path.write_text(yaml.safe_dump(doc) + f"description: {value}\n")
    with pytest.raises(InputError) as err:
        load_world(path)
    line = len(path.read_text().splitlines())
    assert str(err.value).startswith(f"{path}: line {line}: invalid YAML (cannot read ")
    assert str(err.value).endswith(f"{problem})") and len(str(err.value)) < len(str(path)) + 160


def test_characters_that_do_not_print_are_shown_escaped():
    """A right-to-left override in a goal name reversed the rest of the error line on a terminal."""
    cases = ((dict(VALID, goals={"a\u202eb": [1.0, 1.0], "c": [2.0, 2.0]}),
              'odd.yaml: goals."a\\u202eb": goal names must be short identifiers such as a, b, c'),
             (dict(VALID, goals={"a": [1.0, 1.0], "d": "x\U000e0001"}),
              'odd.yaml: goals.d: expected [x, y] numbers, got "x\\U000e0001"'))
    for doc, message in cases:
        with pytest.raises(InputError) as err:
            parse_world(doc, "odd.yaml")
        assert str(err.value) == message


def test_an_integer_of_more_than_4300_digits_is_shown_by_its_length():
    """Hex and base-60 integers are read whatever their length; str() of one over 4300 digits raises."""
    for number, shown in ((16 ** 3600, "an integer of about 4335 digits"), (-(10 ** 400), "-100000...(401 digits)"),
                          (-(16 ** 3600), "a negative integer of about 4335 digits")):
        doc = dict(VALID, goals={"a": [number, 5.0], "b": [1.0, 1.0]})
        with pytest.raises(InputError) as err:
            parse_world(doc, "big.yaml")
        assert str(err.value) == f"big.yaml: goals.a: expected [x, y] numbers, got [{shown}, 5.0]"


def test_a_goal_on_the_arenas_upper_edge_is_refused_as_outside_it():
    """It passed the loader and was refused later as "inside an obstacle or within 0.45 m of a
    wall" in an arena without walls."""
    doc = dict(VALID, arena={"min": [0.0, 0.0], "max": [10.0, 8.0], "walls": False},
               goals={"a": [10.0, 8.0], "b": [0.0, 0.0]})
    with pytest.raises(InputError, match=r"goals.a: \[10.0, 8.0\] lies outside the arena \[0.0, 0.0\]..\[10.0, 8.0\] "
                                         r"\(on its upper edge, which lies outside it\)"):
        parse_world(doc, "edge.yaml")
    far = dict(doc, goals={"a": [10.0, 20.0], "b": [0.0, 0.0]})  # on the edge's line, but beyond the arena
    with pytest.raises(InputError, match=r"goals.a: \[10.0, 20.0\] lies outside the arena \[0.0, 0.0\]..\[10.0, 8.0\]$"):
        parse_world(far, "far.yaml")


def test_a_number_yaml_reads_as_text_gets_a_hint(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text(yaml.safe_dump(VALID).replace("- 8\n  - 6\n", "- 8\n  - 6e0\n", 1))
    with pytest.raises(InputError) as err:
        load_world(path)
    assert str(err.value) == (f'{path}: goals.a: expected [x, y] numbers, got [8, "6e0"] (YAML reads 6e0 as '
                              "text: give it a decimal point and a signed exponent, e.g. 6.0e+0, or write it as a plain number)")


def test_a_world_read_from_a_pipe_still_loads():
    """`--world <(cat w.yaml)` names /dev/fd/N, which exists but is no regular file."""
    import os

    text = packaged_world_files()["scenario1"].read_bytes()
    read, write = os.pipe()
    os.write(write, text)
    os.close(write)
    try:
        assert load_world(f"/dev/fd/{read}").name == "scenario1"
    finally:
        os.close(read)


@pytest.mark.parametrize("text", ["6e0", "6.0e0", "6e+0", "-1.5E300", ".5e3"])
def test_the_text_number_hint_is_for_what_yaml_reads_as_text(text):
    from testbed.world import _text_number_hint

    assert isinstance(yaml.safe_load(text), str)
    hint = _text_number_hint([8, text])
    assert f"YAML reads {text} as text" in hint
    suggested = re.search(r"e\.g\. (\S+),", hint).group(1)
    assert yaml.safe_load(suggested) == 6.0  # the hint's own example is a number to YAML
    assert _text_number_hint([8, "8"]) == _text_number_hint([2.0, "nan"]) == _text_number_hint(["inf"]) == ""



def test_a_worlds_folder_in_the_current_directory_hides_no_packaged_world(tmp_path):
    """With an editable install, importing `worlds` found ./worlds (a namespace package) first,
    and every packaged world was 'unknown'."""
    import subprocess
    import sys

    (tmp_path / "worlds").mkdir()
    (tmp_path / "worlds" / "mine.yaml").write_text("name: mine\n")
    r = subprocess.run([sys.executable, "-c", "from testbed.world import load_world; print(load_world('scenario1').name)"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "scenario1\n", r.stderr
