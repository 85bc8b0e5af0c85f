"""The shared feature stage: per-goal geometry, frames and signs, maps or straight lines."""

import math

import numpy as np
import pytest

from testbed.features import FeatureStage, Indication, Step

GOALS = {"ahead": (10.0, 0.0), "left": (0.0, 5.0), "behind_right": (-3.0, -4.0)}


def test_distance_bearing_angle_in_robot_frame():
    step = FeatureStage(GOALS).step(1.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert step.goals == ("ahead", "left", "behind_right")
    np.testing.assert_allclose(step.distance, [10.0, 5.0, 5.0])
    np.testing.assert_allclose(step.bearing, [0.0, math.pi / 2, math.atan2(-4.0, -3.0)])
    np.testing.assert_allclose(step.angle, np.abs(step.bearing))
    assert step.t == 1.5


def test_bearing_is_relative_to_yaw_and_wrapped():
    # Facing +y (yaw 90 deg): the goal on +x is 90 deg to the right (negative), the +y one ahead.
    step = FeatureStage(GOALS).step(0.0, (0.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(step.bearing[:2], [-math.pi / 2, 0.0], atol=1e-12)
    # Facing -x: atan2(-4, -3) - pi wraps into [-pi, pi).
    step = FeatureStage(GOALS).step(0.0, (0.0, 0.0, math.pi), (0.0, 0.0, 0.0))
    assert -math.pi <= step.bearing.min() and step.bearing.max() < math.pi
    assert step.bearing[2] == pytest.approx(math.atan2(-4.0, -3.0) + math.pi)


def test_a_goal_straight_behind_has_bearing_minus_pi_not_pi():
    """% 2 pi of a tiny negative number is 2 pi: the bearing came out as +pi, outside [-pi, pi),
    and the MLOII bearing feature flipped sign for the same geometry."""
    pose = (2.13, 4.59, math.atan2(4.59, 2.13))  # the origin, goal a, straight behind
    step = FeatureStage({"a": (0.0, 0.0), "b": (9.0, 9.0)}).step(0.0, pose, (0.0, 0.0, 0.0))
    assert step.bearing[0] == -math.pi and step.angle[0] == math.pi
    from testbed.geometry import wrap

    below = math.nextafter(-math.pi, -4.0)  # the operators' wrap gave +pi for it
    assert wrap(below) == -math.pi and wrap(math.pi) == -math.pi and wrap(0.5) == 0.5
    np.testing.assert_array_equal(wrap(np.array([below, math.pi, 0.5])), [-math.pi, -math.pi, 0.5])


def test_approach_speed_is_world_velocity_projected_towards_each_goal():
    step = FeatureStage(GOALS).step(0.0, (0.0, 0.0, 1.0), (2.0, 0.0, 0.3))
    np.testing.assert_allclose(step.approach_speed, [2.0, 0.0, -2.0 * 3.0 / 5.0], atol=1e-12)
    assert step.velocity == (2.0, 0.0, 0.3)


def test_approach_speed_is_zero_at_a_goal():
    step = FeatureStage({"here": (1.0, 1.0)}).step(0.0, (1.0, 1.0, 0.0), (1.0, 1.0, 0.0))
    assert step.distance[0] == 0.0 and step.approach_speed[0] == 0.0


def test_path_length_is_straight_line_without_maps_and_geodesic_with_maps():
    stage = FeatureStage(GOALS)
    step = stage.step(0.0, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(step.path_length, step.distance)

    class Maps:
        def check_goals(self, names, positions=None):
            pass

        def path_lengths(self, x, y):
            return np.array([x, y, x + y]) * 10.0

    step = FeatureStage(GOALS, Maps()).step(0.0, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(step.path_length, [10.0, 20.0, 30.0])


def test_path_length_comes_from_the_world_maps():
    from testbed.maps import maps_for
    from testbed.world import load_world

    world = load_world("scenario1")
    maps = maps_for(world)
    x, y = world.start.pose[:2]
    step = FeatureStage(dict(world.goals), maps).step(0.0, world.start.pose, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(step.path_length, maps.path_lengths(x, y))
    assert np.all(step.path_length >= step.distance - 0.2)  # geodesic >= straight line (grid error)


def test_scan_and_events_are_carried_through():
    scan = np.full(720, np.inf)
    step = FeatureStage(GOALS).step(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), scan=scan,
                                    events=[Indication(1.0, 2.0)])
    assert step.scan is scan and step.events == (Indication(1.0, 2.0),)
    with pytest.raises(AttributeError):
        step.t = 3.0  # frozen


def test_step_arrays_are_float_and_in_goal_order():
    step = FeatureStage({"b": (0.0, 1.0), "a": (0.0, 2.0)}).step(0, (0, 0, 0), (0, 0, 0))
    assert isinstance(step, Step) and step.goals == ("b", "a")
    for name in ("distance", "bearing", "angle", "approach_speed", "path_length"):
        assert getattr(step, name).dtype == np.float64 and getattr(step, name).shape == (2,)
    np.testing.assert_allclose(step.distance, [1.0, 2.0])


def test_needs_a_goal():
    with pytest.raises(ValueError):
        FeatureStage({})


def test_step_arrays_are_read_only_so_estimators_cannot_change_each_others_input():
    step = FeatureStage(GOALS).step(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    for name in ("distance", "bearing", "angle", "approach_speed", "path_length"):
        with pytest.raises(ValueError):
            getattr(step, name)[0] = 0.0


@pytest.mark.parametrize("pose, velocity", [((math.nan, 5.0, 0.0), (0.0, 0.0, 0.0)), ((1.0, 2.0, 0.0), (math.inf, 0.0, 0.0))])
def test_a_pose_or_velocity_that_is_not_finite_is_refused(pose, velocity):
    with pytest.raises(ValueError, match="must be finite"):
        FeatureStage(GOALS).step(0.0, pose, velocity)


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf, 1e16])
def test_a_time_that_is_not_finite_or_beyond_any_clock_is_refused(t):
    """mloii-bayes divided by zero inside its compiled row kernel on such times."""
    with pytest.raises(ValueError, match=r"expected a finite time within ±1e\+10 s"):
        FeatureStage(GOALS).step(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_goal_positions_that_are_not_finite_are_refused():
    with pytest.raises(ValueError, match="goal positions must be finite"):
        FeatureStage({"a": (math.nan, 0.0), "b": (1.0, 1.0)})


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf"), 2e9, 1e-11])
def test_an_update_rate_without_a_grid_is_bad_input(rate):
    """inf and rates over 1e9 Hz (a period under the grid's 1 ns) were a ZeroDivisionError, and
    1e-11 Hz (a period beyond int64) an OverflowError."""
    from testbed.errors import InputError
    from testbed.observe import update_indices

    with pytest.raises(InputError, match=r"rate: expected a rate from 1e-9 to 1e9 Hz, got "):
        update_indices(np.arange(5) * 0.02, rate)
    assert list(update_indices(np.arange(5) * 1e-9, 1e9)) == [0, 1, 2, 3, 4]  # one sample per 1 ns


def _grid_indices(t: np.ndarray, rate: float) -> np.ndarray:
    """The definition, built on the whole grid: the latest sample at or before each multiple of 1/rate."""
    ns = np.round((t - t[0]) * 1e9).astype(np.int64)
    grid = np.arange(0, int(ns[-1]) + 1, int(round(1e9 / rate)), dtype=np.int64)
    return np.unique(np.searchsorted(ns, grid, side="right") - 1)


def test_update_indices_are_the_latest_sample_at_each_grid_time_without_building_the_grid():
    """Random sample times (repeats, gaps, jitter) and rates: the same indices as the grid gives;
    a rate of 1e9 Hz over a 23 s trial needed a 170 GiB grid."""
    from testbed.observe import update_indices

    rng = np.random.default_rng(0)
    for _ in range(300):
        steps = rng.choice([0.0, 0.02, 0.05, 0.1, 0.33, 1.7], size=int(rng.integers(1, 60)))
        t = 3.0 + np.cumsum(np.r_[0.0, steps[1:]]) + rng.normal(0, 1e-4, len(steps)) * (rng.random() < 0.5)
        t = np.maximum.accumulate(t)
        for rate in (0.5, 3.0, 10.0, 50.0, 1000.0):
            assert np.array_equal(update_indices(t, rate), _grid_indices(t, rate)), (t, rate)
    t = np.arange(1142) * 0.02
    assert np.array_equal(update_indices(t, 1e9), np.arange(1142))
