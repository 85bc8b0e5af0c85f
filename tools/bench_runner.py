"""Runner benchmarks: one scenario trial against real time, per-update latency of every
built-in estimator, and the wall time of the full `testbed compare` sweep.

    python tools/bench_runner.py [--skip-compare] [--repeat N] [--estimators boir,nearest] [--worlds scenario1]

Prints the figures recorded in docs/benchmarks.md ("Runner" section).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time


def single_trial(world_name: str, estimators: dict, repeat: int) -> tuple[float, float, float, float]:
    """(simulated seconds, best wall seconds of simulation + features + estimators, the same
    without the lidar (as a run of estimators that read no scans is), best of the simulation
    alone) over `repeat` alternating runs of the same trial."""
    from testbed.driving import simulate_trial
    from testbed.runner import execute_trial, protocol_specs
    from testbed.world import load_world

    spec = protocol_specs(world_name, ["p1"], 1, seed=0)[0]
    world = load_world(world_name)
    result = execute_trial(spec, estimators, rate=10.0)  # warm the map cache and imports
    full, blind, alone = [], [], []
    for _ in range(repeat):
        start = time.perf_counter()
        execute_trial(spec, estimators, rate=10.0)
        full.append(time.perf_counter() - start)
        start = time.perf_counter()
        execute_trial(spec, estimators, rate=10.0, lidar=False)
        blind.append(time.perf_counter() - start)
        start = time.perf_counter()
        simulate_trial(world, "p1", spec.seed, lidar=True)
        alone.append(time.perf_counter() - start)
    return result.duration, min(full), min(blind), min(alone)


def latencies(world_name: str, names: list[str]) -> dict[str, float]:
    """Median microseconds per update of each estimator, on the steps of one trial."""
    from testbed.driving import simulate_trial
    from testbed.estimator import Context
    from testbed.maps import maps_for
    from testbed.observe import observe
    from testbed.runner import prepare_estimators, protocol_specs
    from testbed.world import load_world

    world = load_world(world_name)
    spec = protocol_specs(world_name, ["p2"], 1, seed=1)[0]
    maps = maps_for(world)
    steps = observe(simulate_trial(world, "p2", spec.seed, lidar=False), maps, 10.0).steps
    out = {}
    for name, est in prepare_estimators(names, world, quiet=True).items():
        est.reset(world.goal_names, Context(positions=dict(world.goals), world=world, maps=maps))
        times = []
        for s in steps:
            t0 = time.perf_counter_ns()
            est.update(s)
            times.append(time.perf_counter_ns() - t0)
        out[name] = statistics.median(times) / 1000.0
    return out


def main() -> None:
    """Print the single-trial, per-update latency and compare-sweep figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-compare", action="store_true", help="Skip the full compare sweep.")
    parser.add_argument("--repeat", type=int, default=5, help="Runs of each trial; the best is reported.")
    parser.add_argument("--estimators", help="Comma-separated estimators to time (default: every built-in one).")
    parser.add_argument("--worlds", default="scenario1,scenario2,scenario3,scenario4",
                        help="Comma-separated worlds of the single-trial figures (default: scenario1-4).")
    args = parser.parse_args()

    from testbed.plugins import estimator_infos
    from testbed.runner import prepare_estimators
    from testbed.world import load_world

    names = args.estimators.split(",") if args.estimators else [
        n for n, info in estimator_infos().items() if info.status == "ok" and info.distribution == "testbed"]
    print(f"estimators: {', '.join(names)}")
    for world in args.worlds.split(","):
        ests = prepare_estimators(names, load_world(world), quiet=True)
        simulated, wall, blind, sim_only = single_trial(world, ests, args.repeat)
        print(f"{world}: one trial of {simulated:.1f} s simulated, lidar 10 Hz, all estimators at 10 Hz: "
              f"best of {args.repeat} {wall:.3f} s wall = {simulated / wall:.0f}x real time "
              f"(simulation alone {simulated / sim_only:.0f}x); without the lidar, as `testbed run` of "
              f"the built-ins does it, {blind:.3f} s = {simulated / blind:.0f}x, {wall / blind:.1f} times faster")
    print("per-update latency, median over one scenario4 trial (5 goals), features excluded:")
    for name, us in latencies("scenario4", names).items():
        print(f"  {name:<12} {us:8.1f} us")
    if not args.skip_compare:
        cmd = [sys.executable, "-m", "testbed", "compare", "--estimator", "all", "--quiet", "--jobs",
               str(os.cpu_count() or 1)]
        start = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            sys.exit(f"compare failed: {done.stderr.strip()}")
        print(f"testbed compare, scenario1-4, all built-in estimators, 20 trials each, on {os.cpu_count()} cores: "
              f"{wall:.1f} s wall (target <= 60 s)")


if __name__ == "__main__":
    main()
