"""The simulation: a world, one Husky with its drive controller and lidar, stepped at a fixed tick.

Each `Simulation` owns its own PyBullet DIRECT client, so several can live in one process.
Time is `tick * CONTROL_DT`, never the wall clock. The physics step defaults to
`PHYSICS_DT` = 1/50 s (one step per tick); tools/bench_sim.py compares it with 1/240 s. See
docs/simulation.md for the model, its calibration and the evidence for the step.
"""

from __future__ import annotations

import math
import numbers
import os
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
from testbed.bullet import p, pybullet_data, quiet_fd

from testbed.errors import InputError
from testbed.lidar import Lidar, LidarConfig
from testbed.maps import ROBOT_RADIUS
from testbed.robot import (CHASSIS_GROUP, GROUND_GROUP, OBSTACLE_GROUP, RAY_GROUP, WALL_GROUP, WHEEL_GROUP, Husky,
                           SkidSteerController)
from testbed.world import MAX_OBSTACLE_SIZE, Box, Cylinder, UrdfObstacle, World, as_world, urdf_file

if TYPE_CHECKING:
    from testbed.maps import WorldMaps

__all__ = ["CONTROL_DT", "PHYSICS_DT", "LidarConfig", "Simulation", "sample_start"]

CONTROL_DT = 1.0 / 50.0
"""The control tick (s): commands, odometry and the simulation clock advance by this."""
PHYSICS_DT = 1.0 / 50.0
"""Default physics step (s); any 0 < physics_dt <= CONTROL_DT works (e.g. 1/240)."""
SOLVER_ITERATIONS = 50
SOLVER_RESIDUAL = 1e-4
"""The contact solver stops after SOLVER_ITERATIONS or once its residual is below this."""
SETTLE_TIME = 0.3
"""Physics time (s) the robot settles on its wheels in reset(), before tick 0."""
CYLINDER_SIDES = 64
WALL_THICKNESS = 0.2
WALL_HEIGHT = 1.0
START_CLEARANCE = ROBOT_RADIUS
"""Clearance (m) a sampled start keeps from obstacles and walls without maps: the maps' inflation."""
START_DRAWS = 1000
IDLE_CLIENTS = 2
"""Emptied physics clients a process keeps for its next Simulations (see Simulation.close)."""
LIDAR_STREAM = 0x1DA5
"""Spawn key of the lidar-noise stream under the simulation seed (restarted by reset())."""


def scan_every(lidar: LidarConfig) -> int:
    """How many control ticks apart the lidar scans; ValueError unless its rate divides the tick rate."""
    every = 1.0 / (lidar.rate * CONTROL_DT)
    if abs(every - round(every)) > 1e-9 or round(every) < 1:
        raise ValueError(f"LidarConfig.rate: {lidar.rate} Hz is not {1 / CONTROL_DT:g} Hz / n")
    return int(round(every))


def check_seed(seed: object) -> None:
    """InputError unless `seed` is an integer >= 0 (a float or a text one was taken as given)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(f"seed: expected an integer >= 0, got {seed!r}")


class Simulation:
    """One world with one Husky. `step()` advances one control tick of CONTROL_DT."""

    def __init__(self, world: World | str | os.PathLike, *, seed: int = 0, lidar: LidarConfig | None = LidarConfig(),
                 physics_dt: float = PHYSICS_DT):
        if not (math.isfinite(physics_dt) and 0 < physics_dt <= CONTROL_DT):
            raise ValueError(f"physics_dt: expected 0 < physics_dt <= {CONTROL_DT}, got {physics_dt!r}")
        check_seed(seed)
        self.world = world = as_world(world)
        self.seed = int(seed)
        self.physics_dt = float(physics_dt)
        self._steps_per_tick = CONTROL_DT / self.physics_dt
        self.client = _acquire_client()
        self._finalizer = weakref.finalize(self, _release_client, self.client)
        c = self.client
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt, numSolverIterations=SOLVER_ITERATIONS,
                                    solverResidualThreshold=SOLVER_RESIDUAL, enableConeFriction=0,
                                    deterministicOverlappingPairs=1, physicsClientId=c)
        build_world(c, world)
        self.robot = Husky(c)
        self.controller = SkidSteerController()
        self.lidar: Lidar | None = None
        self.scan_every = 0
        if lidar is not None:
            self.scan_every = scan_every(lidar)
            walls = (*world.arena_min, *world.arena_max, WALL_HEIGHT) if world.walls else None
            self.lidar = Lidar(c, lidar, body=self.robot.body, base_frame=self.robot.com, walls=walls)
        self._scan: np.ndarray | None = None
        self._exact: np.ndarray | None = None
        self._scan_tick = -1
        self.reset(world.start.pose)

    # ---------------------------------------------------------------- control

    def reset(self, pose: Sequence[float]) -> None:
        """Place the robot at rest at pose (x, y, yaw), let it settle, and restart the clock."""
        self._check_open()
        x, y, yaw = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ValueError(f"reset: expected a finite pose (x, y, yaw), got {tuple(pose)!r}")
        self.robot.place(x, y, yaw)
        self.controller.reset()
        self._wheels = (0.0, 0.0)
        for _ in range(int(round(SETTLE_TIME / self.physics_dt))):
            self._physics_step()
        self._tick = 0
        self._noise_rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(LIDAR_STREAM,)))
        self._read_state()
        self._take_scan()

    def command(self, v: float, omega: float) -> None:
        """Set the target twist (m/s, rad/s), stamped with the current simulation time."""
        self._check_open()
        self.controller.command(v, omega, self.time)

    def step(self) -> None:
        """Advance one control tick: rate-limit the twist, drive the wheels, step the physics."""
        self._check_open()
        v, w = self.controller.update(self.time, CONTROL_DT)
        wheels = self.controller.wheel_speeds(v, w)
        if wheels != self._wheels:
            self.robot.drive_wheels(*wheels)
            self._wheels = wheels
        k = self._tick
        for _ in range(round((k + 1) * self._steps_per_tick) - round(k * self._steps_per_tick)):
            self._physics_step()
        self._tick = k + 1
        self._read_state()
        if self.scan_every and self._tick % self.scan_every == 0:
            self._take_scan()

    def close(self) -> None:
        """Release the physics client (idempotent): emptied by p.resetSimulation, it is kept
        for the next Simulation in this process (up to IDLE_CLIENTS), else disconnected. A
        closed Simulation must not be used again: its methods, pose, velocity and scans then
        raise RuntimeError."""
        self._finalizer()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- state

    @property
    def tick(self) -> int:
        """Control ticks since the last reset."""
        self._check_open()
        return self._tick

    @property
    def time(self) -> float:
        """Simulation time (s): tick * CONTROL_DT."""
        self._check_open()
        return self._tick * CONTROL_DT

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of base_link projected on the ground, in the world (map) frame."""
        self._check_open()
        return self._pose

    @property
    def velocity(self) -> tuple[float, float, float]:
        """(vx, vy, omega): world-frame linear velocity of base_link and yaw rate."""
        self._check_open()
        return self._velocity

    @property
    def body_twist(self) -> tuple[float, float]:
        """(v, omega): forward speed along the robot's x axis and yaw rate."""
        self._check_open()
        vx, vy, w = self._velocity
        yaw = self._pose[2]
        return vx * math.cos(yaw) + vy * math.sin(yaw), w

    def scan_due(self) -> bool:
        """True when a new scan was taken at this tick (every `scan_every` ticks)."""
        self._check_open()
        return self._scan_tick == self._tick

    @property
    def scan_tick(self) -> int:
        """The tick of the latest scan."""
        self._check_open()
        return self._scan_tick

    def scan(self) -> np.ndarray:
        """The latest scan (720 ranges, +inf where nothing is hit), taken at `scan_tick`.

        The rays are cast at the lidar tick itself (rayTestBatch carries them with the robot's
        current pose), and the noise is drawn there too, from the simulation's own lidar-noise
        stream (seeded by the simulation seed, one draw per lidar tick), so reading scans or
        not never changes any other result; it is added on the first call for that scan. The
        array is read-only."""
        self._check_open()
        if self.lidar is None:
            raise RuntimeError("this Simulation has no lidar (lidar=None)")
        if self._scan is None:
            assert self._exact is not None  # cast at every lidar tick, from reset() on
            self._scan = self.lidar.noisy(self._exact, self._noise)
            self._scan.flags.writeable = False
        return self._scan

    # ---------------------------------------------------------------- internals

    def _check_open(self) -> None:
        """Refuse a closed Simulation: its client may already drive another one's robot."""
        if not self._finalizer.alive:
            raise RuntimeError("Simulation is closed")

    def _physics_step(self) -> None:
        self.robot.apply_tyre_forces()
        p.stepSimulation(physicsClientId=self.client)
        self.robot.refresh()

    def _read_state(self) -> None:
        r = self.robot
        self._pose = (r.position[0], r.position[1], r.yaw)
        self._velocity = (r.linear[0], r.linear[1], r.angular[2])

    def _take_scan(self) -> None:
        """Cast the rays of this lidar tick and draw its noise; scan() adds it when first asked."""
        if self.lidar is not None:
            self._exact, self._scan, self._scan_tick = self.lidar.cast(), None, self._tick
            self._noise = self.lidar.draw_noise(self._noise_rng)


_IDLE: list[tuple[int, int]] = []
"""Emptied physics clients ready for the next Simulation: (process id, client id)."""


def _acquire_client() -> int:
    """An idle emptied client of this process, else a new p.DIRECT one. p.connect costs about
    14 ms, p.resetSimulation about 1.5 ms; a reset client builds a bit-identical simulation
    (the same poses, velocities and ranges as a fresh one, checked on 48 trials)."""
    while _IDLE:
        pid, client = _IDLE.pop()
        if pid == os.getpid() and p.isConnected(client):
            return client
    return p.connect(p.DIRECT)


def _release_client(client: int) -> None:
    if not p.isConnected(client):
        return
    if len(_IDLE) < IDLE_CLIENTS:
        p.resetSimulation(physicsClientId=client)
        _IDLE.append((os.getpid(), client))
    else:
        _disconnect(client)


def _disconnect(client: int) -> None:
    """Disconnect a client. PyBullet then frees the files its URDF loads read, and on a file
    that did not load prints "Error: InMemoryFile::~InMemoryFileIO ..." from C to stdout:
    kept out of the command's output."""
    with quiet_fd(1):
        p.disconnect(client)


def _static(client: int, shape: int, position: Sequence[float], yaw: float = 0.0, wall: bool = False) -> int:
    body = p.createMultiBody(0.0, shape, basePosition=position,
                             baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw)), physicsClientId=client)
    if wall:
        p.setCollisionFilterGroupMask(body, -1, WALL_GROUP, CHASSIS_GROUP, physicsClientId=client)
    else:
        p.setCollisionFilterGroupMask(body, -1, OBSTACLE_GROUP, CHASSIS_GROUP | RAY_GROUP, physicsClientId=client)
    return body


_BOX_FACES = (0, 1, 3, 0, 3, 2, 4, 6, 7, 4, 7, 5, 0, 4, 5, 0, 5, 1,
              2, 3, 7, 2, 7, 6, 0, 2, 6, 0, 6, 4, 1, 5, 7, 1, 7, 3)
"""Triangles of a box whose vertex 4 ix + 2 iy + iz sits at the (ix, iy, iz) corner."""


def _box(client: int, cx: float, cy: float, sx: float, sy: float, height: float, yaw: float = 0.0,
         wall: bool = False) -> int:
    """A static box as a 12-triangle mesh: exact, and Bullet casts rays at a mesh about twice as
    fast as at a convex box shape (the lidar dominates the cost of a step)."""
    corners = [[ix * sx - sx / 2, iy * sy - sy / 2, iz * height - height / 2]
               for ix in (0, 1) for iy in (0, 1) for iz in (0, 1)]
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=corners, indices=list(_BOX_FACES), physicsClientId=client)
    return _static(client, shape, (cx, cy, height / 2), yaw, wall)


def _cylinder(client: int, cx: float, cy: float, radius: float, height: float) -> int:
    """A static upright cylinder as a CYLINDER_SIDES-sided prism mesh with its corners on the
    circle (the flats lie at most radius * (1 - cos(pi / CYLINDER_SIDES)) inside it: 0.5 mm at
    0.45 m). Bullet casts rays at a mesh about 5x faster than at its implicit cylinder."""
    n = CYLINDER_SIDES
    a = 2 * math.pi * np.arange(n) / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    vertices = [[x, y, z] for z in (-height / 2, height / 2) for x, y in ring.tolist()] + [[0, 0, -height / 2],
                                                                                            [0, 0, height / 2]]
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [i, j, n + j, i, n + j, n + i, 2 * n, j, i, 2 * n + 1, n + i, n + j]
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=vertices, indices=faces, physicsClientId=client)
    return _static(client, shape, (cx, cy, height / 2))


def build_world(client: int, world: World) -> None:
    """Ground plane, arena walls (when world.walls) and obstacles."""
    plane = p.createMultiBody(0.0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client),
                              useMaximalCoordinates=True, physicsClientId=client)
    # A fixed rigid body rather than a fixed multibody: the wheel and chassis contacts then cost
    # the solver less (a physics step 58 -> 49 us on the bench drive) and the robot's motion is
    # bit-identical. (The obstacles gain nothing measurable from it, and their contacts with the
    # chassis would change in the last digits, so they stay multibodies.)
    p.changeDynamics(plane, -1, lateralFriction=1.0, physicsClientId=client)
    p.setCollisionFilterGroupMask(plane, -1, GROUND_GROUP, CHASSIS_GROUP | WHEEL_GROUP, physicsClientId=client)
    (x0, y0), (x1, y1) = world.arena_min, world.arena_max
    if world.walls:
        t, h = WALL_THICKNESS, WALL_HEIGHT
        w, d = x1 - x0 + 2 * t, y1 - y0 + 2 * t
        _box(client, (x0 + x1) / 2, y0 - t / 2, w, t, h, wall=True)
        _box(client, (x0 + x1) / 2, y1 + t / 2, w, t, h, wall=True)
        _box(client, x0 - t / 2, (y0 + y1) / 2, t, d, h, wall=True)
        _box(client, x1 + t / 2, (y0 + y1) / 2, t, d, h, wall=True)
    for i, o in enumerate(world.obstacles):
        if isinstance(o, Box):
            _box(client, o.center[0], o.center[1], o.size[0], o.size[1], o.height, o.yaw)
        elif isinstance(o, Cylinder):
            _cylinder(client, o.center[0], o.center[1], o.radius, o.height)
        elif isinstance(o, UrdfObstacle):
            load_urdf_obstacle(client, o, f"{world.where}: obstacles[{i}].path")


def load_urdf_obstacle(client: int, o: UrdfObstacle, where: str) -> int:
    """Load a URDF obstacle, fixed at its pose, in the obstacle collision group."""
    if urdf_file(o.path) is None:  # PyBullet aborts the process on a folder
        why = ("a folder, not a file" if Path(o.path).is_dir() else
               "no such file beside the world file, as given or in pybullet_data")
        raise InputError(f"{where}: cannot load URDF {o.path!r}: {why}")
    orientation = p.getQuaternionFromEuler((0.0, 0.0, o.pose[2]))
    try:
        # PyBullet prints its URDF warnings (no inertial data, file not found) from C: they would
        # land in --json output and before our one-line error.
        with quiet_fd(1), quiet_fd(2):
            body = p.loadURDF(o.path, (o.pose[0], o.pose[1], 0.0), orientation, useFixedBase=True,
                              globalScaling=o.scale, physicsClientId=client)
    except p.error:
        raise InputError(f"{where}: cannot load URDF {o.path!r}: PyBullet cannot read it as a URDF") from None
    for link in range(-1, p.getNumJoints(body, physicsClientId=client)):
        p.setCollisionFilterGroupMask(body, link, OBSTACLE_GROUP, CHASSIS_GROUP | RAY_GROUP, physicsClientId=client)
    return body


def settled_twist(sim: Simulation, v: float, omega: float, seconds: float = 5.0,
                  settle: float = 2.5) -> tuple[float, float]:
    """Mean body twist (v, omega) over the settled part (after `settle` s) of a `seconds` s
    steady drive from rest at the origin: the drive calibration's measure."""
    sim.reset((0.0, 0.0, 0.0))
    samples = []
    for _ in range(int(round(seconds / CONTROL_DT))):
        sim.command(v, omega)
        sim.step()
        if sim.time > settle:
            samples.append(sim.body_twist)
    mean = np.mean(samples, axis=0)
    return float(mean[0]), float(mean[1])


# -------------------------------------------------------------------- start poses


def sample_start(world: World, rng: np.random.Generator, maps: WorldMaps | None = None) -> tuple[float, float, float]:
    """A collision-free start pose: world.start.pose plus uniform(-jitter, +jitter) per component.

    A draw is kept when `maps.grid.is_free(x, y)` (the grid is inflated by the robot radius) and
    every goal is reachable from it (a draw in a closed-off pocket would leave the operator stuck
    until the time limit), or, without maps, when the centre keeps START_CLEARANCE from every
    obstacle and inside the arena. After START_DRAWS rejected draws this raises InputError naming
    the start field."""
    pose = np.asarray(world.start.pose, dtype=float)
    jitter = np.asarray(world.start.jitter, dtype=float)
    if maps is not None:
        def free(x: float, y: float) -> bool:
            return maps.grid.is_free(x, y) and all(maps.reachable(g, x, y) for g in maps.goal_names)
    else:
        free = _clearance_test(world)
    for _ in range(START_DRAWS):
        x, y, yaw = pose + rng.uniform(-jitter, jitter)
        if free(float(x), float(y)):
            return float(x), float(y), math.remainder(float(yaw), 2 * math.pi)
    where = "collision-free pose from which every goal is reachable" if maps is not None else "collision-free pose"
    raise InputError(f"{world.where}: start: no {where} in {START_DRAWS} draws "
                     f"from start.pose {list(world.start.pose)} +- start.jitter {list(world.start.jitter)}")


def _clearance_test(world: World, clearance: float = START_CLEARANCE):
    """A function (x, y) -> bool: the point keeps `clearance` from obstacles and inside the arena."""
    boxes, circles = [], []
    for o in world.obstacles:
        if isinstance(o, Box):
            boxes.append((o.center[0], o.center[1], o.size[0] / 2, o.size[1] / 2, o.yaw))
        elif isinstance(o, Cylinder):
            circles.append((o.center[0], o.center[1], o.radius))
    boxes += urdf_footprints(world)
    (x0, y0), (x1, y1) = world.arena_min, world.arena_max

    def free(x: float, y: float) -> bool:
        if not (x0 + clearance <= x <= x1 - clearance and y0 + clearance <= y <= y1 - clearance):
            return False
        for cx, cy, r in circles:
            if math.hypot(x - cx, y - cy) < r + clearance:
                return False
        for cx, cy, hx, hy, yaw in boxes:
            c, s = math.cos(yaw), math.sin(yaw)
            u, v = c * (x - cx) + s * (y - cy), -s * (x - cx) + c * (y - cy)
            if math.hypot(max(abs(u) - hx, 0.0), max(abs(v) - hy, 0.0)) < clearance:
                return False
        return True

    return free


def _check_link_bounds(lo: np.ndarray, hi: np.ndarray, o: UrdfObstacle, where: str) -> None:
    """InputError unless a link's bounding box is a box near the obstacle's pose: PyBullet loads
    a NaN or negative size or position as an inverted box, which neither the maps nor the
    physics would ever meet."""
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise InputError(f"{where}: {o.path} has collision geometry of a NaN or negative size or position")
    if np.max(np.abs(np.concatenate([lo[:2], hi[:2]]) - np.tile(o.pose[:2], 2))) > MAX_OBSTACLE_SIZE:
        raise InputError(f"{where}: {o.path} has collision geometry more than {MAX_OBSTACLE_SIZE:g} m from "
                         "the obstacle's pose")


def urdf_footprints(world: World) -> list[tuple[float, float, float, float, float]]:
    """Axis-aligned footprints (cx, cy, hx, hy, 0) of the URDF obstacles, in their order, from
    their collision AABBs in a throwaway DIRECT client."""
    urdfs = [(i, o) for i, o in enumerate(world.obstacles) if isinstance(o, UrdfObstacle)]
    if not urdfs:
        return []
    client = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        out = []
        for i, o in urdfs:
            where = f"{world.where}: obstacles[{i}].path"
            body = load_urdf_obstacle(client, o, where)
            lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
            for link in range(-1, p.getNumJoints(body, physicsClientId=client)):
                if not p.getCollisionShapeData(body, link, physicsClientId=client):
                    continue  # PyBullet gives a link without collision shapes a 2 mm box at its origin
                a, b = map(np.array, p.getAABB(body, link, physicsClientId=client))
                _check_link_bounds(a, b, o, where)
                lo, hi = np.minimum(lo, a), np.maximum(hi, b)
            if not np.all(lo <= hi):
                raise InputError(f"{where}: {o.path} has no collision geometry (the robot would drive through it)")
            out.append(((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, 0.0))
        return out
    finally:
        _disconnect(client)
