"""The shared per-goal feature stage: computed once per update step, handed to every estimator.

Angles are radians; `bearing` is the signed angle of the goal in the robot frame (positive to
the left, in [-pi, pi)), `angle` its absolute value. `approach_speed` is the world-frame
velocity projected on the unit vector robot -> goal (positive when closing in; 0 at the goal).
`path_length` is the geodesic (obstacle-avoiding) distance from the world's maps, or the
straight-line distance when there are no maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

if TYPE_CHECKING:
    from testbed.maps import WorldMaps

TWO_PI = 2.0 * math.pi
# Seconds since 1970 reach it in 2286; at 1e16 the float's spacing is 2 s, and the 1 s windows of
# the features built from `t` would hold no step.
MAX_TIME = 1e10


@dataclass(frozen=True, slots=True)
class Indication:
    """An explicit indication by the operator: a point (x, y) in the world frame."""

    x: float
    y: float


STEP_FEATURES = ("distance", "bearing", "angle", "approach_speed", "path_length")
"""The per-goal arrays of a Step, in a feature log's column order."""


@dataclass(frozen=True, slots=True)
class Step:
    """The features of one update step; per-goal arrays are float64, in goal order, read-only
    (one step is shared by every estimator)."""

    t: float
    goals: tuple[str, ...]
    distance: np.ndarray
    bearing: np.ndarray
    angle: np.ndarray
    approach_speed: np.ndarray
    path_length: np.ndarray
    pose: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] | None = None
    scan: np.ndarray | None = None
    events: tuple[Indication, ...] = ()


def goal_positions(pose: Sequence[float] | np.ndarray, distance: np.ndarray, bearing: np.ndarray) -> np.ndarray:
    """(n, 2) goal positions implied by a robot pose (x, y, yaw) and the goals' distances and
    bearings: what a feature log or an API caller without the world has of them."""
    x, y, yaw = pose
    heading = yaw + bearing
    return np.column_stack([x + distance * np.cos(heading), y + distance * np.sin(heading)])


class FeatureStage:
    """Per-goal features from the robot's pose and velocity, for a fixed ordered set of goals."""

    def __init__(self, goals: dict[str, tuple[float, float]], maps: WorldMaps | None = None):
        if not goals:
            raise ValueError("FeatureStage needs at least one goal")
        self.goals = tuple(goals)
        if maps is not None:
            maps.check_goals(self.goals, goals)
        self.maps = maps
        xy = np.array([goals[g] for g in self.goals], dtype=float)
        if not np.isfinite(xy).all():
            raise ValueError(f"goal positions must be finite, got {dict(zip(self.goals, xy.tolist()))}")
        self._gx = xy[:, 0].copy()
        self._gy = xy[:, 1].copy()

    def step(
        self,
        t: float,
        pose: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        scan: np.ndarray | None = None,
        events: Iterable[Indication] = (),
    ) -> Step:
        """Features at time `t` for robot `pose` (x, y, yaw) and world `velocity` (vx, vy, omega)."""
        x, y, yaw = pose
        vx, vy = velocity[0], velocity[1]
        if not all(map(math.isfinite, (x, y, yaw, vx, vy))):
            raise ValueError(f"pose {tuple(pose)} and velocity {tuple(velocity)} must be finite")
        if not abs(t) <= MAX_TIME:
            raise ValueError(f"t = {t!r} s: expected a finite time within ±{MAX_TIME:g} s")
        dx = self._gx - x
        dy = self._gy - y
        distance = np.hypot(dx, dy)
        bearing = (np.arctan2(dy, dx) - (yaw - math.pi)) % TWO_PI - math.pi
        bearing[bearing >= math.pi] -= TWO_PI  # % gives 2 pi for tiny negative numbers
        # geometry.wrap's rule, in place; rounded as the shipped models' training features were
        # At a goal dx = dy = 0, so the projection is 0 whatever the floor on the divisor.
        approach = (dx * vx + dy * vy) / np.maximum(distance, 1e-12)
        path_length = distance if self.maps is None else self.maps.path_lengths(x, y)
        angle = np.abs(bearing)
        # One step is handed to every estimator: none may change what the others see.
        for array in (distance, bearing, angle, approach, path_length):
            array.setflags(write=False)
        return Step(
            float(t), self.goals, distance, bearing, angle, approach, path_length,
            (float(x), float(y), float(yaw)), (float(vx), float(vy), float(velocity[2])),
            scan, tuple(events),
        )
