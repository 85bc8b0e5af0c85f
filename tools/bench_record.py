"""Time one trial through its whole life: simulate (operator + physics, with and without the
lidar), write the bag, read it back, re-drive it (replay), side by side in one run.

    python tools/bench_record.py [--worlds scenario1,scenario3] [--repeat 3]

Prints the best of `--repeat` runs of each stage and the real-time factor of simulating.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Callable, TypeVar

T = TypeVar("T")


def best(fn: Callable[[], T], repeat: int) -> tuple[float, T]:
    """The fastest of `repeat` calls of `fn` (s), and what the last call returned."""
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def main() -> None:
    """Time every stage for each world, with the lidar and without, and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", default="scenario1,scenario3")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    from bridges.bag import read_trial_bag, write_trial_bag
    from testbed.driving import replay_trial, simulate_trial
    from testbed.world import load_world

    with tempfile.TemporaryDirectory() as tmp:  # the bags go with it
        folder = Path(tmp)
        for name in args.worlds.split(","):
            world = load_world(name)
            simulate_trial(world, "p1", 99, lidar=False)  # maps built and cached, imports done
            for lidar in (True, False):
                t_sim, trial = best(lambda: simulate_trial(world, "p1", 1, lidar=lidar), args.repeat)
                path = folder / f"{name}-{lidar}.bag"
                t_write, _ = best(lambda: write_trial_bag(trial, path, scan=lidar), args.repeat)
                t_read, back = best(lambda: read_trial_bag(path), args.repeat)
                t_replay, result = best(lambda: replay_trial(world, back), args.repeat)
                print(f"{name} lidar={'on ' if lidar else 'off'} {trial.duration:5.1f} s trial: "
                      f"simulate {t_sim:.2f} s ({trial.duration / t_sim:.0f}x real time), "
                      f"write {t_write:.2f} s ({path.stat().st_size / 1e6:.1f} MB), read {t_read:.2f} s, "
                      f"replay {t_replay:.2f} s ({'bit-identical' if result.identical else 'DIFFERENT'})")


if __name__ == "__main__":
    main()
