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
  and 3 s, divided by that window (from the first step, still divided by the whole window,
  while the trial is younger than it);
  `progress`: covered since the first step; `progress_fraction`: that over max(1 m, the first
  step's path length).
- `closest`: the smallest distance to g so far; `reached`: 1 once it is below
  `world.REACH_RADIUS` (the radius at which a trial counts a goal as reached);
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

Without a pose (a feature log without pose columns) the heading and the speed are unknown:
`path_*` fall back to the straight-line values and `speed` reads 0; `via`, `via_path_length`
and `beyond` read NO_GOAL unless the context gives the goal positions (`score --world`), and
without maps or a pose `steer` reads 0.

The row is computed by one numba-compiled function over the trial's history arrays: in Python
floats it cost about half of an update (see docs/benchmarks.md).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from testbed.features import goal_positions
from testbed.jit import compiled
from testbed.world import REACH_RADIUS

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
N_FEATURES = len(FEATURES)
NO_GOAL = 1e3
WINDOWS = (0.5, 1.0, 3.0)
HISTORY = 64  # the rows of history a trial starts with


NO_DIRECTION = np.empty((0, 2))  # the path gradients without maps or a pose
NO_PATHS = np.empty((0, 0))  # the goal-to-goal path lengths while the goal positions are unknown


@compiled
def relative_to_others(x: np.ndarray) -> np.ndarray:
    """Each value minus the largest of the other values (0 for a single value)."""
    n = x.shape[0]
    out = np.zeros(n)
    if n == 1:
        return out
    top, second = (x[0], x[1]) if x[0] >= x[1] else (x[1], x[0])
    for i in range(2, n):
        if x[i] > top:
            top, second = x[i], top
        elif x[i] > second:
            second = x[i]
    for i in range(n):
        out[i] = x[i] - (second if x[i] >= top else top)
    return out


@compiled
def smallest_of_others(x: np.ndarray) -> np.ndarray:
    """The smallest of the other values, for each value (NO_GOAL for a single value)."""
    n = x.shape[0]
    out = np.full(n, NO_GOAL)
    if n == 1:
        return out
    low, second = (x[0], x[1]) if x[0] <= x[1] else (x[1], x[0])
    for i in range(2, n):
        if x[i] < low:
            low, second = x[i], low
        elif x[i] < second:
            second = x[i]
    for i in range(n):
        out[i] = second if x[i] <= low else low
    return out


@compiled
def _row_kernel(k, t, path_length, d, angle, approach, speed, gradient, yaw, moving, vx, vy, between,
                times, lengths, angles, cos_sums, yaws, closest, first_scale):
    """Record step k (time t) in the history arrays and return its rows (n_goals, len(FEATURES)).

    `gradient` (n_goals, 2) holds the path gradients, or no row without maps or a pose; `yaw` is
    NaN without a pose; `between[h, g]` the goal-to-goal path lengths, or no row when unknown.
    """
    n = d.shape[0]
    out = np.empty((n, N_FEATURES))
    # The steps 0.5, 1 and 3 s back (the first while the trial is younger): recording this step
    # below does not move them.
    recorded = times[:k]
    i05 = max(0, np.searchsorted(recorded, t - WINDOWS[0] + 1e-9, side="right") - 1)
    i1 = max(0, np.searchsorted(recorded, t - WINDOWS[1] + 1e-9, side="right") - 1)
    i3 = max(0, np.searchsorted(recorded, t - WINDOWS[2] + 1e-9, side="right") - 1)
    P = lengths[k]
    for g in range(n):
        # An unreachable goal (an infinite path length, which feature logs may hold) counts as
        # NO_GOAL metres away: the forest takes finite rows only.
        P[g] = NO_GOAL if NO_GOAL < path_length[g] else path_length[g]
    path_cos, path_speed, path_angle, steer = out[:, 4], out[:, 5], out[:, 21], out[:, 31]  # written in place
    if gradient.shape[0] == 0:
        for g in range(n):
            path_cos[g], path_angle[g], path_speed[g], steer[g] = math.cos(angle[g]), angle[g], approach[g], 0.0
    else:
        c, s = math.cos(yaw), math.sin(yaw)
        yaw_back = yaws[i05] if k else math.nan  # the heading 0.5 s ago
        cb, sb = (c, s) if math.isnan(yaw_back) else (math.cos(yaw_back), math.sin(yaw_back))
        for g in range(n):
            gx, gy = gradient[g, 0], gradient[g, 1]
            norm = max(math.hypot(gx, gy), 1e-9)  # 0 at a goal: the direction is then 0
            ux, uy = gx / norm, gy / norm  # minus the unit direction the path leaves in
            cos = -(ux * c + uy * s)
            here = abs(math.atan2(ux * s - uy * c, cos))
            path_cos[g], path_angle[g] = cos, here
            path_speed[g] = -(ux * vx + uy * vy) if moving else approach[g]
            steer[g] = here - abs(math.atan2(ux * sb - uy * cb, -(ux * cb + uy * sb)))
    if not k:
        for g in range(n):
            first_scale[g] = 1.0 / max(P[g], 1.0)
        cos_sums[0] = path_cos
    else:
        cos_sums[k] = cos_sums[k - 1] + path_cos
    angles[k] = path_angle
    times[k] = t
    yaws[k] = yaw
    one_second = np.searchsorted(times[:k + 1], t - 1.0 + 1e-9, side="right")
    count = k + 1 - one_second
    nearest = P.min()
    for g in range(n):
        closest[g] = min(closest[g], d[g])
        p = P[g]
        covered = lengths[0, g] - p
        # Columns in FEATURES order; the comments name them.
        out[g, 0], out[g, 1], out[g, 2], out[g, 3] = p, d[g], angle[g], approach[g]  # path_length .. approach_speed
        out[g, 6], out[g, 7] = (lengths[i1, g] - p) / WINDOWS[1], (lengths[i3, g] - p) / WINDOWS[2]  # progress_1s, progress_3s
        out[g, 8], out[g, 9] = covered, covered * first_scale[g]  # progress, progress_fraction
        out[g, 11] = p - nearest  # rel_path_length
        out[g, 14], out[g, 15], out[g, 16] = speed, closest[g], d[g] - closest[g]  # speed, closest, retreat
        out[g, 17] = (lengths[i05, g] - p) / WINDOWS[0]  # progress_0.5s
        if one_second:  # path_cos_1s
            out[g, 18] = (cos_sums[k, g] - cos_sums[one_second - 1, g]) / count
        else:
            out[g, 18] = cos_sums[k, g] / count
        out[g, 19] = path_angle[g] - angles[i05, g]  # turn
        out[g, 23] = 1.0 if closest[g] < REACH_RADIUS else 0.0  # reached
    out[:, 10] = relative_to_others(out[:, 6])  # rel_progress_1s
    out[:, 12] = relative_to_others(path_cos)  # rel_path_cos
    out[:, 13] = relative_to_others(out[:, 8])  # rel_progress
    out[:, 20] = relative_to_others(out[:, 7])  # rel_progress_3s
    out[:, 22] = relative_to_others(path_speed)  # rel_path_speed
    out[:, 24], out[:, 25] = smallest_of_others(closest), smallest_of_others(d)  # others_closest, others_distance
    out[:, 29] = angle - smallest_of_others(angle) if n > 1 else np.zeros(1)  # rel_angle
    out[:, 30] = relative_to_others(approach)  # rel_approach_speed
    # via, via_path_length, beyond
    if between.shape[0] == 0:
        out[:, 26:29] = NO_GOAL
    else:  # min-plus over the goals
        for g in range(n):
            p = P[g]
            best, at = P[0] + between[0, g], 0  # to g by way of each h: the first shortest
            for h in range(1, n):
                through = P[h] + between[h, g]
                if through < best:
                    best, at = through, h
            out[g, 26], out[g, 27] = best - p, P[at]
            beyond = (p + between[g, 0]) - P[0]  # (p + G[g][h]) - P[h]
            for h in range(1, n):
                beyond = min(beyond, (p + between[g, h]) - P[h])
            out[g, 28] = beyond
    return out


def compile_rows() -> None:
    """Compile the row kernel now (or load it from numba's cache), so that no update waits for
    it: in a fresh environment that takes several seconds."""
    from testbed.features import FeatureStage

    goals = {"a": (1.0, 0.0), "b": (0.0, 1.0)}
    features = GoalFeatures()
    features.reset(list(goals), goals)
    features.rows(FeatureStage(goals).step(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))


class GoalFeatures:
    """Turns the steps of one trial into per-goal feature rows; `reset` before each trial."""

    def reset(self, goals: Sequence[str], positions: Mapping[str, tuple[float, float]] | None = None,
              maps: WorldMaps | None = None) -> None:
        """Start a trial over `goals`; `positions` and `maps` as the estimator's context gives them."""
        if maps is not None:
            maps.check_goals(goals, positions)
        self.n = n = len(goals)
        self.maps = maps
        self.positions = None if positions is None else [tuple(map(float, positions[g])) for g in goals]
        self.between: np.ndarray | None = None
        # Per recorded step (the first and the last few seconds': `_make_room`): time, heading
        # (NaN without a pose), path lengths, path angles and the running sum of path_cos.
        self.k = 0
        self.times = np.empty(HISTORY)
        self.yaws = np.empty(HISTORY)
        self.lengths, self.angles, self.cos_sums = (np.empty((HISTORY, n)) for _ in range(3))
        self.closest = np.full(n, math.inf)
        self.first_scale = np.empty(n)
        self.last_pose: tuple[float, float, float] | None = None

    def _make_room(self) -> None:
        """Room for one more step in the full history arrays: drop the steps no window can reach
        any more (all but the first and those from the last one at least 3 s back), so a long
        run keeps a few seconds of history; double the arrays when that would drop few steps."""
        k = self.k
        start = int(np.searchsorted(self.times[:k], self.times[k - 1] - WINDOWS[-1] + 1e-9, side="right")) - 1
        keep = np.r_[0, np.arange(max(start, 1), k)]
        size = max(HISTORY, 2 * len(keep))
        for name in ("times", "yaws", "lengths", "angles", "cos_sums"):
            old = getattr(self, name)
            new = np.empty((size,) + old.shape[1:])
            new[:len(keep)] = old[keep]
            setattr(self, name, new)
        self.k = len(keep)

    def _goal_paths(self, step: Step) -> np.ndarray:
        """G[h, g], the path length from goal h to goal g (NO_GOAL added for h == g), once the
        goal positions are known; no row before."""
        if self.between is None:
            xy = self.positions
            if xy is None and step.pose is not None:
                xy = goal_positions(step.pose, step.distance, step.bearing).tolist()
            if xy is None:
                return NO_PATHS
            if self.maps is not None:
                between = np.array([self.maps.path_lengths(gx, gy) for gx, gy in xy])
            else:
                between = np.array([[math.hypot(hx - gx, hy - gy) for gx, gy in xy] for hx, hy in xy])
            between[np.diag_indices(self.n)] += NO_GOAL
            self.between = between
        return self.between

    def _speed(self, step: Step) -> float:
        if step.velocity is not None:
            return math.hypot(step.velocity[0], step.velocity[1])
        if step.pose is None or self.last_pose is None or not self.k or step.t <= self.times[self.k - 1]:
            return 0.0
        last_t = float(self.times[self.k - 1])
        return math.hypot(step.pose[0] - self.last_pose[0], step.pose[1] - self.last_pose[1]) / (step.t - last_t)

    def rows(self, step: Step) -> np.ndarray:
        """The feature rows (n_goals, len(FEATURES)) of `step`, in FEATURES order."""
        if len(step.path_length) != self.n:  # the compiled row does not check its indices
            raise ValueError(f"a step over {len(step.path_length)} goals for features reset over {self.n} "
                             "(a step of another trial than the one reset?)")
        if self.k == len(self.times):
            self._make_room()
        pose, velocity = step.pose, step.velocity
        gradient, yaw = NO_DIRECTION, math.nan
        if pose is not None:
            yaw = float(pose[2])
            if self.maps is not None:
                gradient = np.array(self.maps.path_gradients(pose[0], pose[1]))
        vx, vy = (float(velocity[0]), float(velocity[1])) if velocity is not None else (0.0, 0.0)
        out = _row_kernel(self.k, float(step.t), step.path_length, step.distance, step.angle, step.approach_speed,
                          self._speed(step), gradient, yaw, velocity is not None, vx, vy, self._goal_paths(step),
                          self.times, self.lengths, self.angles, self.cos_sums, self.yaws, self.closest,
                          self.first_scale)
        self.k += 1
        self.last_pose = pose
        return out
