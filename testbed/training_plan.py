"""What every training phase (MLOII's `testbed.training`, mloii-bayes's `testbed.goal_training`)
plans its trials with: seeds in the training namespace, which no evaluation seed ever meets,
the plan's checks, and start poses at least MIN_START_PATH (geodesic) from the trial's goal."""

from __future__ import annotations

import hashlib
import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from testbed.errors import InputError
from testbed.protocol import MAX_SEED

if TYPE_CHECKING:
    from testbed.maps import WorldMaps
    from testbed.world import World

MIN_START_PATH = 2.5


def namespace_seed(key: str) -> int:
    """A simulation seed hashed from `key` with the top bit of 32 set: in [2**31, 2**32), the
    training namespace, never an evaluation seed (those are below 2**31)."""
    digest = hashlib.sha256(key.encode()).digest()
    return int.from_bytes(digest[:4], "little") | 0x80000000


def uniform_start(world: World, maps: WorldMaps, goal: int, rng: np.random.Generator) -> tuple[float, float, float]:
    """A start pose uniform over the free space from which every goal is reachable, heading
    uniform, at least MIN_START_PATH (geodesic) from `goal` (InputError naming the world's file)."""
    reachable = np.all(maps.reached, axis=0)
    rows, cols = np.nonzero(reachable)
    if rows.size == 0:
        raise InputError(f"{world.where}: no free space from which every goal is reachable")
    centres = maps.nav.centre(rows, cols)
    far = maps.path_lengths_at(centres)[:, goal] >= MIN_START_PATH
    if not far.any():
        raise InputError(f"{world.where}: no free start {MIN_START_PATH} m or more from goal {maps.goal_names[goal]}")
    centres = centres[far]
    half = 0.5 * maps.nav.resolution
    for _ in range(100):
        x, y = centres[rng.integers(len(centres))] + rng.uniform(-half, half, size=2)
        if maps.grid.is_free(x, y):
            return float(x), float(y), float(rng.uniform(-math.pi, math.pi))
    raise InputError(f"{world.where}: could not draw a free start pose")


def check_plan(trials: int, operators: Sequence[str], seed: int) -> None:
    """A training plan needs at least one trial, known operator profiles and a seed the forest
    takes (InputError)."""
    from testbed.operators import get_profile

    if trials < 1:
        raise InputError(f"--trials: expected at least 1, got {trials}")
    if not 0 <= seed <= MAX_SEED:
        raise InputError(f"--seed: expected 0 to {MAX_SEED}, got {seed}")
    if not operators:
        raise InputError("--operators: expected at least one operator profile")
    for op in operators:
        get_profile(op, "--operators")


def jittered_start(world: World, maps: WorldMaps, goal: int, rng: np.random.Generator) -> tuple[float, float, float]:
    """A start pose drawn from the world's start and jitter (`sim.sample_start`), drawn again
    (up to 100 times, then InputError) while it is closer than MIN_START_PATH (geodesic) to `goal`."""
    from testbed.sim import sample_start

    for _ in range(100):
        start = sample_start(world, rng, maps)
        if maps.path_lengths(start[0], start[1])[goal] >= MIN_START_PATH:
            return start
    raise InputError(f"{world.where}: start.jitter: no start in it is {MIN_START_PATH} m or more "
                     f"from goal {maps.goal_names[goal]} (100 draws)")
