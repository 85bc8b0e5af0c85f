"""Synthetic operators: human-like joystick drivers with named profiles (see docs/operators.md).

An operator knows the goals and the map. It plans a route on the occupancy grid to its current
intended goal (`WorldMaps.route`) and steers along it pure-pursuit style, producing stick axes
in [-1, 1] that go through the joystick model (`testbed.joystick`). Each human imperfection is a
profile parameter: reaction delay (it steers from a delayed view of the robot, applied by the
driving loop), preferred speed, hand smoothing, lateral wander (an Ornstein-Uhlenbeck offset
from the route), corner cutting (look-ahead), slowing for turns, turning in place, overshoot at
reached goals, and short pauses that are more likely where two goals lie at similar bearings.
All randomness comes from the numpy Generator handed in, so a seed fixes the whole behaviour.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_right
from collections import deque
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from testbed.errors import InputError
from testbed.geometry import wrap
from testbed.joystick import StickConfig

if TYPE_CHECKING:
    from testbed.maps import OccupancyGrid, WorldMaps


@dataclass(frozen=True)
class Profile:
    """The parameters of one synthetic operator (times in s, distances in m, angles in rad)."""

    name: str
    description: str
    reaction_delay: float = 0.25  # perception-to-hand latency
    start_delay: tuple[float, float] = (0.3, 0.6)  # time before the first stick movement
    speed: float = 0.97  # preferred forward stick deflection
    speed_wobble: float = 0.02  # SD of a slow OU variation of that deflection
    smoothing: float = 0.15  # hand low-pass time constant
    steer_gain: float = 1.0  # pure-pursuit curvature gain
    lookahead: float = 1.2  # pure-pursuit look-ahead; longer cuts corners more
    tolerance: float = 0.05  # heading error it lets go before correcting
    wander: float = 0.15  # SD of the lateral OU offset from the route
    wander_time: float = 3.0  # correlation time of that offset
    turn_slowdown: float = 0.5  # fraction of speed shed at a heading error of turn_in_place (quadratic)
    turn_in_place: float = 1.6  # heading error above which it turns (nearly) on the spot
    turn_creep: float = 0.3  # forward stick kept while turning on the spot
    overshoot: float = 0.4  # extra time it keeps going past a reached goal before turning
    hesitation_rate: float = 0.5  # pauses per minute anywhere
    ambiguity_rate: float = 3.0  # extra pauses per minute when another goal has a similar bearing
    pause: tuple[float, float] = (0.3, 0.8)  # pause duration range
    replan_distance: float = 1.0  # re-plans when this far off its route
    detour: float = 0.08  # a new goal's route may pass a random via point adding up to this fraction
    stuck_time: float = 1.5  # backs up and re-plans after pushing this long without getting anywhere

    def params(self) -> dict:
        """The parameters as JSON has them (ranges as lists), recorded in every bag: a trial
        read back from its bag has the same `meta` as the one driven."""
        return json.loads(json.dumps(asdict(self)))


PROFILES: dict[str, Profile] = {
    p.name: p
    for p in (
        Profile(
            "p1", "steady expert: near full speed, smooth, follows the route closely",
            reaction_delay=0.22, start_delay=(0.5, 1.0), speed=0.98, smoothing=0.12, lookahead=1.0,
            wander=0.10, wander_time=3.0, turn_slowdown=0.45, overshoot=0.3, hesitation_rate=0.6,
            ambiguity_rate=3.0, detour=0.05,
        ),
        Profile(
            "p2", "fast corner-cutter: full stick, long look-ahead, overshoots goals",
            reaction_delay=0.20, start_delay=(0.6, 1.0), speed=1.0, smoothing=0.08, steer_gain=1.2,
            lookahead=1.9, tolerance=0.12, wander=0.12, wander_time=2.0, turn_slowdown=0.3, turn_in_place=1.9,
            turn_creep=0.35, overshoot=0.8, hesitation_rate=0.6, ambiguity_rate=2.0, detour=0.03,
        ),
        Profile(
            "p3", "cautious wanderer: slower, drifts off the route, hesitates between look-alike goals",
            reaction_delay=0.30, start_delay=(0.7, 1.3), speed=0.97, speed_wobble=0.04, smoothing=0.25,
            steer_gain=0.85, lookahead=1.3, wander=0.22, wander_time=4.0, turn_slowdown=0.45,
            turn_in_place=1.5, turn_creep=0.25, overshoot=0.3, hesitation_rate=1.2, ambiguity_rate=6.0,
            pause=(0.4, 1.0), detour=0.15,
        ),
        Profile(
            "p4", "late reactor: long delay, abrupt corrections, corners late",
            reaction_delay=0.36, start_delay=(0.5, 1.0), speed=0.96, speed_wobble=0.03, smoothing=0.1,
            steer_gain=1.0, lookahead=0.8, tolerance=0.2, wander=0.12, wander_time=3.0, turn_slowdown=0.5,
            turn_in_place=1.7, overshoot=0.6, hesitation_rate=0.8, ambiguity_rate=3.0,
        ),
    )
}


def get_profile(name: str, option: str = "--operator") -> Profile:
    """The named profile, or InputError naming `option` (where the name came from) and listing
    the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise InputError(f"{option}: unknown operator profile {name!r} (known: {', '.join(PROFILES)})") from None


CUT_MARGIN = 0.15
"""Clearance (m) beyond the grid's inflation an operator keeps when it cuts a corner: the
inflation covers the Husky's half-width, not its corners when it is at an angle."""


class Clearance:
    """Distance from each free grid cell to the nearest occupied one, for corner cutting."""

    _cache: dict[int, "Clearance"] = {}

    def __init__(self, grid: OccupancyGrid):
        from scipy import ndimage

        self.grid = grid
        self.distance = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution
        self.gradient = np.gradient(self.distance)  # (d/drow, d/dcol) per cell, in m per cell
        # Plain-float copies for the per-command segment tests (numpy is slow on scalars).
        self._rows, self._cols = self.distance.shape
        self._flat = self.distance.ravel().tolist()
        self._free = (~grid.occupied).ravel().tolist()
        self._origin = (float(grid.origin[0]), float(grid.origin[1]))
        self._resolution = float(grid.resolution)

    @classmethod
    def of(cls, grid: OccupancyGrid) -> "Clearance":
        """The Clearance of `grid`, made once per grid."""
        found = cls._cache.get(id(grid))
        if found is None or found.grid is not grid:
            found = cls._cache[id(grid)] = cls(grid)
        return found

    def push(self, points: np.ndarray, margin: float = 2 * CUT_MARGIN) -> np.ndarray:
        """Points moved up the clearance gradient until they keep `margin` (where they can):
        a route's corners hug the inflation, a human keeps away from the obstacle's edge."""
        points = np.array(points, dtype=float)
        rows, cols = self.distance.shape
        for _ in range(4):
            row, col = self.grid.cell_of(points)
            row, col = np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)
            d = self.distance[row, col]
            g = np.column_stack([self.gradient[1][row, col], self.gradient[0][row, col]])
            norm = np.hypot(g[:, 0], g[:, 1])
            move = (d < margin) & (d > 0) & (norm > 1e-9)
            if not move.any():
                break
            step = np.minimum(margin - d, 0.5 * margin)[move, None]
            points[move] += step * g[move] / norm[move, None]
        return points

    def straight(self, p: np.ndarray, q: np.ndarray, margin: float = CUT_MARGIN) -> bool:
        """The segment p-q keeps `margin` from the occupied cells, beyond its first 0.3 m
        (the robot's own surroundings, which it is already in)."""
        return self.straight_xy(float(p[0]), float(p[1]), float(q[0]), float(q[1]), margin)

    def straight_xy(self, px: float, py: float, qx: float, qy: float, margin: float = CUT_MARGIN) -> bool:
        """`straight` on plain floats: samples the segment like np.linspace from 0.3 m to q at
        two cells per sample and stops at the first sample short of `margin` or off the grid."""
        dx, dy = qx - px, qy - py
        length = float(np.hypot(dx, dy))  # libm hypot, as the array version: math.hypot may differ in the last bit
        ox, oy = self._origin
        res = self._resolution
        rows, cols = self._rows, self._cols
        if length <= 0.3:
            row, col = math.floor((qy - oy) / res), math.floor((qx - ox) / res)
            return 0 <= row < rows and 0 <= col < cols and self._free[row * cols + col]
        start = 0.3 / length
        div = max(2, int(math.ceil((length - 0.3) / (2 * res))) + 1) - 1
        delta = 1.0 - start
        step = delta / div
        flat = self._flat
        for k in range(div + 1):
            # np.linspace's arithmetic, last sample exactly 1
            u = 1.0 if k == div else (k * step if step != 0 else k / div * delta) + start
            row, col = math.floor((py + u * dy - oy) / res), math.floor((px + u * dx - ox) / res)
            if row < 0 or col < 0 or row >= rows or col >= cols or flat[row * cols + col] < margin:
                return False
        return True


class SyntheticOperator:
    """Drives towards one goal at a time: call `set_goal` when the intent changes and `act`
    at the command rate with the (delayed) robot pose it perceives."""

    def __init__(self, profile: Profile, maps: WorldMaps, rng: np.random.Generator, command_dt: float,
                 stick: StickConfig = StickConfig()):
        self.profile = profile
        self.stick = stick
        self.maps = maps
        self.rng = rng
        self.dt = command_dt
        self.goal_names = list(maps.goals)
        self.goal_xy = np.array([maps.goals[g] for g in self.goal_names], dtype=float)
        self.clearance = Clearance.of(maps.grid)
        self.goal: int | None = None
        self.route = np.zeros((0, 2))
        self.start_time = float(rng.uniform(*profile.start_delay))
        self.hold_until = -math.inf
        self.pause_until = -math.inf
        self.last_pause = -math.inf
        self.turning = False
        self.correcting = False
        self.reverse_until = -math.inf
        self.backups = 0  # how often it backed up from an obstacle it was pressed against
        self.progress: deque = deque()  # (t, x, y, distance the stick asked for) over stuck_time
        self.asked = 0.0  # their sum
        self.wander = float(rng.normal(0.0, profile.wander))
        self.speed_ou = 0.0
        self.hand = [0.0, 0.0]
        self._alpha = math.exp(-command_dt / max(profile.smoothing, 1e-9))

    # ------------------------------------------------------------------ intent

    def set_goal(self, goal: int, pose: tuple[float, float, float], t: float, hold: float = 0.0) -> None:
        """Switch to `goal` and re-plan from `pose`; keep the stick where it is for `hold` s
        (the overshoot past a goal just reached)."""
        self.goal = goal
        self.hold_until = t + hold
        self._plan(pose, via=self._via_point(pose))

    def _via_point(self, pose: tuple[float, float, float], candidates: int = 24) -> np.ndarray | None:
        """A random point the operator chooses to pass on its way to the new goal: in sight,
        making progress, and costing at most a random fraction (up to `detour`) of extra path
        length, so trials differ in how they go round obstacles, as people's do."""
        if self.profile.detour <= 0.0:
            return None
        here = np.array(pose[:2], dtype=float)
        direct = float(self.maps.path_lengths(here[0], here[1])[self.goal])
        budget = direct * (1.0 + float(self.rng.uniform(0.0, self.profile.detour)))
        radius = min(6.0, 0.7 * direct)
        r = radius * np.sqrt(self.rng.uniform(0.1, 1.0, candidates))
        a = self.rng.uniform(-math.pi, math.pi, candidates)
        points = here + np.column_stack([r * np.cos(a), r * np.sin(a)])
        remaining = self.maps.path_lengths_at(points)[:, self.goal]
        cost = np.hypot(*(points - here).T) + remaining
        ok = np.flatnonzero((cost <= budget) & (remaining < direct - 1.0) & self.maps.grid.free_at(points))
        for k in self.rng.permutation(ok):
            if self.clearance.straight(here, points[k], margin=2 * CUT_MARGIN):
                return points[k]
        return None

    def _plan(self, pose: tuple[float, float, float], via: np.ndarray | None = None) -> None:
        assert self.goal is not None  # planned only once set_goal has set it
        start = pose[:2] if via is None else via
        route = np.array(self.maps.route(self.goal_names[self.goal], start[0], start[1]), dtype=float)
        if len(route) > 2:
            route[1:-1] = self.clearance.push(route[1:-1])
        if via is not None:
            route = np.vstack([pose[:2], route])
        self.route = route
        seg = np.diff(self.route, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        # plain-float segments (start, direction, floored length and its square) once per plan
        self._segments = list(zip(route[:-1, 0].tolist(), route[:-1, 1].tolist(), seg[:, 0].tolist(),
                                  seg[:, 1].tolist(), np.maximum(self.seg_len, 1e-12).tolist(),
                                  np.maximum(self.seg_len ** 2, 1e-12).tolist()))
        self._seg_len = self.seg_len.tolist()
        self._cum = self.cum.tolist()

    # ------------------------------------------------------------------ control

    def act(self, t: float, pose: tuple[float, float, float]) -> tuple[float, float]:
        """Stick axes (linear, angular) for the perceived `pose` at time `t`."""
        p = self.profile
        self._noise()
        if t < self.start_time or self.goal is None:
            return self._hand(0.0, 0.0)
        if t < self.hold_until:
            return tuple(self.hand)  # type: ignore[return-value]
        x, y, yaw = pose
        if t < self.reverse_until:
            return self._hand(-0.6, 0.0)
        if self._stuck(t, pose):
            self.backups += 1
            self.reverse_until = t + 1.0
            self._plan(pose)
            return self._hand(-0.6, 0.0)
        s, off = self._project(x, y)
        if off > p.replan_distance:
            self._plan(pose)
            s, off = 0.0, 0.0
        target, to_go = self._target(x, y, s)
        alpha = wrap(math.atan2(target[1] - y, target[0] - x) - yaw)
        # turn on the spot for large heading errors (with hysteresis), else drive and steer
        if abs(alpha) > p.turn_in_place or (self.turning and abs(alpha) > 0.5 * p.turn_in_place):
            self.turning = True
            return self._hand(p.turn_creep, math.copysign(min(1.0, 0.4 + abs(alpha)), alpha))
        self.turning = False
        if t < self.pause_until:
            return self._hand(0.0, 0.0)
        if self._hesitates(t, x, y, yaw):
            return self._hand(0.0, 0.0)
        shed = p.turn_slowdown * min(1.0, abs(alpha) / p.turn_in_place) ** 2
        linear = min(1.0, max(0.0, (p.speed + self.speed_ou) * (1.0 - shed)))
        v = self.stick.linear_scale * linear
        lookahead = max(0.3, min(p.lookahead, to_go))
        # small heading errors are let go until they exceed the tolerance, then corrected
        # until they are down to a third of it
        self.correcting = abs(alpha) > (p.tolerance / 3.0 if self.correcting else p.tolerance)
        omega = p.steer_gain * 2.0 * max(v, 0.15) * math.sin(alpha) / lookahead if self.correcting else 0.0
        return self._hand(linear, omega / self.stick.angular_scale)

    def _stuck(self, t: float, pose: tuple[float, float, float]) -> bool:
        """Pushing the stick for `stuck_time` while the robot moves less than a quarter of what
        the stick asks for (against an obstacle)."""
        p = self.profile
        step = abs(self.hand[0]) * self.stick.linear_scale * self.dt
        self.progress.append((t, pose[0], pose[1], step))
        self.asked += step
        while self.progress and self.progress[0][0] < t - p.stuck_time:
            self.asked -= self.progress.popleft()[3]
        t0, x0, y0, _ = self.progress[0]
        asked = self.asked
        if t - t0 < 0.9 * p.stuck_time or asked < 0.2 or math.hypot(pose[0] - x0, pose[1] - y0) > 0.25 * asked:
            return False
        self.progress.clear()
        self.asked = 0.0
        return True

    def _noise(self) -> None:
        """Advance the OU processes one command period (exact discretisation)."""
        p = self.profile
        a = math.exp(-self.dt / p.wander_time)
        self.wander = a * self.wander + p.wander * math.sqrt(1.0 - a * a) * float(self.rng.standard_normal())
        b = math.exp(-self.dt / 5.0)
        self.speed_ou = b * self.speed_ou + p.speed_wobble * math.sqrt(1.0 - b * b) * float(self.rng.standard_normal())

    def _hand(self, linear: float, angular: float) -> tuple[float, float]:
        """The hand follows the intended deflection with a first-order lag."""
        a = self._alpha
        self.hand[0] = a * self.hand[0] + (1.0 - a) * min(1.0, max(-1.0, linear))
        self.hand[1] = a * self.hand[1] + (1.0 - a) * min(1.0, max(-1.0, angular))
        return self.hand[0], self.hand[1]

    def _project(self, x: float, y: float) -> tuple[float, float]:
        """Arc length of the closest route point to (x, y) and the distance to it.

        The distance is libm's hypot (np.hypot), which math.hypot does not always match in the
        last bit; it is taken only for the segments whose squared distance is within 1e-9 of
        the least (rounding moves squares by ~1e-15), so the first segment of least hypot
        distance is exactly the one a full np.hypot over all segments would pick."""
        closest = []
        least = math.inf
        for k, (ax, ay, dx, dy, _, l2) in enumerate(self._segments):
            u = ((x - ax) * dx + (y - ay) * dy) / l2
            u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
            ex, ey = ax + u * dx - x, ay + u * dy - y
            sq = ex * ex + ey * ey
            closest.append((sq, k, u, ex, ey))
            if sq < least:
                least = sq
        best_k, best_u, best_d = -1, 0.0, math.inf
        bound = least * (1.0 + 1e-9)
        for sq, k, u, ex, ey in closest:
            if sq <= bound:
                d = float(np.hypot(ex, ey))
                if d < best_d:
                    best_k, best_u, best_d = k, u, d
        return self._cum[best_k] + best_u * self._seg_len[best_k], best_d

    def _point(self, s: float) -> tuple[float, float, float, float]:
        """Route point (x, y) at arc length s and the unit tangent (tx, ty) there."""
        k = min(max(bisect_right(self._cum, s) - 1, 0), len(self._segments) - 1)
        ax, ay, dx, dy, length, _ = self._segments[k]
        u = min(1.0, max(0.0, (s - self._cum[k]) / length))
        return ax + u * dx, ay + u * dy, dx / length, dy / length

    def _target(self, x: float, y: float, s: float) -> tuple[tuple[float, float], float]:
        """The look-ahead point, shifted sideways by the wander offset, that the robot can
        drive straight at with CUT_MARGIN to spare beyond the grid's inflation; shortened until
        one is found. Returns it and the route length left."""
        total = self._cum[-1]
        to_go = total - s
        if len(self.route) < 2 or to_go < 1e-9:
            gx, gy = self.goal_xy[self.goal]
            return (float(gx), float(gy)), 0.0
        ahead = min(self.profile.lookahead, to_go)
        straight = self.clearance.straight_xy
        while True:
            px, py, tx, ty = self._point(s + ahead)
            shift = self.wander * min(1.0, (to_go - ahead) / 2.0)  # faded: converge on the goal itself
            sx, sy = px + shift * -ty, py + shift * tx
            if straight(x, y, sx, sy):
                return (sx, sy), to_go
            if ahead <= 0.3 or straight(x, y, px, py):
                return (px, py), to_go
            ahead *= 0.5

    def _hesitates(self, t: float, x: float, y: float, yaw: float) -> bool:
        """Start a short pause at random: a base rate plus a rate that grows when another goal
        lies ahead at a bearing similar to the intended one's. Never within 4 s of the last."""
        p = self.profile
        if t - self.last_pause < 4.0 or t < self.start_time + 1.0:
            return False
        draw = self.rng.random() * 60.0 / self.dt  # a pause starts when draw < rate (per minute)
        if draw >= p.hesitation_rate + p.ambiguity_rate:
            return False
        if draw >= p.hesitation_rate:
            intended = math.atan2(self.goal_xy[self.goal, 1] - y, self.goal_xy[self.goal, 0] - x)
            alike = 0.0
            for k, (gx, gy) in enumerate(self.goal_xy):
                bearing = math.atan2(gy - y, gx - x)
                if k != self.goal and abs(wrap(bearing - yaw)) < 0.5 * math.pi:
                    alike = max(alike, math.exp(-0.5 * (wrap(bearing - intended) / 0.25) ** 2))
            if draw >= p.hesitation_rate + p.ambiguity_rate * alike:
                return False
        self.last_pause = t
        self.pause_until = t + float(self.rng.uniform(*p.pause))
        return True
