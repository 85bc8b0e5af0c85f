"""Per-goal features that do not depend on how many goals there are: one row per goal, so one
model scores any number of goals in any layout (the `mloii-bayes` estimator).

`GoalFeatures` follows a trial step by step (it keeps the history the windowed features need)
and turns each `Step` into an array (n_goals, len(FEATURES)). Per goal g, in metres, seconds
and radians:

- `path_length`, `distance`, `angle`, `approach_speed`: the shared stage's features.
- `path_cos`, `path_angle`: the cosine and the angle between the robot's heading and the
  direction the shortest path to g leaves in; `path_speed`: the velocity along that direction
  (+ closing in). Without maps the path is the straight line, so these are cos(angle), angle
  and approach_speed.
- `progress_0.5s`, `progress_1s`, `progress_3s`: path length to g covered over the last 0.5, 1
  and 3 s, per second (from the first step while the trial is younger than the window);
  `progress`: covered since the first step; `progress_fraction`: that over max(1 m, the first
  step's path length).
- `closest`: the smallest distance to g so far; `reached`: 1 once it is below REACH_RADIUS;
  `retreat`: distance minus closest; `others_closest`, `others_distance`: the smallest
  `closest` and `distance` over the other goals.
- `via`: how much longer a path to g through another goal h is than the shortest (about 0 when
  the way to g passes h), and `via_path_length`: that h's path length; `beyond`: the least
  P_g + G(g, h) - P_h over the other goals (about 0 when some goal h lies beyond g). G is the
  goal-to-goal path length (straight line without maps).
- `speed`: the robot's speed; `path_cos_1s`: path_cos averaged over the last second;
  `turn`: the change of path_angle over the last 0.5 s (negative: turning towards g).
- `rel_*`: the feature minus its largest value over the other goals (0 with one goal), for
  path_cos, path_speed, progress_1s, progress_3s and progress; `rel_path_length`: path length
  minus the smallest one.

Without a pose (a feature log without pose columns) the goal positions, the heading and the
speed are unknown: `path_*` fall back to the straight-line values, `speed` reads 0, and
`via`, `beyond` read NO_GOAL.
"""

from __future__ import annotations

import bisect
import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:
    from testbed.features import Step
    from testbed.maps import WorldMaps

FEATURES = (
    "path_length", "distance", "angle", "approach_speed", "path_cos", "path_speed",
    "progress_1s", "progress_3s", "progress", "progress_fraction", "rel_progress_1s",
    "rel_path_length", "rel_path_cos", "rel_progress", "speed", "closest", "retreat",
    "progress_0.5s", "path_cos_1s", "turn", "rel_progress_3s", "path_angle", "rel_path_speed",
    "reached", "others_closest", "others_distance", "via", "via_path_length", "beyond",
)
REACH_RADIUS = 0.7
NO_GOAL = 1e3
WINDOWS = (0.5, 1.0, 3.0)


def relative_to_others(x: np.ndarray) -> np.ndarray:
    """x minus the largest value among the other entries (0 for a single entry)."""
    if x.shape[0] == 1:
        return np.zeros(1)
    top = int(np.argmax(x))
    rest = np.delete(x, top)
    others = np.full(x.shape[0], x[top])
    others[top] = rest.max()
    return x - others


def smallest_of_others(x: np.ndarray) -> np.ndarray:
    """The smallest value among the other entries (NO_GOAL for a single entry)."""
    if x.shape[0] == 1:
        return np.full(1, NO_GOAL)
    low = int(np.argmin(x))
    others = np.full(x.shape[0], x[low])
    others[low] = np.delete(x, low).min()
    return others


class GoalFeatures:
    """Turns the steps of one trial into per-goal feature rows; `reset` before each trial."""

    def reset(self, goals: Sequence[str], positions: dict[str, tuple[float, float]] | None = None,
              maps: WorldMaps | None = None) -> None:
        """Start a trial over `goals`; `positions` and `maps` as the estimator's context gives them."""
        self.n = len(goals)
        self.maps = maps
        self.positions = None if positions is None else np.array([positions[g] for g in goals], dtype=float)
        self.between: np.ndarray | None = None
        self.times: list[float] = []
        self.lengths: list[np.ndarray] = []
        self.angles: list[np.ndarray] = []
        self.cos_sums: list[np.ndarray] = [np.zeros(self.n)]
        self.closest = np.full(self.n, np.inf)
        self.last_pose: tuple[float, float, float] | None = None
        self.mask = np.where(np.eye(self.n, dtype=bool), NO_GOAL, 0.0)

    def _goal_paths(self, step: Step) -> np.ndarray | None:
        """G[h, g], the path length from goal h to goal g, once the goal positions are known."""
        if self.between is None:
            xy = self.positions
            if xy is None and step.pose is not None:
                x, y, yaw = step.pose
                heading = yaw + step.bearing
                xy = np.column_stack([x + step.distance * np.cos(heading), y + step.distance * np.sin(heading)])
            if xy is None:
                return None
            if self.maps is not None:
                self.between = np.stack([self.maps.path_lengths(gx, gy) for gx, gy in xy])
            else:
                self.between = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
            self.between = self.between + self.mask
        return self.between

    def _direction(self, step: Step) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """path_cos, path_angle and path_speed of every goal."""
        if self.maps is None or step.pose is None:
            return np.cos(step.angle), np.asarray(step.angle), np.asarray(step.approach_speed)
        x, y, yaw = step.pose
        _, gradient = self.maps.path_gradients(x, y)
        norm = np.hypot(gradient[:, 0], gradient[:, 1])
        norm[norm < 1e-9] = 1.0
        gx, gy = gradient[:, 0] / norm, gradient[:, 1] / norm
        c, s = math.cos(yaw), math.sin(yaw)
        path_cos = -(gx * c + gy * s)
        path_angle = np.abs(np.arctan2(gx * s - gy * c, path_cos))
        if step.velocity is None:
            path_speed = np.asarray(step.approach_speed)
        else:
            path_speed = -(gx * step.velocity[0] + gy * step.velocity[1])
        return path_cos, path_angle, path_speed

    def _speed(self, step: Step) -> float:
        if step.velocity is not None:
            return math.hypot(step.velocity[0], step.velocity[1])
        if step.pose is None or self.last_pose is None or not self.times or step.t <= self.times[-1]:
            return 0.0
        return math.hypot(step.pose[0] - self.last_pose[0], step.pose[1] - self.last_pose[1]) / (step.t - self.times[-1])

    def _back(self, t: float, window: float) -> int:
        """Index of the latest recorded step at or before t - window (the first if none)."""
        return max(0, bisect.bisect_right(self.times, t - window + 1e-9) - 1)

    def rows(self, step: Step) -> np.ndarray:
        """The feature rows (n_goals, len(FEATURES)) of `step`, in FEATURES order."""
        t = step.t
        P = np.asarray(step.path_length)
        d = np.asarray(step.distance)
        speed = self._speed(step)
        path_cos, path_angle, path_speed = self._direction(step)
        self.times.append(t)
        self.lengths.append(P)
        self.angles.append(path_angle)
        self.cos_sums.append(self.cos_sums[-1] + path_cos)
        self.last_pose = step.pose
        np.minimum(self.closest, d, out=self.closest)
        k = len(self.times)
        first = self.lengths[0]
        progress = [(self.lengths[self._back(t, w)] - P) / w for w in WINDOWS]
        covered = first - P
        one_second = bisect.bisect_right(self.times, t - 1.0 + 1e-9)
        path_cos_1s = (self.cos_sums[k] - self.cos_sums[one_second]) / (k - one_second)
        turn = path_angle - self.angles[self._back(t, 0.5)]
        G = self._goal_paths(step)
        if G is None:
            via = via_length = beyond = np.full(self.n, NO_GOAL)
        else:
            through = P[:, None] + G  # [h, g]: to g by way of h
            best = np.argmin(through, axis=0)
            via = through[best, np.arange(self.n)] - P
            via_length = P[best]
            beyond = (P[:, None] + G - P[None, :]).min(axis=1)
        out = np.empty((self.n, len(FEATURES)))
        for column, values in enumerate((
            P, d, step.angle, step.approach_speed, path_cos, path_speed,
            progress[1], progress[2], covered, covered / np.maximum(first, 1.0), relative_to_others(progress[1]),
            P - P.min(), relative_to_others(path_cos), relative_to_others(covered), speed, self.closest, d - self.closest,
            progress[0], path_cos_1s, turn, relative_to_others(progress[2]), path_angle, relative_to_others(path_speed),
            self.closest < REACH_RADIUS, smallest_of_others(self.closest), smallest_of_others(d), via, via_length, beyond,
        )):
            out[:, column] = values
        return out
