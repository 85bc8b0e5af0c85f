"""Draw the paths of the synthetic operator profiles over one world (docs/img/operators-*.png).

    python tools/plot_operators.py [--world scenario3] [--seeds 3] [--out docs/img/operators-scenario3.png]

One colour per profile, one line per seed, on the world drawing of `testbed show`; a dot marks
where the intended goal switched.
"""

from __future__ import annotations

import argparse

COLOURS = {"p1": "#1f77b4", "p2": "#ff7f0e", "p3": "#2ca02c", "p4": "#9467bd"}
PROFILE_NOTES = {"p1": "steady", "p2": "corner-cutter", "p3": "wanderer", "p4": "late reactor"}


def main() -> None:
    """Draw every profile's paths over the world and save the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="scenario3")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    import numpy as np

    from testbed.draw import draw_world, save_figure
    from testbed.driving import simulate_trial
    from testbed.maps import maps_for
    from testbed.world import load_world

    world = load_world(args.world)
    fig = draw_world(world, maps_for(world))
    ax = fig.axes[0]
    for name, colour in COLOURS.items():
        for seed in range(args.seeds):
            trial = simulate_trial(world, name, seed, lidar=False)
            xy = trial.pose[:, :2]
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.0, alpha=0.8, zorder=6,
                    label=f"{name}: {PROFILE_NOTES[name]}" if seed == 0 else None)
            switches = np.flatnonzero(np.diff(trial.true_goal)) + 1
            ax.plot(xy[switches, 0], xy[switches, 1], "o", color=colour, ms=3, zorder=7)
    ax.legend(loc="best", fontsize=7, framealpha=0.9)
    ax.set_title(f"{world.name}: synthetic operators, seeds 0-{args.seeds - 1}", fontsize=9)
    out = args.out or f"docs/img/operators-{world.name}.png"
    save_figure(fig, out)
    print(out)


if __name__ == "__main__":
    main()
