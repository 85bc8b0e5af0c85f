"""The Clearpath Husky in PyBullet and its skid-steer drive controller (see docs/simulation.md).

The robot is pybullet_data's `husky/husky.urdf` with each wheel's collision cylinder made a
sphere of the same radius, so a wheel touches the ground at one point (a cylinder's line
contact made the turning rate depend on the physics step by up to 10 %), and without its
visual meshes (p.DIRECT never renders them). It is
loaded with its fixed links merged into the base (a third less physics time per step), so the
wheel joints 2-5 of the file are joints 0-3 of the body; they are looked up by name. The
wheels collide with the ground only; the chassis box collides with the ground and obstacles.

Traction along the wheel comes from Bullet's friction (mu 1.0, lateral friction switched off
with anisotropic friction); the sideways grip of each tyre is a regularised Coulomb force
`-mu_lat N tanh(C v_lat / (mu_lat N))` applied every physics step (Bullet's plain Coulomb
friction left the skid-steer turning ill-conditioned: the yaw rate depended on the step).
"""

from __future__ import annotations

import hashlib
import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from testbed.errors import InputError
from testbed.files import write_atomic
from testbed.bullet import p, pybullet_data, quiet_fd

WHEEL_RADIUS = 0.17775
"""Wheel radius (m), from husky.urdf."""
WHEEL_X = 0.256
"""Wheel axle offset forward/backward of base_link (m), from husky.urdf."""
WHEEL_Y = 0.2854
"""Half the geometric track: wheel centre offset left/right of base_link (m)."""
WHEEL_JOINTS = ("front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel")
"""Wheel joint names: joints 2-5 of husky.urdf, 0-3 of the body loaded with its fixed links merged."""
BASE_LINK_HEIGHT = 0.14493
"""base_link above base_footprint (the ground point of the pose), from husky.urdf."""
CHASSIS_TOP = 0.40466
"""Top of the chassis collision box above the ground (m)."""

V_MAX = 1.0
OMEGA_MAX = 2.0
ACCEL_MAX = 3.0
ALPHA_MAX = 6.0
COMMAND_TIMEOUT = 0.25
"""Stock Husky controller limits: m/s, rad/s, m/s^2, rad/s^2, and the command timeout (s)."""

EFFECTIVE_TRACK = 0.5734
"""Calibrated effective track width W (m) used to turn (v, omega) into wheel speeds; the
geometric track is 0.5708 m. Measured by tools/calibrate_drive.py (docs/simulation.md)."""

MOTOR_FORCE = 100.0
"""Maximum wheel motor torque (N m) of the velocity controller."""
WHEEL_FRICTION = 1.0
"""Friction coefficient along the wheel (traction)."""
LATERAL_FRICTION = 0.5
"""Saturated sideways friction coefficient of a tyre."""
LATERAL_STIFFNESS = 400.0
"""Sideways force per unit sideways slip speed of a tyre near zero slip (N per m/s)."""

RAY_GROUP, GROUND_GROUP, CHASSIS_GROUP, WHEEL_GROUP, OBSTACLE_GROUP, WALL_GROUP = 1, 2, 4, 8, 16, 32
"""Collision filter groups. Bullet's ray callbacks belong to group 1 (RAY_GROUP): only the
obstacles accept it, so lidar rays see obstacles but never the ground, the robot or the arena
walls (the lidar intersects those planes itself, see testbed.lidar). The wheels touch the
ground only; the chassis touches the ground, the obstacles and the walls."""


@dataclass(frozen=True)
class DriveLimits:
    """Velocity and acceleration limits of the skid-steer controller, and its command timeout."""

    v_max: float = V_MAX
    omega_max: float = OMEGA_MAX
    accel_max: float = ACCEL_MAX
    alpha_max: float = ALPHA_MAX
    timeout: float = COMMAND_TIMEOUT


class SkidSteerController:
    """Twist (v, omega) to wheel speeds like the stock Husky controller.

    Commands are clipped to the velocity limits and stamped with the simulation time; the
    twist actually sent moves towards the target by at most the acceleration limits each
    control tick, and the target falls to zero once the last command is older than the
    timeout.
    """

    def __init__(self, limits: DriveLimits = DriveLimits(), *, track: float = EFFECTIVE_TRACK,
                 radius: float = WHEEL_RADIUS):
        self.limits = limits
        self.track = track
        self.radius = radius
        self.reset()

    def reset(self) -> None:
        """Stand still, with no command received yet."""
        self.target = (0.0, 0.0)
        self.stamp = -math.inf
        self.twist = (0.0, 0.0)

    def command(self, v: float, omega: float, t: float) -> None:
        """Set the target twist at simulation time `t` (clipped to the limits)."""
        lim = self.limits
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"command: expected finite v and omega, got {v!r}, {omega!r}")
        self.target = (min(max(float(v), -lim.v_max), lim.v_max),
                       min(max(float(omega), -lim.omega_max), lim.omega_max))
        self.stamp = t

    def update(self, t: float, dt: float) -> tuple[float, float]:
        """Advance the rate-limited twist by one tick of `dt` at time `t`; returns it."""
        lim = self.limits
        v_t, w_t = self.target if t - self.stamp < lim.timeout - 1e-9 else (0.0, 0.0)
        v, w = self.twist
        dv, dw = lim.accel_max * dt, lim.alpha_max * dt
        v += min(max(v_t - v, -dv), dv)
        w += min(max(w_t - w, -dw), dw)
        self.twist = (v, w)
        return self.twist

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """Left and right wheel angular speeds (rad/s) for the twist."""
        half = 0.5 * omega * self.track
        return (v - half) / self.radius, (v + half) / self.radius


def husky_urdf() -> Path:
    """pybullet_data's husky.urdf with spherical wheel collision shapes and without visual
    meshes, written (atomically) to the user cache folder, or to the temporary folder when the
    cache cannot be written; a cached copy that is not exactly that text is written again."""
    from testbed.files import cache_folder

    root = Path(pybullet_data.getDataPath()) / "husky"
    text = (root / "husky.urdf").read_text(encoding="utf-8")
    cylinder = f'<cylinder length="0.1143" radius="{WHEEL_RADIUS}"/>'
    if text.count(cylinder) != 4:
        raise RuntimeError(f"{root / 'husky.urdf'}: expected 4 wheel cylinders of radius {WHEEL_RADIUS}")
    text = text.replace(cylinder, f'<sphere radius="{WHEEL_RADIUS}"/>')
    # Visual meshes are never rendered in p.DIRECT; parsing them took half of a Simulation's set-up.
    text = re.sub(r"\s*<visual>.*?</visual>", "", text, flags=re.DOTALL)
    name = f"husky-sphere-wheels-{hashlib.sha256(text.encode()).hexdigest()[:12]}.urdf"
    for folder in (cache_folder(), Path(tempfile.gettempdir())):
        path = folder / name
        try:
            if path.is_file() and path.read_text(encoding="utf-8") == text:  # (a pipe there would block)
                return path
        except (OSError, UnicodeDecodeError):
            pass  # missing, unreadable or damaged: (re)written below
        try:
            write_atomic(path, text)
            return path
        except (OSError, InputError):  # not writable, or a device, pipe or socket in the way
            continue
    raise InputError(f"cannot write {name}, the simulated Husky's URDF, to the user cache ({cache_folder()}) or the "
                     f"temporary folder ({tempfile.gettempdir()}): make one of them writable, or move what is in the way "
                     "of the file there")


def _rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Rotate v by the unit quaternion q = (x, y, z, w), in double precision."""
    qx, qy, qz, qw = q
    tx, ty, tz = 2 * (qy * v[2] - qz * v[1]), 2 * (qz * v[0] - qx * v[2]), 2 * (qx * v[1] - qy * v[0])
    return (v[0] + qw * tx + qy * tz - qz * ty, v[1] + qw * ty + qz * tx - qx * tz, v[2] + qw * tz + qx * ty - qy * tx)


class Husky:
    """One Husky in a physics client: placing it, wheel speed control and the tyre forces."""

    def __init__(self, client: int):
        self.client = client
        with quiet_fd(1):
            self.body = p.loadURDF(str(husky_urdf()), [0.0, 0.0, 0.0], flags=p.URDF_MERGE_FIXED_LINKS,
                                   physicsClientId=client)
        names = {p.getJointInfo(self.body, j, physicsClientId=client)[1].decode(): j
                 for j in range(p.getNumJoints(self.body, physicsClientId=client))}
        self.wheels = [names[n] for n in WHEEL_JOINTS]
        self.mass = sum(p.getDynamicsInfo(self.body, j, physicsClientId=client)[0]
                        for j in range(-1, len(names)))
        # Bullet reports and resets the base's centre-of-mass frame; the pose is base_footprint's.
        # The merged inertial frame is translated from base_footprint, not rotated.
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=client)
        if max(abs(a - b) for a, b in zip(info[4], (0.0, 0.0, 0.0, 1.0))) > 1e-12:
            raise RuntimeError(f"husky.urdf: unexpected rotated base inertial frame {info[4]}")
        self.com: tuple[float, float, float] = tuple(info[3])
        """Origin of Bullet's base frame (the merged base's centre of mass) in base_footprint."""
        self._lateral_max = LATERAL_FRICTION * self.mass * 9.81 / 4.0
        p.setCollisionFilterGroupMask(self.body, -1, CHASSIS_GROUP, GROUND_GROUP | OBSTACLE_GROUP | WALL_GROUP,
                                      physicsClientId=client)
        for w in self.wheels:
            p.setCollisionFilterGroupMask(self.body, w, WHEEL_GROUP, GROUND_GROUP, physicsClientId=client)
            p.changeDynamics(self.body, w, lateralFriction=WHEEL_FRICTION, anisotropicFriction=[1.0, 0.0, 1.0],
                             physicsClientId=client)

    def place(self, x: float, y: float, yaw: float) -> None:
        """Put the robot at rest at (x, y, yaw) with its wheels on the ground."""
        c = self.client
        cx, cy, cz = self.com
        cos, sin = math.cos(yaw), math.sin(yaw)
        p.resetBasePositionAndOrientation(self.body, [x + cos * cx - sin * cy, y + sin * cx + cos * cy, cz],
                                          [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)], physicsClientId=c)
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
        for w in self.wheels:
            p.resetJointState(self.body, w, 0.0, 0.0, physicsClientId=c)
        self.drive_wheels(0.0, 0.0)
        self.refresh()

    def refresh(self) -> None:
        """Read the state of base_footprint after a physics step: position, orientation (x, y,
        z, w), linear and angular velocity in the world frame, and yaw."""
        c = self.client
        com, self.orientation = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        rx, ry, rz = _rotate(self.orientation, self.com)  # footprint -> centre of mass, world axes
        self.position = (com[0] - rx, com[1] - ry, com[2] - rz)
        (vx, vy, vz), (wx, wy, wz) = p.getBaseVelocity(self.body, physicsClientId=c)
        self.linear = (vx - (wy * rz - wz * ry), vy - (wz * rx - wx * rz), vz - (wx * ry - wy * rx))
        self.angular = (wx, wy, wz)
        qx, qy, qz, qw = self.orientation
        self.yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))

    def drive_wheels(self, left: float, right: float) -> None:
        """Velocity targets (rad/s) for the left and right wheel pairs."""
        p.setJointMotorControlArray(self.body, self.wheels, p.VELOCITY_CONTROL,
                                    targetVelocities=[left, right, left, right], forces=[MOTOR_FORCE] * 4,
                                    physicsClientId=self.client)

    def apply_tyre_forces(self) -> None:
        """Sideways tyre forces for the next physics step (Bullet clears them after each step).

        Each tyre's force acts at its ground point along the body's y axis and opposes its
        sideways slip speed (the same for a front pair, and for a rear pair); the four are
        applied as their resultant at base_footprint plus the yaw torque they make about it."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        vx, vy = self.linear[0], self.linear[1]
        v_side = cy * vy - sy * vx
        turn = self.angular[2] * WHEEL_X
        cap, k = self._lateral_max, LATERAL_STIFFNESS / self._lateral_max
        front = -2.0 * cap * math.tanh(k * (v_side + turn))
        rear = -2.0 * cap * math.tanh(k * (v_side - turn))
        total = front + rear
        c = self.client
        p.applyExternalForce(self.body, -1, (-sy * total, cy * total, 0.0), self.position, p.WORLD_FRAME,
                             physicsClientId=c)
        p.applyExternalTorque(self.body, -1, (0.0, 0.0, WHEEL_X * (front - rear)), p.WORLD_FRAME,
                              physicsClientId=c)
