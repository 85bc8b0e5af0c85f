"""The per-goal feature rows of mloii-bayes: values checked by hand on straight-line layouts,
the same layout for any goal count, and the analytic path gradients of the maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed.features import FeatureStage
from testbed.goal_features import FEATURES, NO_GOAL, GoalFeatures, relative_to_others, smallest_of_others
from testbed.maps import maps_for
from testbed.world import load_world


def column(rows: np.ndarray, name: str) -> np.ndarray:
    return rows[:, FEATURES.index(name)]


def drive_straight(goals: dict, steps: int, speed: float = 0.5, rate: float = 10.0, maps=None) -> list[np.ndarray]:
    """Rows while the robot drives along +x from the origin at `speed`."""
    stage = FeatureStage(goals, maps)
    features = GoalFeatures()
    features.reset(list(goals), goals, maps)
    out = []
    for k in range(steps):
        t = k / rate
        out.append(features.rows(stage.step(t, (speed * t, 0.0, 0.0), (speed, 0.0, 0.0))))
    return out


def test_helpers_compare_with_the_other_goals():
    def values(fn, x):
        return fn(np.array(x)).tolist()

    assert values(relative_to_others, [1.0, 3.0, 2.0]) == [-2.0, 1.0, -1.0]
    assert values(relative_to_others, [2.0, 2.0, 1.0]) == [0.0, 0.0, -1.0]
    assert values(relative_to_others, [5.0]) == [0.0]
    assert values(smallest_of_others, [4.0, 1.0, 2.0]) == [1.0, 2.0, 1.0]
    assert values(smallest_of_others, [1.0, 1.0, 2.0]) == [1.0, 1.0, 1.0]
    assert values(smallest_of_others, [4.0]) == [NO_GOAL]


def test_straight_line_values_by_hand():
    goals = {"ahead": (5.0, 0.0), "left": (0.0, 5.0), "far": (10.0, 0.0)}
    rows = drive_straight(goals, 31)
    first, last = rows[0], rows[-1]
    assert first.shape == (3, len(FEATURES))
    # Heading along +x: the way to "ahead" and "far" is straight on, "left" is 90 degrees off.
    assert column(first, "path_cos") == pytest.approx([1.0, 0.0, 1.0], abs=1e-12)
    assert column(first, "path_speed") == pytest.approx([0.5, 0.0, 0.5], abs=1e-12)
    assert column(first, "path_angle") == pytest.approx([0.0, math.pi / 2, 0.0], abs=1e-12)
    # Straight-line angle and closing speed against the best of the other goals.
    assert column(first, "rel_angle") == pytest.approx([0.0, math.pi / 2, 0.0], abs=1e-12)
    assert column(first, "rel_approach_speed") == pytest.approx([0.0, -0.5, 0.0], abs=1e-12)
    # After 3 s at 0.5 m/s: 1.5 m covered towards "ahead" and "far".
    assert column(last, "progress") == pytest.approx([1.5, 5.0 - math.hypot(1.5, 5.0), 1.5])
    assert column(last, "progress_1s") == pytest.approx([0.5, (math.hypot(1.0, 5.0) - math.hypot(1.5, 5.0)), 0.5])
    assert column(last, "progress_3s") == pytest.approx([0.5, (5.0 - math.hypot(1.5, 5.0)) / 3.0, 0.5])
    assert column(last, "progress_fraction") == pytest.approx([1.5 / 5.0, (5.0 - math.hypot(1.5, 5.0)) / 5.0, 1.5 / 10.0])
    assert column(last, "rel_progress_1s")[1] < 0 and column(last, "rel_progress_1s")[0] == 0.0
    assert column(last, "rel_path_length") == pytest.approx([0.0, math.hypot(1.5, 5.0) - 3.5, 5.0])
    assert column(last, "speed") == pytest.approx([0.5] * 3)
    # "far" lies beyond "ahead" on the same line: via for far, beyond for ahead are 0.
    assert column(last, "via")[2] == pytest.approx(0.0, abs=1e-12)
    assert column(last, "via_path_length")[2] == pytest.approx(3.5)
    assert column(last, "beyond")[0] == pytest.approx(0.0, abs=1e-12)
    assert column(last, "beyond")[2] > 0 and column(last, "via")[0] > 0
    assert column(last, "reached").tolist() == [0.0, 0.0, 0.0]


def test_reached_closest_and_retreat():
    goals = {"near": (1.0, 0.0), "far": (8.0, 0.0)}
    rows = drive_straight(goals, 41)  # up to x = 2.0: past "near"
    last = rows[-1]
    assert column(last, "closest")[0] == pytest.approx(0.0, abs=1e-12)
    assert column(last, "reached").tolist() == [1.0, 0.0]
    assert column(last, "retreat")[0] == pytest.approx(1.0)
    assert column(last, "others_closest")[1] == pytest.approx(0.0, abs=1e-12)
    assert column(last, "others_distance").tolist() == pytest.approx([6.0, 1.0])
    # Just before x = 0.3 the robot was more than REACH_RADIUS from "near".
    assert column(rows[5], "reached")[0] == 0.0 and column(rows[7], "reached")[0] == 1.0


def test_a_long_trial_keeps_its_history():
    """300 steps (30 s), more than the history's first allocation: the windows still look back
    0.5, 1 and 3 s and the progress runs from the first step."""
    goals = {"ahead": (100.0, 0.0), "side": (0.0, 10.0)}
    rows = drive_straight(goals, 300)
    last = rows[-1]
    t = 29.9
    side = [math.hypot(0.5 * (t - w), 10.0) for w in (0.0, 0.5, 1.0, 3.0)]
    assert column(last, "progress") == pytest.approx([0.5 * t, 10.0 - side[0]])
    for name, w, back in (("progress_0.5s", 0.5, side[1]), ("progress_1s", 1.0, side[2]), ("progress_3s", 3.0, side[3])):
        assert column(last, name) == pytest.approx([0.5, (back - side[0]) / w]), name
    cos_side = [0.5 * (t - k / 10) / math.hypot(0.5 * (t - k / 10), 10.0) for k in range(10)]
    assert column(last, "path_cos_1s") == pytest.approx([1.0, -sum(cos_side) / 10])
    assert column(last, "closest") == pytest.approx([100.0 - 0.5 * t, 10.0])


class Unbounded(GoalFeatures):
    """The history as it was: every step kept, the arrays doubled when full."""

    def _make_room(self) -> None:
        for name in ("times", "yaws", "lengths", "angles", "cos_sums"):
            old = getattr(self, name)
            new = np.empty((2 * len(old),) + old.shape[1:])
            new[:len(old)] = old
            setattr(self, name, new)


def test_a_long_run_keeps_a_few_seconds_of_history_and_the_same_rows():
    """The history grew with every step (71 MB and 82 ms stalls after 8 hours of a bridge at
    10 Hz); it now keeps the first step and the last 3 s, and every row is bit-identical."""
    world = load_world("scenario1")
    maps = maps_for(world)
    goals = dict(world.goals)
    rng = np.random.default_rng(3)
    stage = FeatureStage(goals, maps)
    bounded, unbounded = GoalFeatures(), Unbounded()
    for features in (bounded, unbounded):
        features.reset(list(goals), goals, maps)
    t, x, y, yaw, longest = 0.0, 25.0, 9.0, 0.0, 0
    for k in range(4000):
        t += rng.choice([0.02, 0.1, 0.3, 4.0], p=[0.5, 0.4, 0.09, 0.01])  # gaps beyond the 3 s window too
        yaw += rng.normal(0.0, 0.2)
        x, y = float(np.clip(x + 0.05 * math.cos(yaw), 21.0, 37.0)), float(np.clip(y + 0.05 * math.sin(yaw), 3.0, 16.0))
        step = stage.step(t, (x, y, yaw), (0.4 * math.cos(yaw), 0.4 * math.sin(yaw), 0.1))
        assert np.array_equal(bounded.rows(step), unbounded.rows(step)), k
        longest = max(longest, len(bounded.times))
    assert len(unbounded.times) >= 4000 and longest <= 2 * (1 + 3.0 / 0.02 + 1)


def test_a_step_over_other_goals_is_refused():
    """The compiled row does not check its indices: a step of another trial must not get in."""
    stage = FeatureStage({"a": (1.0, 0.0), "b": (0.0, 1.0), "c": (2.0, 2.0)})
    features = GoalFeatures()
    features.reset(["a", "b"], {"a": (1.0, 0.0), "b": (0.0, 1.0)})
    with pytest.raises(ValueError, match="a step over 3 goals for features reset over 2"):
        features.rows(stage.step(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))


@pytest.mark.parametrize("n", [1, 2, 4, 6])
def test_any_goal_count_gives_one_row_per_goal(n):
    goals = {f"g{i}": (5.0 * math.cos(i), 5.0 * math.sin(i)) for i in range(n)}
    rows = drive_straight(goals, 12)
    assert all(r.shape == (n, len(FEATURES)) and np.isfinite(r).all() for r in rows)
    if n == 1:  # no other goal to compare with
        assert [column(rows[-1], f)[0] for f in ("rel_angle", "rel_approach_speed", "rel_path_cos")] == [0.0, 0.0, 0.0]


def test_without_a_pose_the_straight_line_values_stand_in():
    from testbed.features import Step

    features = GoalFeatures()
    features.reset(["a", "b"])
    z = np.zeros(2)
    step = Step(0.0, ("a", "b"), np.array([3.0, 4.0]), z, np.array([0.2, 1.0]), np.array([0.4, 0.1]), np.array([3.0, 4.0]))
    rows = features.rows(step)
    assert column(rows, "path_cos") == pytest.approx(np.cos([0.2, 1.0]))
    assert column(rows, "path_speed").tolist() == [0.4, 0.1]
    assert column(rows, "speed").tolist() == [0.0, 0.0]
    assert column(rows, "via").tolist() == [NO_GOAL, NO_GOAL]


def test_an_unreachable_goal_gives_finite_rows():
    """Feature logs may give a path length of inf; the forest takes finite rows only."""
    from testbed.features import Step

    features = GoalFeatures()
    features.reset(["a", "b"])
    z = np.zeros(2)
    for t in (0.0, 0.1):
        step = Step(t, ("a", "b"), np.array([3.0, 4.0]), z, z, z, np.array([math.inf, 4.0]))
        rows = features.rows(step)
    assert np.isfinite(rows).all() and column(rows, "path_length").tolist() == [NO_GOAL, 4.0]


def test_maps_path_follows_the_geodesic_around_an_obstacle():
    world = load_world("scenario2")
    maps = maps_for(world)
    for x, y in [(14.4, -8.86), (5.3, -4.1), (10.123, -12.77), (-1.0, -20.0)]:
        gradient = np.array(maps.path_gradients(x, y))
        h = 1e-4
        fd = np.column_stack([(maps.path_lengths(x + h, y) - maps.path_lengths(x - h, y)) / (2 * h),
                              (maps.path_lengths(x, y + h) - maps.path_lengths(x, y - h)) / (2 * h)])
        assert gradient == pytest.approx(fd, abs=1e-6)
    # Inside the arena a path gradient has about unit length (path length grows 1 m per metre).
    gradient = np.array(maps.path_gradients(14.4, -8.86))
    assert np.hypot(gradient[:, 0], gradient[:, 1]) == pytest.approx(np.ones(3), abs=0.05)


def test_steer_is_the_heading_turn_alone(tmp_path):
    """Turning on the spot towards "left" over 0.5 s: steer is minus the turn for "left", plus
    it for "right"; driving straight past a goal swings the path direction (turn) but not the
    heading (steer)."""
    path = tmp_path / "open.yaml"
    path.write_text("name: open\narena: {min: [-10.0, -10.0], max: [10.0, 10.0], walls: true}\n"
                    "goals: {left: [0.0, 6.0], right: [0.0, -6.0], side: [3.0, 1.0]}\n"
                    "start: {pose: [0.0, 0.0, 0.0]}\ntask: {goals: [left]}\n")
    world = load_world(str(path))
    maps = maps_for(world)
    goals = dict(world.goals)
    stage = FeatureStage(goals, maps)
    features = GoalFeatures()
    features.reset(list(goals), goals, maps)
    rows = [features.rows(stage.step(k / 10, (0.0, 0.0, 0.06 * k), (0.0, 0.0, 0.6))) for k in range(6)]
    assert column(rows[0], "steer").tolist() == [0.0, 0.0, 0.0]
    assert column(rows[5], "steer")[:2] == pytest.approx([-0.3, 0.3], abs=0.02)

    features.reset(list(goals), goals, maps)
    rows = [features.rows(stage.step(k / 10, (0.5 * k / 10, 0.0, 0.0), (0.5, 0.0, 0.0))) for k in range(60)]
    # Passing "side" 1 m off the line swings the direction of its path (turn), not the heading.
    assert max(abs(column(r, "turn")[2]) for r in rows) > 0.2
    assert all(column(r, "steer") == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) for r in rows)
