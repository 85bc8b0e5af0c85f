"""Benchmark the maps: build time per packaged world (cold, one core), cached load time, and the
geodesic error against the exact visibility graph (tests/visibility.py), for the shipped
32-neighbour field at 0.05 m side by side with 8 neighbours and with a 0.1 m field grid.

    /work/venv/bin/python tools/bench_maps.py [--worlds scenario1,scenario4]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import testbed.maps as M  # noqa: E402
from testbed.world import World, load_world, world_files  # noqa: E402
from visibility import VisibilityGraph  # noqa: E402

VARIANTS = {"32-nbr 0.05 m (shipped)": (3, 0.05), "8-nbr 0.05 m": (1, 0.05), "32-nbr 0.1 m": (3, 0.1)}


def points(world: World, n: int = 80, seed: int = 0) -> np.ndarray:
    """Up to `n` random points (k, 2) in the arena, 0.3 m or more clear of the robot-inflated obstacles."""
    clear = M.rasterise(world, 0.05, M.ROBOT_RADIUS + 0.3)
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(world.arena_min[0], world.arena_max[0], 30 * n),
                rng.uniform(world.arena_min[1], world.arena_max[1], 30 * n)]
    return pts[clear.free_at(pts)][:n]


def build(world: World, reach: int, field_resolution: float) -> tuple[M.WorldMaps, float]:
    """The maps of `world` built with neighbour reach `reach` (left set in testbed.maps) and `field_resolution`,
    and the seconds taken."""
    M.NEIGHBOUR_REACH = reach
    M.move_masks.__defaults__ = (reach,)
    t = time.perf_counter()
    maps = M.build_maps(world, field_resolution=field_resolution)
    return maps, time.perf_counter() - t


def main() -> None:
    """Print the table of build times, geodesic errors and load times, then the query timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", default=",".join(sorted(world_files())), help="comma-separated worlds to build")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-maps-") as cache:  # cold builds, removed after
        os.environ["XDG_CACHE_HOME"] = cache
        build(load_world("scenario1"), 3, 0.05)  # warm the imports
        print("| world | cells | " + " | ".join(f"{v}: build (s) / max err / mean err" for v in VARIANTS) + " | cached load (s) |")
        print("|---|---|" + "---|" * len(VARIANTS) + "---|")
        for name in args.worlds.split(","):
            world = load_world(name)
            pts = points(world)
            exact = np.array([VisibilityGraph(world, M.ROBOT_RADIUS, xy).path_lengths(pts) for xy in world.goals.values()]).T
            far = exact > 1.0
            cells = []
            for reach, res in VARIANTS.values():
                maps, seconds = build(world, reach, res)
                rel = np.abs(maps.path_lengths_at(pts) - exact)[far] / exact[far]
                cells.append(f"{seconds:.2f} / {100 * rel.max():.1f} % / {100 * rel.mean():.2f} %")
            build(world, 3, 0.05)
            M.clear_memory_cache()
            M.maps_for(world)  # writes the disk cache
            M.clear_memory_cache()
            t = time.perf_counter()
            M.maps_for(world)
            load = time.perf_counter() - t
            print(f"| {name} | {maps.grid.occupied.size} | " + " | ".join(cells) + f" | {load:.3f} |")
        maps = M.maps_for(load_world("scenario4"))
        x, y = 20.3, -3.1
        n = 20000
        for _ in range(2):
            scalar = timeit.timeit(lambda: maps.path_lengths(x, y), number=n) / n
            vector = timeit.timeit(lambda: maps.path_lengths_at(np.array([x, y])), number=n) / n
        print(f"\nscenario4 (5 goals), one point: path_lengths {1e6 * scalar:.1f} us, "
              f"path_lengths_at {1e6 * vector:.1f} us, ratio {vector / scalar:.1f}x")
        route = timeit.timeit(lambda: maps.route("d", 12.1, -2.7), number=50) / 50
        print(f"scenario4 route start->d: {1e3 * route:.1f} ms")


if __name__ == "__main__":
    main()
