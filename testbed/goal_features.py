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
WINDOW_ARRAY = np.array(WINDOWS)[:, None]


def relative_to_others(x: np.ndarray) -> np.ndarray:
    """x minus the largest value among the other entries along the last axis (0 for one entry)."""
    if x.shape[-1] == 1:
        return np.zeros_like(x)
    ordered = np.sort(x, axis=-1)
    top, second = ordered[..., -1:], ordered[..., -2:-1]
    return x - np.where(x >= top, second, top)


def smallest_of_others(x: np.ndarray) -> np.ndarray:
    """The smallest value among the other entries along the last axis (NO_GOAL for one entry)."""
    if x.shape[-1] == 1:
        return np.full_like(x, NO_GOAL)
    ordered = np.sort(x, axis=-1)
    low, second = ordered[..., :1], ordered[..., 1:2]
    return np.where(x <= low, second, low)


def _index(*names: str) -> list[int]:
    return [FEATURES.index(n) for n in names]


# Where the rel_* and others_* features come from, and where they go.
RELATIVE_FROM = _index("progress_1s", "path_cos", "progress", "progress_3s", "path_speed")
RELATIVE_TO = _index("rel_progress_1s", "rel_path_cos", "rel_progress", "rel_progress_3s", "rel_path_speed")
OTHERS_FROM = _index("closest", "distance")
OTHERS_TO = _index("others_closest", "others_distance")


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
        # Per recorded step: path lengths, path angles and the running sum of path_cos.
        self.history = np.empty((64, 3, self.n))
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
        norm = np.maximum(np.hypot(gradient[:, 0], gradient[:, 1]), 1e-9)  # 0 at a goal: u = 0
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = (0.0, 0.0) if step.velocity is None else step.velocity[:2]
        # Unit path direction u = -gradient / norm against heading, its normal and the velocity.
        dots = (gradient / norm[:, None]) @ np.array([[c, s, vx], [s, -c, vy]])
        path_cos = -dots[:, 0]
        path_angle = np.abs(np.arctan2(dots[:, 1], path_cos))
        path_speed = np.asarray(step.approach_speed) if step.velocity is None else -dots[:, 2]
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
        k = len(self.times)
        if k == len(self.history):
            self.history = np.concatenate([self.history, np.empty_like(self.history)])
        h = self.history
        h[k, 0] = P
        h[k, 1] = path_angle
        if k:
            np.add(h[k - 1, 2], path_cos, out=h[k, 2])
        else:
            h[k, 2] = path_cos
        self.times.append(t)
        self.last_pose = step.pose
        np.minimum(self.closest, d, out=self.closest)
        if not k:
            self.first_scale = 1.0 / np.maximum(P, 1.0)
        first = h[0, 0]
        back = [self._back(t, w) for w in WINDOWS]
        progress = (h[back, 0] - P) / WINDOW_ARRAY
        covered = first - P
        one_second = bisect.bisect_right(self.times, t - 1.0 + 1e-9)
        since = h[k, 2] - h[one_second - 1, 2] if one_second else h[k, 2]
        path_cos_1s = since / (k + 1 - one_second)
        turn = path_angle - h[back[0], 1]
        G = self._goal_paths(step)
        out = np.empty((len(FEATURES), self.n))
        (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8], out[9], out[11], out[14],
         out[15], out[16], out[17], out[18], out[19], out[21], out[23]) = (
            P, d, step.angle, step.approach_speed, path_cos, path_speed, progress[1], progress[2], covered,
            covered * self.first_scale, P - P.min(), speed, self.closest, d - self.closest, progress[0],
            path_cos_1s, turn, path_angle, self.closest < REACH_RADIUS)
        out[RELATIVE_TO] = relative_to_others(out[RELATIVE_FROM])
        out[OTHERS_TO] = smallest_of_others(out[OTHERS_FROM])
        if G is None:
            out[26:29] = NO_GOAL
        else:
            through = P[:, None] + G  # [h, g]: to g by way of h
            best = through.argmin(axis=0)
            out[26] = through.min(axis=0) - P
            out[27] = P[best]
            out[28] = (through - P[None, :]).min(axis=1)
        return out.T
