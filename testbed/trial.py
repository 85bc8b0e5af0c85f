"""One driven trial in memory: everything needed to re-drive it and to score it.

The per-tick pose and velocity are the ones the `/odom` messages carry: a trial records the
odometry quaternion and body-frame twist (`orientation`, `twist`) and derives `pose` and the
world-frame `velocity` from them with `states_from_odometry`, so a trial read back from its bag
is bit-identical to the trial that was simulated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

UNKNOWN_GOAL = -1
# How far an orientation's norm may be from 1 (RViz's tolerance): (0, 0, 0, 0), an orientation
# never set, has no yaw, and a far larger one is garbage.
QUATERNION_NORM_TOLERANCE = 0.01


def unit_quaternions(quat: np.ndarray) -> np.ndarray:
    """For each row (x, y, z, w) of `quat`: whether it is finite and of norm 1 within
    QUATERNION_NORM_TOLERANCE."""
    q = np.asarray(quat, dtype=float).reshape(-1, 4)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.abs(np.sqrt((q * q).sum(axis=1)) - 1.0) <= QUATERNION_NORM_TOLERANCE


@dataclass(eq=False)
class Trial:
    """A trial: metadata, per-tick states (N), commands as sent (M) and optional scans (K).

    `true_goal[i]` is the index (in goal order) of the operator's intended goal at tick i, or
    `UNKNOWN_GOAL` (-1) when the source has no ground truth. `events` holds explicit operator
    indications as (t, x, y) tuples. `meta` keeps whatever else the source recorded (task,
    operator profile parameters, rates). A trial read from a bag recorded elsewhere has no
    `seed` (None) and no `operator` ("").
    """

    world: str
    world_digest: str
    goals: dict[str, tuple[float, float]]
    operator: str
    seed: int | None
    control_dt: float
    t: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    true_goal: np.ndarray
    cmd_t: np.ndarray
    cmd: np.ndarray
    version: str = ""
    trial_index: int = 0
    start_pose: tuple[float, float, float] | None = None
    goal_sequence: tuple[str, ...] = ()
    scan_t: np.ndarray | None = None
    scans: np.ndarray | None = None
    events: tuple[tuple[float, float, float], ...] = ()
    orientation: np.ndarray | None = None
    twist: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Time from the first tick to the last (s)."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """The `/odom` quaternion (N, 4: x, y, z, w) and body twist (N, 3: vx, vy, omega)."""
        if self.orientation is not None and self.twist is not None:
            return self.orientation, self.twist
        return odometry_from_states(self.pose, self.velocity)


def odometry_from_states(pose: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planar poses (N, 3) and world velocities (N, 3) -> quaternions (N, 4) and body twists (N, 3)."""
    pose = np.asarray(pose, dtype=float).reshape(-1, 3)
    velocity = np.asarray(velocity, dtype=float).reshape(-1, 3)
    half = 0.5 * pose[:, 2]
    quat = np.zeros((len(pose), 4))
    quat[:, 2] = np.sin(half)
    quat[:, 3] = np.cos(half)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    twist = np.column_stack([
        c * velocity[:, 0] + s * velocity[:, 1],
        -s * velocity[:, 0] + c * velocity[:, 1],
        velocity[:, 2],
    ])
    return quat, twist


def states_from_odometry(xy: np.ndarray, quat: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2), quaternions (N, 4) and body twists (N, 3) -> poses (N, 3: x, y, yaw)
    and world velocities (N, 3: vx, vy, omega). Works for any 3D orientation (yaw about z)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    q = np.asarray(quat, dtype=float).reshape(-1, 4)
    twist = np.asarray(twist, dtype=float).reshape(-1, 3)
    qx, qy, qz, qw = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    c, s = np.cos(yaw), np.sin(yaw)
    velocity = np.column_stack([
        c * twist[:, 0] - s * twist[:, 1],
        s * twist[:, 0] + c * twist[:, 1],
        twist[:, 2],
    ])
    return np.column_stack([xy, yaw]), velocity
