"""Top-down pictures of a world (matplotlib, Agg backend): arena, obstacles, goals, start pose,
optionally one goal's geodesic field and routes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from testbed.files import atomic_path
from testbed.maps import WorldMaps, _footprints
from testbed.world import World

if TYPE_CHECKING:
    from matplotlib.figure import Figure

OBSTACLE_COLOUR = "#4d4d4d"
INFLATION_COLOUR = "#c9c9c9"
GOAL_COLOUR = "#d62728"
START_COLOUR = "#1f77b4"


def draw_world(world: World, maps: WorldMaps | None = None, *, field: str | None = None,
               routes: bool = False) -> Figure:
    """A matplotlib Figure of `world` seen from above; `maps` adds the inflated free-space
    boundary, `field` (a goal name) the geodesic field of that goal, `routes` the route from
    the start to every goal."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import patches
    from matplotlib.figure import Figure

    (x0, y0), (x1, y1) = world.arena_min, world.arena_max
    width = 9.0
    fig = Figure(figsize=(width, max(3.5, width * (y1 - y0) / (x1 - x0) * 0.92 + 0.9)), dpi=110)
    ax = fig.add_subplot()
    ax.set_facecolor("white")

    if maps is not None and field is not None:
        _draw_field(fig, ax, maps, field)
    if maps is not None:
        g = maps.grid
        extent = (g.origin[0], g.origin[0] + g.shape[1] * g.resolution,
                  g.origin[1], g.origin[1] + g.shape[0] * g.resolution)
        occupied = np.ma.masked_where(~g.occupied, np.ones(g.shape))
        ax.imshow(occupied, origin="lower", extent=extent, cmap=matplotlib.colors.ListedColormap([INFLATION_COLOUR]),
                  alpha=0.75 if field else 1.0, interpolation="nearest", zorder=1)

    for shape in _footprints(world):
        if shape[0] == "box":
            _, cx, cy, hx, hy, yaw = shape
            corner = np.array([cx, cy]) + _rotate(np.array([-hx, -hy]), yaw)
            ax.add_patch(patches.Rectangle(tuple(corner), 2 * hx, 2 * hy, angle=math.degrees(yaw),
                                           rotation_point="xy", color=OBSTACLE_COLOUR, zorder=3))
        else:
            _, cx, cy, r = shape
            ax.add_patch(patches.Circle((cx, cy), r, color=OBSTACLE_COLOUR, zorder=3))
    ax.add_patch(patches.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, zorder=4,
                                   lw=3.0 if world.walls else 1.0, ls="-" if world.walls else "--",
                                   edgecolor="black"))

    if maps is not None and routes:
        sx, sy, _ = world.start.pose
        for goal in world.goals:
            path = maps.route(goal, sx, sy)
            ax.plot(path[:, 0], path[:, 1], color=GOAL_COLOUR, lw=1.2, ls="--", alpha=0.8, zorder=5)

    _draw_start(ax, world, patches)
    for name, (gx, gy) in world.goals.items():
        ax.plot(gx, gy, marker="o", ms=11, mfc=GOAL_COLOUR, mec="white", mew=1.5, zorder=6)
        ax.annotate(name, (gx, gy), xytext=(7, 7), textcoords="offset points", fontsize=13,
                    fontweight="bold", color=GOAL_COLOUR, zorder=7,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))

    pad = 0.4
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if field is None:
        ax.grid(True, color="#e6e6e6", lw=0.6, zorder=0)
    ax.set_axisbelow(True)
    title = world.name + (f": geodesic distance to {field}" if field else "")
    ax.set_title(title, fontsize=13)
    fig.tight_layout()
    return fig


def _rotate(v: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _draw_start(ax, world: World, patches) -> None:
    sx, sy, yaw = world.start.pose
    jx, jy, jyaw = world.start.jitter
    if jx > 0 or jy > 0:
        ax.add_patch(patches.Rectangle((sx - jx, sy - jy), 2 * jx, 2 * jy, fill=True, alpha=0.12,
                                       color=START_COLOUR, zorder=2))
        ax.add_patch(patches.Rectangle((sx - jx, sy - jy), 2 * jx, 2 * jy, fill=False, ls=":",
                                       edgecolor=START_COLOUR, zorder=2))
    if jyaw > 0:
        ax.add_patch(patches.Wedge((sx, sy), 1.2, math.degrees(yaw - jyaw), math.degrees(yaw + jyaw),
                                   color=START_COLOUR, alpha=0.15, zorder=2))
    length = 1.2
    ax.add_patch(patches.FancyArrow(sx, sy, length * math.cos(yaw), length * math.sin(yaw), width=0.12,
                                    head_width=0.45, head_length=0.4, length_includes_head=True,
                                    facecolor=START_COLOUR, edgecolor="white", lw=0.8, zorder=6))
    ax.plot(sx, sy, marker="s", ms=8, mfc=START_COLOUR, mec="white", zorder=6)
    # the label sits behind the robot, opposite its heading
    ax.annotate("start", (sx, sy), xytext=(-22 * math.cos(yaw), -22 * math.sin(yaw)), textcoords="offset points",
                ha="center", va="center", fontsize=10, color=START_COLOUR, zorder=7,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def _draw_field(fig, ax, maps: WorldMaps, goal: str) -> None:
    f = maps.field(goal)
    g = f.grid
    extent = (g.origin[0], g.origin[0] + g.shape[1] * g.resolution,
              g.origin[1], g.origin[1] + g.shape[0] * g.resolution)
    values = np.ma.masked_where(~f.reached, f.values)
    image = ax.imshow(values, origin="lower", extent=extent, cmap="viridis_r", interpolation="bilinear", zorder=0.5)
    centres = g.centre(*np.indices(g.shape))
    step = _nice_step(float(values.max()) if values.count() else 1.0)
    levels: np.ndarray | list[float] = np.arange(step, float(values.max()) + step, step) if values.count() else []
    if len(levels):
        contours = ax.contour(centres[..., 0], centres[..., 1], values, levels=levels, colors="white",
                              linewidths=0.7, alpha=0.9, zorder=0.6)
        ax.clabel(contours, fmt="%g", fontsize=7)
    bar = fig.colorbar(image, ax=ax, shrink=0.85, pad=0.02)
    bar.set_label(f"path length to {goal} (m)")


def _nice_step(span: float) -> float:
    """A contour spacing of 1, 2 or 5 times a power of ten giving about 10 levels."""
    raw = span / 10
    base = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    return next(m * base for m in (1, 2, 5, 10) if m * base >= raw)


def save_figure(fig: Figure, out: str | Path) -> None:
    """Save a PNG atomically (temp file in the same folder, then renamed)."""
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight", pad_inches=0.1)
