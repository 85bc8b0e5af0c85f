"""Maps: rasterisation, geodesic fields against an exact visibility graph, routes, caching, and
the check that the start and goals are free and the goals reachable."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import yaml

import testbed.maps as maps_module
from testbed.errors import InputError
from testbed.maps import ROBOT_RADIUS, build_maps, maps_for, rasterise
from testbed.world import Box, Cylinder, load_world, parse_world
from testbed_cli import run_testbed
from visibility import VisibilityGraph

LAYOUT = {
    "name": "layout",
    "arena": {"min": [0, 0], "max": [14, 10]},
    "obstacles": [
        {"type": "box", "center": [4, 5], "size": [0.4, 5.0], "yaw": 0.3},
        {"type": "box", "center": [9, 3], "size": [2.0, 1.0], "yaw": -0.7},
        {"type": "cylinder", "center": [8.5, 7], "radius": 0.8},
        {"type": "box", "center": [11.5, 6], "size": [0.3, 4.0]},
    ],
    "goals": {"a": [1.5, 5.0], "b": [13.0, 8.5], "c": [7.0, 1.2]},
    "start": {"pose": [7, 5, 0]},
}


def _world(doc=LAYOUT):
    return parse_world(doc, "layout.yaml")


def _obstacle_distance(world, pts: np.ndarray) -> np.ndarray:
    """Exact distance from points to the nearest obstacle surface (negative inside)."""
    best = np.full(len(pts), np.inf)
    for o in world.obstacles:
        d = pts - o.center
        if isinstance(o, Box):
            c, s = math.cos(o.yaw), math.sin(o.yaw)
            qx = np.abs(c * d[:, 0] + s * d[:, 1]) - o.size[0] / 2
            qy = np.abs(-s * d[:, 0] + c * d[:, 1]) - o.size[1] / 2
            dist = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        else:
            assert isinstance(o, Cylinder)
            dist = np.hypot(d[:, 0], d[:, 1]) - o.radius
        best = np.minimum(best, dist)
    lo, hi = np.array(world.arena_min), np.array(world.arena_max)
    return np.minimum(best, np.minimum(pts - lo, hi - pts).min(axis=1))


def test_rasterised_inflation_matches_the_geometry():
    world = _world()
    grid = rasterise(world, 0.05)
    centres = grid.centre(*np.indices(grid.shape)).reshape(-1, 2)
    dist = _obstacle_distance(world, centres)
    occupied = grid.occupied.ravel()
    assert occupied[dist < ROBOT_RADIUS - 1e-9].all()
    assert not occupied[dist > ROBOT_RADIUS + 1e-9].any()
    assert not grid.is_free(4.0, 5.0) and grid.is_free(7.0, 5.0) and not grid.is_free(-1.0, 5.0)
    assert not grid.is_free(0.3, 5.0) and grid.is_free(0.6, 5.0)


def test_urdf_obstacles_use_their_collision_footprint():
    doc = dict(LAYOUT, obstacles=[{"type": "urdf", "path": "cube.urdf", "pose": [7, 5, 0.0]}], goals={"a": [1, 1], "b": [13, 9]})
    grid = rasterise(_world(doc), 0.05)
    # pybullet_data's cube.urdf is 1 m on a side: occupied out to 0.5 m + the radius
    assert not grid.is_free(7.0 + 0.5 + ROBOT_RADIUS - 0.05, 5.0)
    assert grid.is_free(7.0 + 0.5 + ROBOT_RADIUS + 0.05, 5.0)


BLOCK_URDF = """<robot name="block"><link name="base"><collision><geometry><box size="{sx} 1 1"/></geometry>
</collision></link></robot>"""  # no <inertial>: PyBullet warns about it on stdout


ARM_JOINT = ('<joint name="j" type="fixed"><parent link="base"/><child link="arm"/><origin xyz="1.5 0 0"/>'
             '</joint>')


def test_a_urdfs_footprint_is_its_collision_shapes_only(tmp_path):
    """A link without collision shapes (a marker 4 m away) stretched the footprint to it."""
    box = '<collision><geometry><box size="1 1 1"/></geometry></collision>'
    joint = ARM_JOINT.replace("1.5 0 0", "4 0 0")
    (tmp_path / "marked.urdf").write_text(f'<robot name="m"><link name="base">{box}</link><link name="arm"/>{joint}</robot>')
    doc = dict(LAYOUT, obstacles=[{"type": "urdf", "path": "marked.urdf", "pose": [7, 5, 0.0]}])
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(doc))
    grid = rasterise(load_world(tmp_path / "w.yaml"), 0.05)
    assert not grid.is_free(7.0, 5.0) and grid.is_free(9.5, 5.0)


@pytest.mark.parametrize("geometry, problem", [
    ("", "has no collision geometry (the robot would drive through it)"),
    ('<collision><origin xyz="nan 0 0"/><geometry><box size="1 1 1"/></geometry></collision>',
     "has collision geometry of a NaN or negative size or position"),
    ('<collision><geometry><box size="-1 1 1"/></geometry></collision>',
     "has collision geometry of a NaN or negative size or position"),
    ('<collision><origin xyz="1e30 0 0"/><geometry><box size="1 1 1"/></geometry></collision>',
     "has collision geometry more than 1000 m from the obstacle's pose"),
])
def test_a_urdf_whose_geometry_the_maps_and_physics_would_not_see_is_refused(tmp_path, geometry, problem):
    """Such URDFs loaded: the physics ignored them, and the maps either did too or inflated a
    2 mm box into an obstacle the robot could drive through."""
    (tmp_path / "odd.urdf").write_text(f'<robot name="odd"><link name="base">{geometry}</link></robot>')
    if not geometry:  # and with a second link, also without: two 2 mm boxes 1.5 m apart passed
        (tmp_path / "odd.urdf").write_text(f'<robot name="odd"><link name="base"/><link name="arm"/>{ARM_JOINT}</robot>')
    doc = dict(LAYOUT, obstacles=[{"type": "urdf", "path": "odd.urdf", "pose": [7, 5, 0.0]}])
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as err:
        rasterise(load_world(tmp_path / "w.yaml"), 0.05)
    assert str(err.value) == f"{tmp_path / 'w.yaml'}: obstacles[0].path: {tmp_path / 'odd.urdf'} {problem}"


def test_a_local_urdf_is_part_of_its_world_and_loads_without_pybullets_chatter(tmp_path, capfd, monkeypatch):
    """Two folders with the same world file and a block.urdf of another size shared a digest,
    so the second reused the first one's cached maps; PyBullet's warning landed in --json."""
    doc = dict(LAYOUT, obstacles=[{"type": "urdf", "path": "block.urdf", "pose": [7, 5, 0.0]}],
               goals={"a": [1, 1], "b": [13, 9]})
    worlds = []
    for k, sx in enumerate((1, 6)):
        folder = tmp_path / f"u{k}"
        folder.mkdir()
        (folder / "block.urdf").write_text(BLOCK_URDF.format(sx=sx))
        (folder / "w.yaml").write_text(yaml.safe_dump(doc))
        worlds.append(load_world(folder / "w.yaml"))
    assert worlds[0].digest != worlds[1].digest
    # however the world's path is given, and wherever the folder is: the same world
    copy = tmp_path / "elsewhere" / "u1"
    copy.parent.mkdir()
    (tmp_path / "u1").rename(copy)
    assert load_world(copy / "w.yaml").digest == worlds[1].digest
    monkeypatch.chdir(copy)
    assert load_world("w.yaml").digest == load_world("../u1/w.yaml").digest == worlds[1].digest
    (tmp_path / "elsewhere" / "u1").rename(tmp_path / "u1")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "u0" / "block.urdf").write_text(BLOCK_URDF.format(sx=2))  # edited in place
    assert load_world(tmp_path / "u0" / "w.yaml").digest not in (worlds[0].digest, worlds[1].digest)
    capfd.readouterr()
    wide = rasterise(worlds[1], 0.05)
    assert not wide.is_free(7.0 + 2.5, 5.0) and rasterise(worlds[0], 0.05).is_free(7.0 + 2.5, 5.0)
    assert capfd.readouterr() == ("", "")


def _test_points(world, n: int, seed: int) -> np.ndarray:
    """Random points at least 0.3 m clear of the inflated obstacles and walls."""
    clear = rasterise(world, 0.05, ROBOT_RADIUS + 0.3)
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(world.arena_min[0], world.arena_max[0], 20 * n),
                rng.uniform(world.arena_min[1], world.arena_max[1], 20 * n)]
    return pts[clear.free_at(pts)][:n]


@pytest.mark.parametrize("name", ["layout", "scenario2", "scenario3"])
def test_geodesic_agrees_with_the_visibility_graph(name):
    world = _world() if name == "layout" else load_world(name)
    maps = build_maps(world)
    pts = _test_points(world, 60, seed=1)
    assert len(pts) == 60
    worst = 0.0
    for g, goal in enumerate(world.goals):
        exact = VisibilityGraph(world, ROBOT_RADIUS, world.goals[goal]).path_lengths(pts)
        assert np.isfinite(exact).all()
        far = exact > 1.0
        geo = maps.path_lengths_at(pts[far])[:, g]
        rel = np.abs(geo - exact[far]) / exact[far]
        worst = max(worst, float(rel.max()))
        for p, e in zip(pts[far][:3], exact[far][:3]):
            assert maps.path_length(goal, *p) == pytest.approx(e, rel=0.03)
    assert worst < 0.03


def test_eight_neighbour_dijkstra_would_fail_the_accuracy_bound(monkeypatch):
    """The 3 % bound is tight enough to tell a plain 8-neighbour grid from ours."""
    world = _world()
    pts = _test_points(world, 40, seed=2)
    exact = VisibilityGraph(world, ROBOT_RADIUS, world.goals["b"]).path_lengths(pts)
    monkeypatch.setattr(maps_module, "NEIGHBOUR_REACH", 1)
    monkeypatch.setattr(maps_module.move_masks, "__defaults__", (1,))
    coarse = build_maps(world).path_lengths_at(pts)[:, 1]
    assert np.max(np.abs(coarse - exact) / exact) > 0.03


def test_lookups_are_finite_everywhere_including_obstacles_and_outside():
    world = _world()
    maps = build_maps(world)
    xs, ys = np.meshgrid(np.linspace(-2, 16, 90), np.linspace(-2, 12, 70))
    values = maps.path_lengths_at(np.stack([xs, ys], axis=-1))
    assert values.shape == (70, 90, 3) and np.isfinite(values).all() and (values >= 0).all()
    # inside an obstacle: more than the straight line, no more than a detour around it
    inside = maps.path_lengths(4.0, 5.0)
    assert (inside >= np.hypot(*(world.goal_array - [4.0, 5.0]).T) - 0.1).all()
    assert maps.path_length("a", 1.5, 5.0) < 0.05
    # the scalar fast path gives the vectorised values, outside the arena too
    flat = np.stack([xs, ys], axis=-1).reshape(-1, 2)[::7]
    assert np.allclose([maps.path_lengths(x, y) for x, y in flat], values.reshape(-1, 3)[::7], rtol=0, atol=1e-12)


ENCLOSED = dict(LAYOUT, obstacles=[{"type": "box", "center": [3, 5], "size": [4, 0.2]},
                                   {"type": "box", "center": [3, 7], "size": [4, 0.2]},
                                   {"type": "box", "center": [1, 6], "size": [0.2, 2.2]},
                                   {"type": "box", "center": [5, 6], "size": [0.2, 2.2]}],
                goals={"a": [3, 6], "b": [10, 6]})


def test_an_enclosed_goal_is_unreachable_but_finite():
    maps = build_maps(_world(ENCLOSED))
    assert not maps.reachable("a", 10, 2) and maps.reachable("b", 10, 2)
    assert np.isfinite(maps.path_lengths(10, 2)).all()
    assert maps.path_length("a", 10, 2) > 7.0


BLOCKED = "lies inside an obstacle or within 0.45 m (the robot's radius) of an obstacle or wall"


@pytest.mark.parametrize("doc, message", [
    (dict(LAYOUT, goals={"a": [9, 3], "b": [13, 8.5]}), f"goals.a: [9.0, 3.0] {BLOCKED}"),
    (dict(LAYOUT, goals={"a": [1.5, 5], "b": [13, 9.7]}), f"goals.b: [13.0, 9.7] {BLOCKED}"),  # at the wall
    (dict(LAYOUT, start={"pose": [4, 5, 0]}), f"start.pose: [4.0, 5.0] {BLOCKED}"),
    (ENCLOSED, "goals.a: [3.0, 6.0] is not reachable from the start [7.0, 5.0]"),
])
def test_a_world_no_trial_can_be_driven_in_is_refused_with_its_maps(doc, message):
    world = _world(doc)
    with pytest.raises(InputError) as err:
        maps_for(world, use_disk=False)
    assert str(err.value) == f"layout.yaml: {message}"
    maps_for(world, use_disk=False, check=False)  # what `testbed show` draws


def test_commands_refuse_an_unreachable_goal_but_show_draws_it(tmp_path):
    path = tmp_path / "enclosed.yaml"
    path.write_text(yaml.safe_dump(ENCLOSED))
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    message = f"{path}: goals.a: [3.0, 6.0] is not reachable from the start [7.0, 5.0]"
    result = run_testbed("record", "--world", str(path), "--out", str(tmp_path / "bags"), "--quiet", env=env)
    assert result.returncode == 2 and result.stderr == f"testbed: error: {message}\n"
    assert not list((tmp_path / "bags").glob("*"))
    result = run_testbed("show", "--world", str(path), "--out", str(tmp_path / "e.png"), env=env)
    assert result.returncode == 0 and result.stderr == f"testbed: warning: {message}\n"
    assert (tmp_path / "e.png").is_file()


def _check_route(world, maps, goal, start):
    route = maps.route(goal, *start)
    assert np.allclose(route[0], start) and np.allclose(route[-1], world.goals[goal])
    seg = np.diff(route, axis=0)
    dense = np.vstack([route[i] + np.linspace(0, 1, 50)[:, None] * seg[i] for i in range(len(seg))])
    assert _obstacle_distance(world, dense).min() > ROBOT_RADIUS - 0.08
    length = np.hypot(*seg.T).sum()
    assert length == pytest.approx(maps.path_length(goal, *start), rel=0.03)
    return route


def test_route_avoids_obstacles_and_is_about_as_long_as_the_field_says():
    world = _world()
    maps = build_maps(world)
    for goal in world.goals:
        for start in _test_points(world, 8, seed=3):
            _check_route(world, maps, goal, start)
    s3 = load_world("scenario3")
    route = _check_route(s3, build_maps(s3), "c", s3.start.pose[:2])
    assert len(route) < 40


def test_route_from_inside_the_inflation_still_reaches_the_goal():
    world = _world()
    maps = build_maps(world)
    route = maps.route("b", 4.5, 5.0)  # within the radius of the slanted wall
    assert np.allclose(route[-1], world.goals["b"]) and len(route) >= 2


def test_cache_round_trip_and_corrupt_file_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    maps_module.clear_memory_cache()
    world = _world()
    built = maps_for(world)
    files = list((tmp_path / "testbed" / "maps").glob("*.npz"))
    assert len(files) == 1 and files[0].stem.startswith("layout-")
    assert not list(files[0].parent.glob("*.tmp"))
    assert maps_for(world) is built  # memory

    maps_module.clear_memory_cache()
    monkeypatch.setattr(maps_module, "build_maps", lambda *a, **k: pytest.fail("rebuilt despite the cache"))
    loaded = maps_for(world)
    assert loaded is not built
    assert np.array_equal(loaded.values, built.values) and np.array_equal(loaded.grid.occupied, built.grid.occupied)
    assert np.array_equal(loaded.path_lengths(7, 5), built.path_lengths(7, 5))
    monkeypatch.undo()

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    files[0].write_bytes(b"PK\x03\x04 this is not a zip file")
    maps_module.clear_memory_cache()
    calls = []
    real = maps_module.build_maps
    monkeypatch.setattr(maps_module, "build_maps", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = maps_for(world)
    assert calls == [1] and np.array_equal(again.values, built.values)
    maps_module.clear_memory_cache()
    assert np.array_equal(maps_for(world).values, built.values) and calls == [1]  # rewritten file is good


def test_a_pipe_in_place_of_a_cache_file_is_passed_by(tmp_path, monkeypatch):
    """The maps and the Husky URDF are rebuilt (the URDF written to the temporary folder) where
    a named pipe holds their cache file's name: opening it blocked the command for ever."""
    import os
    import threading

    from testbed.robot import husky_urdf

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr("tempfile.tempdir", None)  # TMPDIR read again
    maps_module.clear_memory_cache()
    world = _world()
    built = maps_for(world)
    urdf = husky_urdf()
    assert urdf.parent == tmp_path / "cache" / "testbed"
    (cached,) = (tmp_path / "cache" / "testbed" / "maps").glob("*.npz")
    for path in (cached, urdf):
        path.unlink()
        os.mkfifo(path)
    maps_module.clear_memory_cache()
    found: list = []
    worker = threading.Thread(target=lambda: found.extend([maps_for(world), husky_urdf()]), daemon=True)
    worker.start()
    worker.join(60)
    blocked = worker.is_alive()
    for path in (cached, urdf):  # let an open that waits for a writer go on, so that the thread ends
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:  # no reader waiting
            pass
    assert not blocked, "blocked on a pipe"
    assert np.array_equal(found[0].values, built.values) and found[1] == tmp_path / "tmp" / urdf.name


def test_a_husky_urdf_that_can_be_written_nowhere_is_bad_input(tmp_path, monkeypatch):
    """Neither the cache nor the temporary folder writable: one line naming both (it was a
    RuntimeError, a traceback from every command)."""
    import testbed.robot
    from testbed.errors import InputError

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setattr(testbed.robot.tempfile, "gettempdir", lambda: str(blocker))
    with pytest.raises(InputError, match=r"cannot write husky-sphere-wheels-\w+\.urdf, the simulated Husky's URDF, "
                                         r"to the user cache \(.*\) or the temporary folder \(.*a-file\): make one"):
        testbed.robot.husky_urdf()


def test_cache_key_changes_with_the_world_and_parameters():
    world = _world()
    moved = _world(dict(LAYOUT, goals={"a": [1.5, 5.5], "b": [13.0, 8.5], "c": [7.0, 1.2]}))
    key = maps_module.cache_key(world, 0.05, 0.05, ROBOT_RADIUS)
    assert key != maps_module.cache_key(moved, 0.05, 0.05, ROBOT_RADIUS)
    assert key != maps_module.cache_key(world, 0.05, 0.1, ROBOT_RADIUS)
    assert key != maps_module.cache_key(world, 0.05, 0.05, 0.5)


def test_the_maps_key_is_what_the_maps_are_made_of(tmp_path):
    """It was the whole document's digest: a new description rebuilt the maps (40-50 s and
    179 MB more on disk for a 40 m world of 50 goals)."""
    world = _world()
    key = maps_module.cache_key(world, 0.05, 0.05, ROBOT_RADIUS)
    edited = _world(dict(LAYOUT, description="another note", start={"pose": [7.0, 9.0, 1.0]}, task={"goals": ["b"]}))
    assert edited.digest != world.digest and maps_module.cache_key(edited, 0.05, 0.05, ROBOT_RADIUS) == key
    assert maps_for(edited, check=False).digest == maps_for(world, check=False).digest == key.rpartition("-")[2]
    for change in ({"arena": {"min": [0, 0], "max": [14, 10], "walls": False}},
                   {"obstacles": LAYOUT["obstacles"][:-1]},
                   {"goals": dict(reversed(list(LAYOUT["goals"].items())))}):
        assert maps_module.cache_key(_world(dict(LAYOUT, **change)), 0.05, 0.05, ROBOT_RADIUS) != key, change
    urdf = tmp_path / "block.urdf"
    box = '<collision><geometry><box size="1 1 1"/></geometry></collision>'
    urdf.write_text(f'<robot name="b"><link name="base">{box}</link></robot>')
    doc = dict(LAYOUT, obstacles=[{"type": "urdf", "path": str(urdf), "pose": [7, 5, 0.0]}])
    first = maps_module.cache_key(_world(doc), 0.05, 0.05, ROBOT_RADIUS)
    urdf.write_text(f'<robot name="b"><link name="base">{box.replace("1 1 1", "2 2 1")}</link></robot>')
    assert maps_module.cache_key(_world(doc), 0.05, 0.05, ROBOT_RADIUS) != first


def test_the_same_goals_in_another_order_get_their_own_maps(tmp_path, monkeypatch):
    """The world digest hashes the sorted document, so it is blind to the goals' order; the
    maps' per-goal fields are in that order, so the cache must not hand one order's maps to
    the other (in memory or on disk)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    world = _world()
    reordered = _world(dict(LAYOUT, goals=dict(reversed(list(LAYOUT["goals"].items())))))
    assert list(reordered.goals) == list(reversed(list(world.goals))) and reordered.digest == world.digest
    for memory in (True, False):
        maps_module.clear_memory_cache()
        first = maps_for(world)
        if not memory:
            maps_module.clear_memory_cache()
        second = maps_for(reordered)
        assert second.goal_names == list(reordered.goals)
        for goal in world.goals:
            assert second.path_length(goal, 7, 5) == pytest.approx(first.path_length(goal, 7, 5))


def test_maps_refuse_goals_they_were_not_built_for():
    from testbed.features import FeatureStage
    from testbed.goal_features import GoalFeatures

    world = _world()
    maps = maps_for(world, use_disk=False)
    goals = dict(world.goals)
    FeatureStage(goals, maps)  # the maps' own goals, in their order
    reordered = dict(reversed(list(goals.items())))
    with pytest.raises(InputError, match=r"goals c, b, a are not the goals of world 'layout'.s maps \(a, b, c, in this order\)"):
        FeatureStage(reordered, maps)
    with pytest.raises(InputError, match="goals a, b are not the goals"):
        FeatureStage({g: goals[g] for g in ("a", "b")}, maps)
    with pytest.raises(InputError, match=r"goal b: \[9.0, 9.0\] is not where world 'layout'.s maps have it"):
        FeatureStage(dict(goals, b=(9.0, 9.0)), maps)
    with pytest.raises(InputError, match="goals c, b, a are not the goals"):
        GoalFeatures().reset(list(reordered), reordered, maps)


@pytest.mark.parametrize("name", ["scenario1", "scenario2", "scenario3", "scenario4", "training1", "training2", "training3", "unseen4"])
def test_packaged_worlds_start_and_goals_are_free_and_reachable(name):
    world = load_world(name)
    maps = build_maps(world)
    sx, sy, _ = world.start.pose
    assert maps.grid.is_free(sx, sy)
    for goal, (gx, gy) in world.goals.items():
        assert maps.grid.is_free(gx, gy), goal
        assert maps.reachable(goal, sx, sy), goal


def test_scenario_layouts_match_their_descriptions():
    s2 = load_world("scenario2")
    m2 = build_maps(s2)
    start = np.array(s2.start.pose[:2])
    for goal in s2.goals:  # every goal is hidden behind an obstacle: straight line blocked
        target = np.array(s2.goals[goal])
        assert not m2.grid.line_of_sight(start, target), goal
        assert m2.path_length(goal, *start) > np.hypot(*(target - start)) + 0.2
    s3 = load_world("scenario3")
    m3 = build_maps(s3)
    start = np.array(s3.start.pose[:2])
    ratio = m3.path_length("a", *start) / np.hypot(*(np.array(s3.goals["a"]) - start))
    assert 1.7 < ratio < 2.3
