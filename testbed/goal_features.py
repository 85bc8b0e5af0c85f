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
- `closest`: the smallest distance to g so far; `reached`: 1 once it is below
  `driving.REACH_RADIUS` (the radius at which a trial counts a goal as reached);
  `retreat`: distance minus closest; `others_closest`, `others_distance`: the smallest
  `closest` and `distance` over the other goals.
- `via`: how much longer a path to g through another goal h is than the shortest (about 0 when
  the way to g passes h), and `via_path_length`: that h's path length; `beyond`: the least
  P_g + G(g, h) - P_h over the other goals (about 0 when some goal h lies beyond g). G is the
  goal-to-goal path length (straight line without maps).
- `speed`: the robot's speed; `path_cos_1s`: path_cos averaged over the last second;
  `turn`: the change of path_angle over the last 0.5 s (negative: turning towards g);
  `steer`: path_angle minus the angle between the heading of 0.5 s ago and the same path
  direction, i.e. the operator's own turn towards g (negative) or away from it, without the
  swing of the path direction that driving past a corner or a goal brings (which `turn` has).
- `rel_*`: the feature minus its largest value over the other goals (0 with one goal), for
  path_cos, path_speed, progress_1s, progress_3s, progress and approach_speed;
  `rel_path_length`: path length minus the smallest one; `rel_angle`: the angle minus the
  smallest angle of the other goals (0 with one goal).

Without a pose (a feature log without pose columns) the goal positions, the heading and the
speed are unknown: `path_*` fall back to the straight-line values, `speed` reads 0, and
`via`, `beyond` read NO_GOAL; without maps or a pose `steer` reads 0.
"""

from __future__ import annotations

import bisect
import math
from itertools import repeat
from operator import add, mul, sub
from typing import TYPE_CHECKING, Sequence

import numpy as np

from testbed.driving import REACH_RADIUS

if TYPE_CHECKING:
    from testbed.features import Step
    from testbed.maps import WorldMaps

FEATURES = (
    "path_length", "distance", "angle", "approach_speed", "path_cos", "path_speed",
    "progress_1s", "progress_3s", "progress", "progress_fraction", "rel_progress_1s",
    "rel_path_length", "rel_path_cos", "rel_progress", "speed", "closest", "retreat",
    "progress_0.5s", "path_cos_1s", "turn", "rel_progress_3s", "path_angle", "rel_path_speed",
    "reached", "others_closest", "others_distance", "via", "via_path_length", "beyond",
    "rel_angle", "rel_approach_speed", "steer",
)
NO_GOAL = 1e3
WINDOWS = (0.5, 1.0, 3.0)


def relative_to_others(x: list[float]) -> list[float]:
    """Each value minus the largest of the other values (0 for a single value)."""
    if len(x) == 1:
        return [0.0]
    ordered = sorted(x)
    top, second = ordered[-1], ordered[-2]
    return [v - (second if v >= top else top) for v in x]


def smallest_of_others(x: list[float]) -> list[float]:
    """The smallest of the other values, for each value (NO_GOAL for a single value)."""
    if len(x) == 1:
        return [NO_GOAL]
    ordered = sorted(x)
    low, second = ordered[0], ordered[1]
    return [second if v <= low else low for v in x]


class GoalFeatures:
    """Turns the steps of one trial into per-goal feature rows; `reset` before each trial.

    The goals are few (a handful of values per feature), so the row is computed with Python
    floats: numpy's per-call overhead would cost more than the arithmetic.
    """

    def reset(self, goals: Sequence[str], positions: dict[str, tuple[float, float]] | None = None,
              maps: WorldMaps | None = None) -> None:
        """Start a trial over `goals`; `positions` and `maps` as the estimator's context gives them."""
        if maps is not None:
            maps.check_goals(goals, positions)
        self.n = len(goals)
        self.maps = maps
        self.positions = None if positions is None else [tuple(map(float, positions[g])) for g in goals]
        self.between: list[list[float]] | None = None
        self.into: list[list[float]] = []
        self.times: list[float] = []
        # Per recorded step: path lengths, path angles and the running sum of path_cos.
        self.lengths: list[list[float]] = []
        self.angles: list[list[float]] = []
        self.cos_sums: list[list[float]] = []
        self.closest = [math.inf] * self.n
        self.first_scale: list[float] = []
        self.last_pose: tuple[float, float, float] | None = None
        self.yaws: list[float | None] = []

    def _goal_paths(self, step: Step) -> list[list[float]] | None:
        """G[h][g], the path length from goal h to goal g (NO_GOAL for h == g), once the goal
        positions are known."""
        if self.between is None:
            xy = self.positions
            if xy is None and step.pose is not None:
                x, y, yaw = step.pose
                xy = [(x + r * math.cos(yaw + b), y + r * math.sin(yaw + b))
                      for r, b in zip(step.distance.tolist(), step.bearing.tolist())]
            if xy is None:
                return None
            if self.maps is not None:
                between = [self.maps.path_lengths(gx, gy).tolist() for gx, gy in xy]
            else:
                between = [[math.hypot(hx - gx, hy - gy) for gx, gy in xy] for hx, hy in xy]
            for h in range(self.n):
                between[h][h] += NO_GOAL
            self.between = between
            self.into = [list(column) for column in zip(*between)]  # into[g][h] = G[h][g]
        return self.between

    def _direction(self, step: Step, angle: list[float], approach: list[float],
                   yaw_back: float | None) -> tuple[list[float], list[float], list[float], list[float]]:
        """path_cos, path_angle, path_speed and steer of every goal (`yaw_back`: the heading
        0.5 s ago, None on the first step)."""
        if self.maps is None or step.pose is None:
            return [math.cos(a) for a in angle], angle, approach, [0.0] * self.n
        x, y, yaw = step.pose
        gradient = self.maps.path_gradients(x, y)
        c, s = math.cos(yaw), math.sin(yaw)
        cb, sb = (c, s) if yaw_back is None else (math.cos(yaw_back), math.sin(yaw_back))
        moving = step.velocity is not None
        vx, vy = (step.velocity[0], step.velocity[1]) if moving else (0.0, 0.0)
        path_cos, path_angle, path_speed, steer = [], [], [], []
        for g, (gx, gy) in enumerate(gradient):
            norm = max(math.hypot(gx, gy), 1e-9)  # 0 at a goal: the direction is then 0
            ux, uy = gx / norm, gy / norm  # minus the unit direction the path leaves in
            cos = -(ux * c + uy * s)
            here = abs(math.atan2(ux * s - uy * c, cos))
            path_cos.append(cos)
            path_angle.append(here)
            path_speed.append(-(ux * vx + uy * vy) if moving else approach[g])
            steer.append(here - abs(math.atan2(ux * sb - uy * cb, -(ux * cb + uy * sb))))
        return path_cos, path_angle, path_speed, steer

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
        t, n = step.t, self.n
        # An unreachable goal (an infinite path length, which feature logs may hold) counts as
        # NO_GOAL metres away: the forest takes finite rows only.
        P = [min(p, NO_GOAL) for p in step.path_length.tolist()]
        d = step.distance.tolist()
        angle = step.angle.tolist()
        approach = step.approach_speed.tolist()
        speed = self._speed(step)
        k = len(self.times)
        # The steps 0.5, 1 and 3 s back (the first while the trial is younger): recording this
        # step below does not move them.
        i05, i1, i3 = (self._back(t, w) for w in WINDOWS)
        yaw_back = self.yaws[i05] if k else None
        path_cos, path_angle, path_speed, steer = self._direction(step, angle, approach, yaw_back)
        if not k:
            self.first_scale = [1.0 / max(p, 1.0) for p in P]
        self.cos_sums.append([a + b for a, b in zip(self.cos_sums[-1], path_cos)] if k else list(path_cos))
        self.lengths.append(P)
        self.angles.append(path_angle)
        self.times.append(t)
        self.yaws.append(None if step.pose is None else step.pose[2])
        self.last_pose = step.pose
        closest = self.closest = [min(a, b) for a, b in zip(self.closest, d)]
        first = self.lengths[0]
        b05, b1, b3 = self.lengths[i05], self.lengths[i1], self.lengths[i3]
        p05 = [(a - b) / WINDOWS[0] for a, b in zip(b05, P)]
        p1 = [(a - b) / WINDOWS[1] for a, b in zip(b1, P)]
        p3 = [(a - b) / WINDOWS[2] for a, b in zip(b3, P)]
        covered = [a - b for a, b in zip(first, P)]
        one_second = bisect.bisect_right(self.times, t - 1.0 + 1e-9)
        count = k + 1 - one_second
        latest = self.cos_sums[k]
        if one_second:
            before = self.cos_sums[one_second - 1]
            cos_1s = [(a - b) / count for a, b in zip(latest, before)]
        else:
            cos_1s = [a / count for a in latest]
        angle_back = self.angles[i05]  # 0.5 s ago
        nearest = min(P)
        rel_p1, rel_cos, rel_covered = relative_to_others(p1), relative_to_others(path_cos), relative_to_others(covered)
        rel_p3, rel_speed = relative_to_others(p3), relative_to_others(path_speed)
        rel_angle = [a - b for a, b in zip(angle, smallest_of_others(angle))] if n > 1 else [0.0]
        rel_approach = relative_to_others(approach)
        others_closest, others_distance = smallest_of_others(closest), smallest_of_others(d)
        G = self._goal_paths(step)
        if G is None:
            via = via_length = beyond = [NO_GOAL] * n
        else:  # min-plus over the goals with C-level maps: the hot spot of the row
            via, via_length, beyond = [], [], []
            for g, p in enumerate(P):
                through = list(map(add, P, self.into[g]))  # to g by way of each h
                shortest = min(through)
                via.append(shortest - p)
                via_length.append(P[through.index(shortest)])
                beyond.append(min(map(sub, map(add, repeat(p), G[g]), P)))  # (p + G[g][h]) - P[h]
        # The row of each goal, column by column in FEATURES order, turned into rows by zip.
        rows = list(zip(
            P, d, angle, approach, path_cos, path_speed, p1, p3, covered, map(mul, covered, self.first_scale),
            rel_p1, [p - nearest for p in P], rel_cos, rel_covered, repeat(speed, n), closest, map(sub, d, closest),
            p05, cos_1s, map(sub, path_angle, angle_back), rel_p3, path_angle, rel_speed,
            [float(c < REACH_RADIUS) for c in closest], others_closest, others_distance, via, via_length, beyond,
            rel_angle, rel_approach, steer,
        ))
        return np.array(rows, dtype=float)
