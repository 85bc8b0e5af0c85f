"""Drive one trial: the world's task gives the intent sequence, a synthetic operator drives the
simulated Husky through the joystick model, and everything is recorded in a Trial.

Timing (all simulation time): the control tick is `sim.CONTROL_DT` (1/50 s); the operator
sends a command every `COMMAND_EVERY` ticks (25 Hz) and it is applied before that tick's
physics step; the simulation's lidar scans every 5 ticks (10 Hz). A goal counts as reached
within `REACH_RADIUS` of it; the trial ends when the last intended goal is reached or at
`max_time`.
"""

from __future__ import annotations

import itertools
import math
import numbers
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from testbed import __version__
from testbed.errors import InputError
from testbed.joystick import Joystick
from testbed.geometry import wrap
from testbed.operators import Profile, SyntheticOperator, get_profile
from testbed.trial import Trial, odometry_from_states, states_from_odometry
from testbed.values import finite_number, shown
from testbed.world import REACH_RADIUS

if TYPE_CHECKING:
    from testbed.lidar import LidarConfig
    from testbed.maps import WorldMaps
    from testbed.sim import Simulation
    from testbed.world import World

COMMAND_EVERY = 2
NOMINAL_SPEED = 0.5


def seed_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Independent generators for the start pose, the task and the operator of one trial."""
    children = np.random.SeedSequence(int(seed)).spawn(3)
    return tuple(np.random.default_rng(c) for c in children)  # type: ignore[return-value]


def intent_sequence(world: World, rng: np.random.Generator) -> tuple[str, ...]:
    """The intended goals in order: the task's list, or `random` distinct goals drawn with rng."""
    if world.task.goals:
        return tuple(world.task.goals)
    names = list(world.goals)
    picks = rng.choice(len(names), size=world.task.random, replace=False)
    return tuple(names[int(i)] for i in picks)


@dataclass
class Intent:
    """Ground truth: the current intended goal, moving on as the world's task says."""

    sequence: tuple[int, ...]
    switch: str | float
    goal_xy: np.ndarray
    maps: WorldMaps
    position: int = 0
    reference: float = 0.0

    def __post_init__(self) -> None:
        self._goals = [(float(x), float(y)) for x, y in np.asarray(self.goal_xy, dtype=float).reshape(-1, 2)]
        self._fraction = None if self.switch == "reach" else 1.0 - float(self.switch)

    def begin(self, x: float, y: float) -> None:
        """Take the path length from (x, y) to the current goal as the reference of a fraction switch."""
        self.reference = float(self.maps.path_lengths(x, y)[self.current])

    @property
    def current(self) -> int:
        """The index of the goal intended now."""
        return self.sequence[self.position]

    @property
    def last(self) -> bool:
        """Whether the goal intended now is the sequence's last."""
        return self.position == len(self.sequence) - 1

    def update(self, x: float, y: float) -> str | None:
        """"done" when the last goal is reached, "reach" or "fraction" when the intent moves
        on (the new goal is `current`), else None."""
        current = self.sequence[self.position]
        gx, gy = self._goals[current]
        near = math.hypot(x - gx, y - gy) < REACH_RADIUS
        if self.last:
            return "done" if near else None
        if self._fraction is None:
            if not near:
                return None
            kind = "reach"
        elif near:
            kind = "reach"
        elif float(self.maps.path_lengths(x, y)[current]) <= self._fraction * self.reference:
            kind = "fraction"
        else:
            return None
        self.position += 1
        self.begin(x, y)
        return kind


def default_max_time(maps: WorldMaps, start: tuple[float, float, float], sequence: list[int],
                     goal_xy: np.ndarray) -> float:
    """Three times the geodesic tour at full speed, plus 30 s."""
    x, y = start[0], start[1]
    length = 0.0
    for g in sequence:
        length += float(maps.path_lengths(x, y)[g])
        x, y = goal_xy[g]
    return 3.0 * length / NOMINAL_SPEED + 30.0


class Recorder:
    """Collects one trial tick by tick: states, ground truth, commands as sent and scans."""

    def __init__(self, world: World, maps: WorldMaps, sim: Simulation, start: tuple[float, float, float],
                 sequence: tuple[str, ...], lidar: bool):
        names = list(world.goals)
        unknown = [g for g in sequence if g not in world.goals]
        if unknown or not sequence:
            raise InputError(f"goal_sequence: unknown goal(s) {unknown or 'none given'} (goals are {', '.join(names)})")
        repeated = [a for a, b in zip(sequence, sequence[1:]) if a == b]
        if repeated:  # as a world's task.goals: the second would be reached at the start
            raise InputError(f"goal_sequence: goal {repeated[0]} twice in a row")
        self.world, self.sim, self.start, self.sequence, self.lidar = world, sim, start, sequence, lidar
        self.goal_xy = world.goal_array
        self.intent = Intent(tuple(names.index(g) for g in sequence), world.task.switch, self.goal_xy, maps)
        self.intent.begin(start[0], start[1])
        self.poses: list = []
        self.velocities: list = []
        self.truth: list[int] = []
        self.cmd_ticks: list[int] = []
        self.cmds: list[tuple[float, float]] = []
        self.scan_ticks: list[int] = []
        self.scans: list[np.ndarray] = []
        self.events: list[tuple[float, float, float]] = []
        self.end = "max_time"

    def observe(self, tick: int) -> str | None:
        """Record the state at `tick` and move the intent on; returns `Intent.update`'s answer."""
        pose = self.sim.pose
        self.poses.append(pose)
        self.velocities.append(self.sim.velocity)
        change = self.intent.update(pose[0], pose[1])
        self.truth.append(self.intent.current)
        if change == "done":
            self.end = "reached"
        elif self.lidar and self.sim.scan_due():
            self.scan_ticks.append(tick)
            self.scans.append(np.asarray(self.sim.scan(), dtype=np.float32))
        return change

    def command(self, tick: int, v: float, w: float) -> None:
        """Send a command, stamped with this tick, to the simulation."""
        self.sim.command(v, w)
        self.cmd_ticks.append(tick)
        self.cmds.append((v, w))

    def indicate(self, t: float, goal: int) -> None:
        """Record the operator pointing at goal index `goal` at time `t`."""
        self.events.append((t, float(self.goal_xy[goal][0]), float(self.goal_xy[goal][1])))

    def trial(self, operator: str, seed: int, trial_index: int, meta: dict) -> Trial:
        """What was recorded as a Trial; `meta` is added to its meta."""
        from testbed import sim as simulation

        dt = simulation.CONTROL_DT
        raw = np.array(self.poses, dtype=float).reshape(-1, 3)
        quat, twist = odometry_from_states(raw, np.array(self.velocities, dtype=float).reshape(-1, 3))
        pose, velocity = states_from_odometry(raw[:, :2], quat, twist)
        meta = {
            "task": {"switch": self.world.task.switch, "reach_radius": REACH_RADIUS},
            "rates": {"control": 1.0 / dt, "command": 1.0 / (COMMAND_EVERY * dt)},
            "sim_seed": int(seed),
            "lidar": lidar_geometry(self.sim) if self.lidar else None,
            "end": self.end,
            **meta,
        }
        return Trial(
            world=self.world.name, world_digest=self.world.digest, goals=dict(self.world.goals),
            operator=operator, seed=int(seed), control_dt=dt, t=np.arange(len(raw)) * dt, pose=pose,
            velocity=velocity, true_goal=np.array(self.truth, dtype=np.int64),
            cmd_t=np.array(self.cmd_ticks, dtype=np.int64) * dt, cmd=np.array(self.cmds, dtype=float).reshape(-1, 2),
            version=__version__, trial_index=int(trial_index), start_pose=self.start, goal_sequence=self.sequence,
            scan_t=np.array(self.scan_ticks, dtype=np.int64) * dt if self.lidar else None,
            scans=np.stack(self.scans) if self.lidar and self.scans else None, events=tuple(self.events),
            orientation=quat, twist=twist, meta=meta,
        )


def check_start_pose(world: World, maps: WorldMaps, start: tuple[float, float, float],
                     goals: Sequence[str] = ()) -> None:
    """InputError unless a `start_pose` override lies in the arena, in a free cell of the maps'
    grid (inflated by the robot's radius) and where each of `goals` can be reached from, as
    `maps.check_world` asks of the world's start."""
    from testbed.maps import check_free

    if not all(math.isfinite(v) for v in start):
        raise InputError(f"start_pose: expected finite numbers (x, y, yaw), got {list(start)}")
    xy = [start[0], start[1]]
    (x0, y0), (x1, y1) = world.arena_min, world.arena_max
    if not (x0 <= xy[0] < x1 and y0 <= xy[1] < y1):  # as the world's own start: upper edges outside
        raise InputError(f"start_pose: {xy} lies outside the arena {list(world.arena_min)}..{list(world.arena_max)}")
    check_free(maps, xy, "start_pose")
    for goal in goals:
        if goal in world.goals and not maps.reachable(goal, *xy):  # unknown goals are refused later
            raise InputError(f"start_pose: goal {goal} is not reachable from {xy}")


def check_drivable(world: World) -> None:
    """InputError naming start.pose when every start the world can draw (its pose, +- its x, y
    jitter) lies within REACH_RADIUS of a goal its task can begin with: such a trial would end
    before it began, and `plan_trial`, which redraws starts within reach, would refuse it only
    once earlier trials were written; or naming a goal within REACH_RADIUS of the one a trial
    can go to it from (the task's next goal, or any two goals of a random task of two or more)."""
    (x, y), (dx, dy) = world.start.pose[:2], world.start.jitter[:2]
    corners = [(x + sx * dx, y + sy * dy) for sx in (-1, 1) for sy in (-1, 1)]
    for goal in world.task.goals[:1] or tuple(world.goals):
        # the reach disc is convex: the jitter box lies in it when its corners do
        if goal in world.goals and all(math.dist(c, world.goals[goal]) < REACH_RADIUS for c in corners):
            jitter = f" (+- {[dx, dy]})" if dx or dy else ""
            raise InputError(f"{world.where}: start.pose: {[x, y]}{jitter} lies within the reach "
                             f"radius ({REACH_RADIUS:g} m) of goal {goal}, which a trial can begin with: it would "
                             "end before it began")
    fixed = world.task.goals
    if fixed:
        pairs = list(zip(fixed, fixed[1:]))
    else:
        pairs = list(itertools.combinations(world.goals, 2)) if world.task.random > 1 else []
    for a, b in pairs:
        gap = math.dist(world.goals[a], world.goals[b])
        if gap < REACH_RADIUS:
            raise InputError(f"{world.where}: goals.{b}: {gap:.2f} m from goal {a}, within the reach radius "
                             f"({REACH_RADIUS:g} m): a trial that goes from one to the other reaches both at once")


def plan_trial(
    world: World, seed: int, start_pose: Sequence[float] | None = None, goal_sequence: Sequence[str] | None = None
) -> tuple[WorldMaps, tuple[float, float, float], tuple[str, ...]]:
    """The maps, start pose and intent sequence of a trial of `world` with `seed`; a
    `start_pose` override must be free (`check_start_pose`), a drawn start is out of reach of
    the first goal."""
    from testbed import sim as simulation
    from testbed.maps import maps_for

    maps = maps_for(world)
    rng_start, rng_task, _ = seed_streams(seed)
    sequence = tuple(goal_sequence) if goal_sequence is not None else intent_sequence(world, rng_task)
    if start_pose is not None:
        if len(start_pose) != 3:
            raise InputError(f"start_pose: expected (x, y, yaw), got {list(start_pose)}")
        x, y, yaw = (float(v) for v in start_pose)
        start = (x, y, yaw)
        check_start_pose(world, maps, start, sequence)
    else:
        # A start within reach of the first goal would end a one-goal trial before it began
        # (the start jitter of some worlds covers a goal): drawn again.
        first = world.goals.get(sequence[0]) if sequence else None  # unknown goals are refused later
        for _ in range(simulation.START_DRAWS):
            start = simulation.sample_start(world, rng_start, maps)
            if first is None or math.dist(start[:2], first) >= REACH_RADIUS:
                break
        else:
            raise InputError(f"{world.where}: start: every drawn pose lies within {REACH_RADIUS:g} m "
                             f"(the reach radius) of goal {sequence[0]}")
    return maps, start, sequence


def simulate_trial(world: World | str | os.PathLike, operator: str | Profile, seed: int, *, lidar: bool = True,
                   start_pose: tuple[float, float, float] | None = None,
                   goal_sequence: tuple[str, ...] | None = None, max_time: float | None = None,
                   indications: bool = False, trial_index: int = 0) -> Trial:
    """Drive one trial of `world` (a World, a world name or a world file's path) with `operator`
    (a profile or its name), all randomness from `seed`. `start_pose` and `goal_sequence`
    override the world's start and task; with `indications` the operator also points
    explicitly at each goal it turns to (Trial.events). The operator reacts to an intent switch
    after its reaction delay (plus its overshoot when the switch is a goal reached). `seed`
    must be an int >= 0, `max_time` (s) finite and positive and `start_pose` free space, else
    InputError."""
    from testbed import sim as simulation
    from testbed.world import as_world

    simulation.check_seed(seed)
    if max_time is not None and (isinstance(max_time, bool) or not isinstance(max_time, numbers.Real)
                                 or not (math.isfinite(max_time) and max_time > 0)):
        raise InputError(f"max_time: expected a finite number of seconds > 0, got {max_time!r}")
    world = as_world(world)
    profile = get_profile(operator, "operator") if isinstance(operator, str) else operator
    maps, start, sequence = plan_trial(world, seed, start_pose, goal_sequence)
    _, _, rng_operator = seed_streams(seed)
    dt = simulation.CONTROL_DT
    delay = max(0, int(round(profile.reaction_delay / dt)))
    sim = simulation.Simulation(world, seed=seed, lidar=simulation.LidarConfig() if lidar else None)
    try:
        sim.reset(start)
        rec = Recorder(world, maps, sim, start, sequence, lidar)
        if max_time is None:
            max_time = default_max_time(maps, start, list(rec.intent.sequence), rec.goal_xy)
        stick = Joystick()
        driver = SyntheticOperator(profile, maps, rng_operator, COMMAND_EVERY * dt, stick.config)
        driver.set_goal(rec.intent.current, start, 0.0)
        if indications:
            rec.indicate(0.0, rec.intent.current)
        pending: tuple[int, int, float] | None = None
        for tick in range(int(round(max_time / dt)) + 1):
            change = rec.observe(tick)
            if change == "done":
                break
            if change is not None:
                pending = (tick + delay, rec.intent.current, profile.overshoot if change == "reach" else 0.0)
            if tick % COMMAND_EVERY == 0:
                t = tick * dt
                seen = rec.poses[max(0, tick - delay)]
                if pending is not None and tick >= pending[0]:
                    driver.set_goal(pending[1], seen, t, hold=pending[2])
                    if indications:
                        rec.indicate(t, pending[1])
                    pending = None
                v, w = stick.move(*driver.act(t, seen), COMMAND_EVERY * dt)
                rec.command(tick, v, w)
            sim.step()
    finally:
        sim.close()
    return rec.trial(profile.name, seed, trial_index, {
        "max_time": float(max_time), "profile": profile.params(), "indications": bool(indications),
        "backups": driver.backups})


@dataclass(frozen=True)
class ReplayResult:
    """How a re-driven trial compares with its recording."""

    ticks: int
    commands: int
    position_error: float
    yaw_error: float
    speed_error: float  # of the body twist's linear part, m/s
    yaw_rate_error: float  # rad/s
    identical: bool  # odometry and scans alike
    scans: int = 0  # recorded scans compared
    scan_error: float = 0.0  # the largest range deviation over them, m (inf: a hit against a miss)


def replay_trial(world: World, trial: Trial) -> ReplayResult:
    """Re-drive `trial` in `world`: the same start pose and simulation seed, each recorded
    command applied at exactly its tick, and the lidar (when the trial has scans) scanning at its
    recorded rate and noise. `identical` is True when every recorded /odom value (position,
    quaternion, body twist) and every recorded range is reproduced bit for bit."""
    from testbed import sim as simulation

    dt = trial.control_dt
    if trial.start_pose is None or trial.seed is None:
        what = "start pose" if trial.start_pose is None else "seed"
        raise InputError(f"trial of {trial.world!r}: no {what} recorded: cannot re-drive it")
    ticks = np.round(np.asarray(trial.t) / dt).astype(np.int64)
    commands = dict(zip(np.round(np.asarray(trial.cmd_t) / dt).astype(np.int64).tolist(), trial.cmd.tolist()))
    lidar = recorded_lidar(trial)
    scan_ticks = set(np.round(np.asarray(trial.scan_t) / dt).astype(np.int64).tolist()) if lidar else set()
    sim = simulation.Simulation(world, seed=int(trial.meta.get("sim_seed", trial.seed)), lidar=lidar)
    poses, velocities, scans = [], [], []
    try:
        sim.reset(tuple(trial.start_pose))
        for tick in range(int(ticks[-1]) + 1 if len(ticks) else 0):
            poses.append(sim.pose)
            velocities.append(sim.velocity)
            if tick in scan_ticks:
                scans.append(np.asarray(sim.scan(), dtype=np.float32))
            if tick in commands:
                sim.command(*commands[tick])
            sim.step()
    finally:
        sim.close()
    raw = np.array(poses, dtype=float).reshape(-1, 3)[ticks]
    quat, twist = odometry_from_states(raw, np.array(velocities, dtype=float).reshape(-1, 3)[ticks])
    pose, _ = states_from_odometry(raw[:, :2], quat, twist)
    rec_quat, rec_twist = trial.odometry()
    identical = bool(np.array_equal(raw[:, :2], trial.pose[:, :2]) and np.array_equal(quat, rec_quat)
                     and np.array_equal(twist, rec_twist))
    d_yaw = np.abs(wrap(pose[:, 2] - trial.pose[:, 2]))
    scan_error = (_scan_deviation(np.array(scans, dtype=np.float32), trial.scans)
                  if lidar and trial.scans is not None else 0.0)  # recorded_lidar: None without scans
    return ReplayResult(
        ticks=len(ticks), commands=len(commands),
        position_error=float(np.max(np.hypot(*(raw[:, :2] - trial.pose[:, :2]).T), initial=0.0)),
        yaw_error=float(np.max(d_yaw, initial=0.0)),
        speed_error=float(np.max(np.hypot(*(twist[:, :2] - rec_twist[:, :2]).T), initial=0.0)),
        yaw_rate_error=float(np.max(np.abs(twist[:, 2] - rec_twist[:, 2]), initial=0.0)),
        identical=identical and scan_error == 0.0, scans=len(scans), scan_error=scan_error,
    )


def recorded_lidar(trial: Trial) -> LidarConfig | None:
    """The LidarConfig the trial's scans were taken with (None without scans); its rate and
    noise come from meta['lidar']."""
    from testbed.sim import LidarConfig, scan_every

    if trial.scans is None or not len(trial.scans):
        return None
    geometry = trial.meta.get("lidar")
    if not isinstance(geometry, dict):
        raise InputError("lidar: the trial has scans but no LaserScan geometry")
    rate, noise = geometry.get("rate"), geometry.get("noise")
    if finite_number(rate) and finite_number(noise):
        try:
            lidar = LidarConfig(rate=float(rate), noise=float(noise))
            scan_every(lidar)
            return lidar
        except ValueError:
            pass
    raise InputError(f"lidar: rate and noise: expected a rate the simulation can scan at and a noise >= 0, "
                     f"got {shown(rate)} and {shown(noise)}")


def _scan_deviation(replayed: np.ndarray, recorded: np.ndarray) -> float:
    """The largest range difference between two scan sequences, m: 0 when bit-identical, inf
    where one sees a hit and the other a miss (or the shapes differ)."""
    if replayed.shape != recorded.shape:
        return math.inf
    same = (replayed == recorded) | (np.isnan(replayed) & np.isnan(recorded))  # inf == inf: both misses
    differ = ~same
    return float(np.max(np.abs(replayed[differ].astype(float) - recorded[differ]), initial=0.0))


def lidar_geometry(sim: Simulation) -> dict:
    """The LaserScan geometry, rate and noise of the simulation's lidar, for the bag."""
    from testbed.sim import CONTROL_DT

    assert sim.lidar is not None  # asked only of a simulation with a lidar
    return sim.lidar.geometry(sim.scan_every * CONTROL_DT)
