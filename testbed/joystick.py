"""The joystick between an operator and the robot, and the arrow-key mapping of `testbed drive`.

A stick axis is a number in [-1, 1]. The chain from the hand to `/cmd_vel` is the one of a ROS
1 joystick teleop (joy node + teleop_twist_joy) as in the original experiments:

1. the hand moves the stick at a limited rate (`max_rate` axis units per second),
2. the axis is read with a finite resolution (`levels` steps each way: an 8-bit axis),
3. the joy node's dead zone zeroes |axis| < `dead_zone` and rescales the rest to keep the
   full range: sign(a) (|a| - dz) / (1 - dz),
4. teleop scales the axes: linear 0.5 m/s, angular 0.9 rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Collection

# pybullet's key codes for the arrow keys (p.B3G_*_ARROW), kept here so that importing this
# module does not import pybullet; tests check them against pybullet.
KEY_LEFT = 65295
KEY_RIGHT = 65296
KEY_UP = 65297
KEY_DOWN = 65298


@dataclass(frozen=True)
class StickConfig:
    """The joystick and teleop settings of the original experiments."""

    dead_zone: float = 0.15
    linear_scale: float = 0.5
    angular_scale: float = 0.9
    levels: int = 127
    max_rate: float = 8.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.dead_zone < 1.0:
            raise ValueError(f"dead_zone must be in [0, 1), got {self.dead_zone}")
        if self.levels < 1 or not self.max_rate > 0.0:  # NaN too
            raise ValueError("levels and max_rate must be positive")


def dead_zone(axis: float, zone: float) -> float:
    """The joy node's dead zone: 0 inside, the rest rescaled onto (0, 1]."""
    magnitude = abs(axis)
    if magnitude < zone:
        return 0.0
    return math.copysign((magnitude - zone) / (1.0 - zone), axis)


def quantise(axis: float, levels: int) -> float:
    """Read the axis like a joystick ADC: clipped to [-1, 1] and rounded to 1/`levels` steps."""
    return round(min(1.0, max(-1.0, axis)) * levels) / levels


def axes_to_twist(linear: float, angular: float, config: StickConfig = StickConfig()) -> tuple[float, float]:
    """Stick axes -> (v m/s, omega rad/s): quantised, dead-zoned and scaled."""
    lin = dead_zone(quantise(linear, config.levels), config.dead_zone)
    ang = dead_zone(quantise(angular, config.levels), config.dead_zone)
    return lin * config.linear_scale, ang * config.angular_scale


class Joystick:
    """A stick held by a hand: `move` slews the axes towards the requested position at the
    stick's rate limit and returns the twist teleop sends for the new position."""

    def __init__(self, config: StickConfig = StickConfig()):
        self.config = config
        self.linear = 0.0
        self.angular = 0.0

    def move(self, linear: float, angular: float, dt: float) -> tuple[float, float]:
        """Slew the axes `dt` seconds towards (linear, angular), each in [-1, 1]; the twist (v, w)."""
        step = self.config.max_rate * dt
        self.linear = _slew(self.linear, min(1.0, max(-1.0, linear)), step)
        self.angular = _slew(self.angular, min(1.0, max(-1.0, angular)), step)
        return axes_to_twist(self.linear, self.angular, self.config)


def _slew(current: float, target: float, step: float) -> float:
    return current + min(step, max(-step, target - current))


def key_axes(pressed: Collection[int]) -> tuple[float, float]:
    """Arrow keys held down -> stick axes: up/down drive forward/back, left/right turn left
    (positive yaw rate) / right; opposite keys cancel."""
    linear = float((KEY_UP in pressed) - (KEY_DOWN in pressed))
    angular = float((KEY_LEFT in pressed) - (KEY_RIGHT in pressed))
    return linear, angular
