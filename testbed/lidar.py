"""A SICK LMS1xx-like 2-D lidar: 720 beams over 270 degrees, one rayTestBatch per scan, the
rays given in the frame of the robot base that carries the sensor.

Beam i points at `angle_min + i * angle_increment` in the `base_laser` frame (x forward, y
left), with angle_min = -3 pi / 4 and angle_increment = 270 deg / 720 = 0.375 deg, so the last
beam is at angle_max = angle_min + 719 * angle_increment (sensor_msgs/LaserScan convention:
angle_max is the angle of the last beam). Ranges follow REP 117: +inf where nothing is hit
within range_max, -inf for a return closer than range_min. Noise is Gaussian, added to the
finite ranges and clipped to [range_min, range_max].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import itemgetter
from typing import Sequence

import numpy as np
from testbed.bullet import p

from testbed.robot import BASE_LINK_HEIGHT, OBSTACLE_GROUP
from testbed.frames import LASER_FRAME

BEAMS = 720
ANGLE_MIN = -0.75 * math.pi
ANGLE_INCREMENT = 1.5 * math.pi / BEAMS
ANGLE_MAX = ANGLE_MIN + (BEAMS - 1) * ANGLE_INCREMENT
RANGE_MIN = 0.1
RANGE_MAX = 30.0
LASER_OFFSET = (0.2206, 0.0, 0.5 - BASE_LINK_HEIGHT)
"""base_link -> base_laser translation (m), no rotation: on the top plate's front, 0.5 m above
the ground (the chassis top is at 0.405 m, so no beam touches the robot)."""
MAX_RAYS_PER_BATCH = 16383
"""Bullet's limit on rays in one rayTestBatch call."""


@dataclass(frozen=True)
class LidarConfig:
    """Scan rate (Hz) and Gaussian range noise (standard deviation, m; 0 for exact ranges)."""

    rate: float = 10.0
    noise: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"LidarConfig.rate: expected a positive number, got {self.rate!r}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ValueError(f"LidarConfig.noise: expected a non-negative number, got {self.noise!r}")


class Lidar:
    """The lidar of a robot in one physics client: LaserScan geometry, `cast()` and its noise."""

    offset = LASER_OFFSET
    angle_min = ANGLE_MIN
    angle_increment = ANGLE_INCREMENT
    range_min = RANGE_MIN
    range_max = RANGE_MAX

    def __init__(self, client: int, config: LidarConfig, *, body: int, base_frame: Sequence[float],
                 walls: tuple[float, float, float, float, float] | None = None):
        """`body`: the robot; the lidar sits on its base (link -1: base_laser is a fixed link,
        merged into the base with the other fixed links). `base_frame`: the origin, in
        base_footprint, of the frame Bullet gives that base (the merged base's centre of mass,
        axes parallel to base_footprint's), which is the frame rayTestBatch carries the rays
        with for parentLinkIndex -1. `walls`: (x0, y0, x1, y1, height) of the arena walls'
        inner faces, which the lidar intersects itself (see cast()), or None."""
        if BEAMS > MAX_RAYS_PER_BATCH:
            raise ValueError(f"{BEAMS} beams exceed one rayTestBatch ({MAX_RAYS_PER_BATCH} rays)")
        self.client, self.config, self.body = client, config, body
        angles = ANGLE_MIN + ANGLE_INCREMENT * np.arange(BEAMS)
        # The beams in base_laser (unit directions), and the sensor origin in base_footprint:
        # base_link's height plus the fixed mount offset.
        self.directions = np.stack([np.cos(angles), np.sin(angles), np.zeros(BEAMS)], axis=1)
        self.origin = (LASER_OFFSET[0], LASER_OFFSET[1], LASER_OFFSET[2] + BASE_LINK_HEIGHT)
        # The rays in Bullet's base frame, computed once: each scan passes the same arrays.
        start = np.subtract(self.origin, base_frame)
        self.ray_from = np.tile(start, (BEAMS, 1))
        self.ray_to = start + RANGE_MAX * self.directions
        self.ray_from.flags.writeable = self.ray_to.flags.writeable = False
        self.walls = walls
        self._cos, self._sin = self.directions[:, 0].copy(), self.directions[:, 1].copy()

    def geometry(self, scan_time: float | None = None) -> dict:
        """The LaserScan fields that describe this lidar (scan_time defaults to 1 / rate)."""
        return {
            "frame_id": LASER_FRAME, "offset": list(LASER_OFFSET), "beams": BEAMS,
            "angle_min": ANGLE_MIN, "angle_max": ANGLE_MAX, "angle_increment": ANGLE_INCREMENT,
            "range_min": RANGE_MIN, "range_max": RANGE_MAX, "time_increment": 0.0,
            "scan_time": 1.0 / self.config.rate if scan_time is None else scan_time,
            "rate": self.config.rate, "noise": self.config.noise,
        }

    def cast(self) -> np.ndarray:
        """The exact ranges (m, float64; REP 117 infinities) from the body's current pose.

        One rayTestBatch with the rays in Bullet's base frame (parentObjectUniqueId,
        parentLinkIndex -1): Bullet carries them into the world with the base's full 3-D pose
        (a pitching chassis tilts the beams). A miss reports hit fraction 1.0, and a hit never
        does (Bullet keeps only hits closer than the closest so far, which starts at 1.0), so
        the fractions alone tell hits from misses.

        With arena walls, each beam's inner wall face is intersected here, in closed form, and
        the beam is cast only up to it: the walls are not in the rays' collision group, and a
        beam that hits no obstacle reads the wall's distance. Casting long rays into the wall
        meshes cost Bullet about a third of every scan."""
        if self.walls is None:
            ray_to, reach, wall = self.ray_to, RANGE_MAX, None
        else:
            wall = self._wall_distances(self.walls)
            reach = np.minimum(wall, RANGE_MAX)
            ray_to = self.ray_from + reach[:, None] * self.directions
        hits = p.rayTestBatch(self.ray_from, ray_to, parentObjectUniqueId=self.body, parentLinkIndex=-1,
                              collisionFilterMask=OBSTACLE_GROUP, numThreads=1, physicsClientId=self.client)
        fraction = np.fromiter(map(_FRACTION, hits), dtype=np.float64, count=BEAMS)
        ranges = fraction * reach
        missed = fraction >= 1.0
        ranges[missed] = np.inf if wall is None else np.where(wall[missed] <= RANGE_MAX, wall[missed], np.inf)
        ranges[ranges < RANGE_MIN] = -np.inf
        return ranges

    def _wall_distances(self, walls: tuple[float, float, float, float, float]) -> np.ndarray:
        """Distance along each beam to the arena's inner wall faces `walls` (inf where the beam
        passes over or under the wall there), from the base's current pose."""
        x0, y0, x1, y1, height = walls
        position, orientation = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        r = p.getMatrixFromQuaternion(orientation)  # row-major 3x3
        sx, sy, sz = self.ray_from[0]
        ox = position[0] + r[0] * sx + r[1] * sy + r[2] * sz
        oy = position[1] + r[3] * sx + r[4] * sy + r[5] * sz
        oz = position[2] + r[6] * sx + r[7] * sy + r[8] * sz
        cos, sin = self._cos, self._sin  # the beams lie in the sensor's x-y plane
        with np.errstate(divide="ignore", invalid="ignore"):
            dx, dy = r[0] * cos + r[1] * sin, r[3] * cos + r[4] * sin
            # From inside the arena one face of each pair lies ahead (positive) and one behind.
            t = np.minimum(np.maximum((x0 - ox) / dx, (x1 - ox) / dx), np.maximum((y0 - oy) / dy, (y1 - oy) / dy))
            z = oz + t * (r[6] * cos + r[7] * sin)
        return np.where((z >= 0.0) & (z <= height), t, np.inf)

    def draw_noise(self, rng: np.random.Generator) -> np.ndarray | None:
        """One scan's Gaussian range noise (None when the noise is 0)."""
        return rng.normal(0.0, self.config.noise, BEAMS) if self.config.noise > 0 else None

    def noisy(self, ranges: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """`ranges` (from cast()) with `noise` (from draw_noise()) added to the finite ones and
        clipped to [range_min, range_max] (a new array; the same array when noise is None)."""
        if noise is None:
            return ranges
        noisy = np.clip(ranges + noise, RANGE_MIN, RANGE_MAX)
        return np.where(np.isfinite(ranges), noisy, ranges)


_FRACTION = itemgetter(2)
"""The hit fraction of one rayTestBatch result (object id, link, fraction, position, normal)."""
