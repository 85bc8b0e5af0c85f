"""Measure the synthetic operators against the human calibration targets (docs/operators.md).

    python tools/calibrate_operators.py [--seeds 5] [--profiles p1,p2,p3,p4] [--jobs 2] [--markdown]

Drives every profile over scenario1-4 (seeds 0..n-1, no lidar: it does not change the
driving) and prints one row per profile: median speed, time stopped (< 0.05 m/s), median and
90th percentile of |yaw rate| (pooled over every 50 Hz tick of every trial), and the mean (SD)
trial duration per scenario, next to the human targets of the original experiments.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

SCENARIOS = ("scenario1", "scenario2", "scenario3", "scenario4")
HUMAN = {"speed": "~0.48", "stopped": "2-4", "yaw_median": "~0", "yaw_p90": "0.2-0.6",
         "durations": {"scenario1": "~21", "scenario2": "~24", "scenario3": "~78", "scenario4": "~38"}}
STOPPED = 0.05


def drive(world: str, profile: str, seed: int) -> dict:
    """One trial of `profile` in `world` (no lidar): duration, goal reached, per-tick speed and |yaw rate|."""
    from testbed.driving import simulate_trial

    trial = simulate_trial(world, profile, seed, lidar=False)
    return {
        "world": world, "profile": profile, "seed": seed, "duration": trial.duration,
        "reached": trial.meta["end"] == "reached",
        "speed": np.hypot(trial.velocity[:, 0], trial.velocity[:, 1]),
        "yaw_rate": np.abs(trial.velocity[:, 2]),
    }


def summarise(runs: list[dict]) -> dict:
    """One profile's figures: speed, time stopped, |yaw rate|, durations per scenario and goals reached."""
    speed = np.concatenate([r["speed"] for r in runs])
    yaw = np.concatenate([r["yaw_rate"] for r in runs])
    durations = {w: np.array([r["duration"] for r in runs if r["world"] == w]) for w in SCENARIOS}
    return {
        "speed": float(np.median(speed)), "stopped": 100.0 * float(np.mean(speed < STOPPED)),
        "yaw_median": float(np.median(yaw)), "yaw_p90": float(np.percentile(yaw, 90)),
        "durations": {w: (float(d.mean()), float(d.std(ddof=1)) if len(d) > 1 else 0.0) for w, d in durations.items()},
        "reached": (sum(r["reached"] for r in runs), len(runs)),
    }


def table(rows: dict[str, dict], markdown: bool) -> str:
    """The human targets and the profiles' rows as aligned text, or as a markdown table."""
    head = ["operator", "median speed (m/s)", "stopped (%)", "median abs(yaw rate) (rad/s)",
            "p90 abs(yaw rate) (rad/s)", *(f"{w} (s)" for w in SCENARIOS), "goal reached"]
    lines = [[ "human (target)", HUMAN["speed"], HUMAN["stopped"], HUMAN["yaw_median"], HUMAN["yaw_p90"],
               *(HUMAN["durations"][w] for w in SCENARIOS), "all"]]
    for name, s in rows.items():
        lines.append([name, f"{s['speed']:.3f}", f"{s['stopped']:.1f}", f"{s['yaw_median']:.3f}", f"{s['yaw_p90']:.2f}",
                      *(f"{m:.1f} ({sd:.1f})" for m, sd in (s["durations"][w] for w in SCENARIOS)),
                      f"{s['reached'][0]}/{s['reached'][1]}"])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        return "\n".join(out + ["| " + " | ".join(r) + " |" for r in lines])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(r, widths)) for r in [head, *lines])


def main() -> None:
    """Drive every profile over scenario1-4 and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--profiles", default="p1,p2,p3,p4")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    from joblib import Parallel, delayed

    from testbed.operators import PROFILES

    profiles = args.profiles.split(",")
    unknown = [p for p in profiles if p not in PROFILES]
    if args.seeds < 1 or args.jobs < 1 or unknown:
        parser.error(f"unknown profile {unknown[0]!r} (profiles: {', '.join(PROFILES)})" if unknown
                     else "--seeds and --jobs take 1 or more")
    jobs = [(w, p, s) for p in profiles for w in SCENARIOS for s in range(args.seeds)]
    start = time.perf_counter()
    runs = Parallel(n_jobs=args.jobs)(delayed(drive)(*j) for j in jobs)
    wall = time.perf_counter() - start
    rows = {p: summarise([r for r in runs if r["profile"] == p]) for p in profiles}
    print(table(rows, args.markdown))
    simulated = sum(r["duration"] for r in runs)
    print(f"\n{len(runs)} trials, {simulated:.0f} s simulated in {wall:.0f} s wall with {args.jobs} job(s)")


if __name__ == "__main__":
    main()
