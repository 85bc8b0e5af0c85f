"""Check the packaged worlds with their maps and print the task path-length table of docs/worlds.md.

For every world: start and goals free and reachable, and for each task the geodesic length of
the intended path (switching at the task's fraction of the current route, or on reaching the
goal; for `random: N` the mean over every ordered N-tuple of distinct goals), the time it takes
at 0.48 m/s (the human operators' speed), and the share of jittered start poses that are free
and reach every goal.

    /work/venv/bin/python tools/world_table.py
"""

from __future__ import annotations

import itertools
import sys
from typing import Sequence

import numpy as np

from testbed.maps import WorldMaps, build_maps
from testbed.world import World, load_world, world_files

SPEED = 0.48
HUMAN_SECONDS = {"scenario1": 21, "scenario2": 24, "scenario3": 78, "scenario4": 38}


def point_at(path: np.ndarray, distance: float) -> np.ndarray:
    """The point `distance` metres along a polyline."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.r_[0.0, np.cumsum(seg)]
    i = min(int(np.searchsorted(cum, distance, side="right")) - 1, len(seg) - 1)
    t = 0.0 if seg[i] == 0 else (distance - cum[i]) / seg[i]
    return path[i] + np.clip(t, 0, 1) * (path[i + 1] - path[i])


def sequence_length(maps: WorldMaps, world: World, sequence: Sequence[str]) -> tuple[float, float]:
    """Geodesic and straight-line length of driving the goal sequence from the start."""
    here = np.array(world.start.pose[:2])
    geo = straight = 0.0
    for k, goal in enumerate(sequence):
        target = np.array(world.goals[goal])
        full = maps.path_length(goal, *here)
        last = k == len(sequence) - 1
        if world.task.switch == "reach" or last:
            geo += full
            straight += float(np.hypot(*(target - here)))
            here = target
        else:
            route = maps.route(goal, *here)
            nxt = point_at(route, world.task.switch * full)
            geo += world.task.switch * full
            straight += float(np.hypot(*(nxt - here)))
            here = nxt
    return geo, straight


def task_sequences(world: World) -> list[tuple[str, ...]]:
    """The task's goal sequence, or for `random: N` every ordered N-tuple of distinct goals."""
    if world.task.goals:
        return [world.task.goals]
    return list(itertools.permutations(world.goals, world.task.random))


def start_feasibility(maps: WorldMaps, world: World, n: int = 2000, seed: int = 0) -> float:
    """Share of uniformly jittered start positions that are free and reach every goal."""
    rng = np.random.default_rng(seed)
    (x, y, _), (jx, jy, _) = world.start.pose, world.start.jitter
    pts = np.c_[x + rng.uniform(-jx, jx, n), y + rng.uniform(-jy, jy, n)]
    ok = maps.grid.free_at(pts)
    for f in maps.fields:
        r, c = f.grid.cell_of(pts)
        inside = (r >= 0) & (r < f.grid.shape[0]) & (c >= 0) & (c < f.grid.shape[1])
        ok &= inside
        ok[inside] &= f.reached[r[inside], c[inside]]
    return float(ok.mean())


def main() -> int:
    """Print the table and any problems; the exit status, 1 when there are problems."""
    problems = []
    rows = []
    for name in sorted(world_files()):
        world = load_world(name)
        maps = build_maps(world)
        sx, sy, _ = world.start.pose
        if not maps.grid.is_free(sx, sy):
            problems.append(f"{name}: start ({sx}, {sy}) is not free")
        for g, (gx, gy) in world.goals.items():
            if not maps.grid.is_free(gx, gy):
                problems.append(f"{name}: goal {g} is not free")
            if not maps.reachable(g, sx, sy):
                problems.append(f"{name}: goal {g} is not reachable from the start")
        seqs = task_sequences(world)
        lengths = np.array([sequence_length(maps, world, s) for s in seqs])
        geo, straight = lengths.mean(axis=0)
        task = " -> ".join(seqs[0]) if len(seqs) == 1 else f"random {world.task.random} of {len(world.goals)} ({len(seqs)} sequences)"
        if world.task.switch != "reach":
            task += f", switch at {world.task.switch:g}"
        human = HUMAN_SECONDS.get(name)
        jitter = start_feasibility(maps, world) if any(world.start.jitter[:2]) else None
        rows.append((name, task, straight, geo, geo / SPEED, human, jitter))
    print("| world | task | straight (m) | geodesic (m) | at 0.48 m/s (s) | humans (s) | feasible jittered starts |")
    print("|---|---|---|---|---|---|---|")
    for name, task, straight, geo, secs, human, jitter in rows:
        print(f"| {name} | {task} | {straight:.1f} | {geo:.1f} | {secs:.0f} | {human if human else '-'} | "
              f"{'-' if jitter is None else f'{100 * jitter:.0f} %'} |")
    for p in problems:
        print("PROBLEM:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
