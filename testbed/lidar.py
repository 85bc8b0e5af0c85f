"""A SICK LMS1xx-like 2-D lidar: 720 beams over 270 degrees, one rayTestBatch per scan.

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
from typing import Sequence

import numpy as np
import pybullet as p

from testbed.robot import BASE_LINK_HEIGHT, OBSTACLE_GROUP

BEAMS = 720
ANGLE_MIN = -0.75 * math.pi
ANGLE_INCREMENT = 1.5 * math.pi / BEAMS
ANGLE_MAX = ANGLE_MIN + (BEAMS - 1) * ANGLE_INCREMENT
RANGE_MIN = 0.1
RANGE_MAX = 30.0
LASER_FRAME = "base_laser"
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
    """The lidar of a robot in one physics client: LaserScan geometry and `scan()`."""

    frame = LASER_FRAME
    offset = LASER_OFFSET
    beams = BEAMS
    angle_min = ANGLE_MIN
    angle_max = ANGLE_MAX
    angle_increment = ANGLE_INCREMENT
    range_min = RANGE_MIN
    range_max = RANGE_MAX

    def __init__(self, client: int, config: LidarConfig):
        if BEAMS > MAX_RAYS_PER_BATCH:
            raise ValueError(f"{BEAMS} beams exceed one rayTestBatch ({MAX_RAYS_PER_BATCH} rays)")
        self.client, self.config = client, config
        angles = ANGLE_MIN + ANGLE_INCREMENT * np.arange(BEAMS)
        # The beams in base_laser (unit directions), and the sensor origin in the frame of the
        # robot's base (base_footprint): base_link's height plus the fixed mount offset.
        self.directions = np.stack([np.cos(angles), np.sin(angles), np.zeros(BEAMS)], axis=1)
        self.origin = (LASER_OFFSET[0], LASER_OFFSET[1], LASER_OFFSET[2] + BASE_LINK_HEIGHT)
        self._reach_x = RANGE_MAX * self.directions[:, :1]
        self._reach_y = RANGE_MAX * self.directions[:, 1:2]

    def geometry(self, scan_time: float | None = None) -> dict:
        """The LaserScan fields that describe this lidar (scan_time defaults to 1 / rate)."""
        return {
            "frame_id": LASER_FRAME, "offset": list(LASER_OFFSET), "beams": BEAMS,
            "angle_min": ANGLE_MIN, "angle_max": ANGLE_MAX, "angle_increment": ANGLE_INCREMENT,
            "range_min": RANGE_MIN, "range_max": RANGE_MAX, "time_increment": 0.0,
            "scan_time": 1.0 / self.config.rate if scan_time is None else scan_time,
            "rate": self.config.rate, "noise": self.config.noise,
        }

    def scan(self, position: Sequence[float], orientation: Sequence[float], rng: np.random.Generator) -> np.ndarray:
        """One scan from the robot base at `position` and quaternion `orientation` (x, y, z, w):
        the 720 ranges (m), float64, with noise drawn from `rng`.

        The rays are the fixed base_laser beams carried into the world by the base pose (the
        same transform rayTestBatch's parentObjectUniqueId would apply, which costs Bullet 2.5x
        more time per batch)."""
        x, y, z, w = orientation  # the base's axes in the world, in double precision
        ex = np.array((1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)))
        ey = np.array((2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)))
        ez = np.array((2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)))
        ox, oy, oz = self.origin
        start = np.array(position) + ox * ex + oy * ey + oz * ez
        ends = start + self._reach_x * ex + self._reach_y * ey  # elementwise: no BLAS threads
        hits = p.rayTestBatch(np.tile(start, (BEAMS, 1)), ends, collisionFilterMask=OBSTACLE_GROUP,
                              physicsClientId=self.client)
        ranges = np.array([h[2] if h[0] >= 0 else np.inf for h in hits]) * RANGE_MAX
        close = ranges < RANGE_MIN
        if self.config.noise > 0:
            noisy = np.clip(ranges + rng.normal(0.0, self.config.noise, BEAMS), RANGE_MIN, RANGE_MAX)
            ranges = np.where(np.isfinite(ranges), noisy, np.inf)
        ranges[close] = -np.inf
        return ranges
