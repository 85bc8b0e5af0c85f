"""Maps of a world: an inflated occupancy grid and one geodesic distance field per goal.

`maps_for(world)` builds (or loads from the cache) a `WorldMaps`:

* `grid`: `OccupancyGrid` at `resolution` (default 0.05 m): a cell is occupied when its
  centre lies within `ROBOT_RADIUS` of an obstacle or of the arena walls, or outside the arena.
* `fields`: one `GeodesicField` per goal on the navigation grid `nav` (default 0.05 m, the
  same cells as `grid`; 0.1 m builds 5x faster but errs up to 2.9 % around corners): the
  length of the shortest obstacle-avoiding path from each cell centre to the goal. It is
  computed with Dijkstra over a 32-neighbour grid graph (every move (dr, dc) with
  max(|dr|, |dc|) <= 3 and gcd 1, allowed when every cell the move crosses is free), whose
  worst-case direction error is 1.3 % (against up to 8 % for 8 neighbours).
  Cells the robot cannot stand on (inside the inflation) or cannot reach get the value of the
  nearest reachable cell plus the distance to it, so every lookup is finite.
* `path_lengths(x, y)`: O(1) bilinear lookups; `route(goal, x, y)`: a shortcut polyline
  that follows the field downhill.

The cache lives in memory and under `platformdirs.user_cache_dir("testbed")/maps` (this
honours XDG_CACHE_HOME), keyed by what the maps are made of (`maps_digest`), the map
parameters and FORMAT_VERSION. Files are written atomically; an unreadable or mismatching file is rebuilt, never fatal.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from testbed.files import atomic_path, cache_folder
from testbed.errors import InputError
from testbed.readonly import ReadOnlyDict
from testbed.world import Box, Cylinder, UrdfObstacle, World, as_world, file_sha256

# The Husky's footprint is 0.99 m x 0.67 m. The robot drives forward through gaps, so the
# inflation uses its half-width (0.335 m) plus a 0.115 m margin rather than the 0.60 m
# circumscribed radius: a 1.8 m doorway keeps a 0.9 m wide free corridor.
ROBOT_RADIUS = 0.45
DEFAULT_RESOLUTION = 0.05
DEFAULT_FIELD_RESOLUTION = 0.05
NEIGHBOUR_REACH = 3
FORMAT_VERSION = 1


# --------------------------------------------------------------------------- grids


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A bool grid over the arena, `occupied[row, col]` for the cell centred at
    (origin[0] + (col + 0.5) * resolution, origin[1] + (row + 0.5) * resolution)."""

    origin: tuple[float, float]
    resolution: float
    occupied: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return self.occupied.shape

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices of the cells containing points `xy` (..., 2); may be outside."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def centre(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        """Cell centres (..., 2) of the given cells."""
        x = self.origin[0] + (np.asarray(col) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(row) + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def free_at(self, xy: np.ndarray) -> np.ndarray:
        """Bool array: points `xy` (..., 2) lie in free cells (outside the grid is not free)."""
        row, col = self.cell_of(xy)
        rows, cols = self.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        out = np.zeros(row.shape, dtype=bool)
        out[inside] = ~self.occupied[row[inside], col[inside]]
        return out

    def is_free(self, x: float, y: float) -> bool:
        """The point (x, y) lies in a free cell."""
        return bool(self.free_at(np.array([x, y])))

    def line_of_sight(self, p: np.ndarray, q: np.ndarray) -> bool:
        """Every cell along the segment p-q (sampled at half a cell) is free."""
        p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
        d = q - p
        n = max(2, int(math.ceil(2.0 * float(np.hypot(*d)) / self.resolution)) + 1)
        t = np.linspace(0.0, 1.0, n)
        # The samples p + t (q - p) and their cells, per axis (the same arithmetic as free_at).
        col = np.floor((p[0] + t * d[0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((p[1] + t * d[1] - self.origin[1]) / self.resolution).astype(np.int64)
        rows, cols = self.shape
        if min(row[0], row[-1]) < 0 or max(row[0], row[-1]) >= rows or min(col[0], col[-1]) < 0 \
                or max(col[0], col[-1]) >= cols:
            return False
        return not self.occupied[row, col].any()


def _footprints(world: World) -> list[tuple]:
    """Obstacle footprints: ("box", cx, cy, hx, hy, yaw) or ("circle", cx, cy, r)."""
    from testbed.sim import urdf_footprints

    shapes: list[tuple] = []
    urdf = iter(urdf_footprints(world))
    for o in world.obstacles:
        if isinstance(o, Box):
            shapes.append(("box", o.center[0], o.center[1], o.size[0] / 2, o.size[1] / 2, o.yaw))
        elif isinstance(o, Cylinder):
            shapes.append(("circle", o.center[0], o.center[1], o.radius))
        else:
            shapes.append(("box", *next(urdf)))
    return shapes


def rasterise(world: World, resolution: float, radius: float = ROBOT_RADIUS,
              shapes: list[tuple] | None = None) -> OccupancyGrid:
    """The occupancy grid of `world`: cells within `radius` of an obstacle or wall are occupied."""
    amin, amax = np.array(world.arena_min), np.array(world.arena_max)
    cols, rows = np.ceil((amax - amin) / resolution - 1e-9).astype(int)
    occupied = np.zeros((rows, cols), dtype=bool)
    xs = amin[0] + (np.arange(cols) + 0.5) * resolution
    ys = amin[1] + (np.arange(rows) + 0.5) * resolution
    # cells poking out of the arena at the max edges, and the inflated walls
    margin = radius if world.walls else 0.0
    occupied |= (ys[:, None] < amin[1] + margin) | (ys[:, None] > amax[1] - margin)
    occupied |= (xs[None, :] < amin[0] + margin) | (xs[None, :] > amax[0] - margin)
    for shape in _footprints(world) if shapes is None else shapes:
        if shape[0] == "box":
            _, cx, cy, hx, hy, yaw = shape
            reach = math.hypot(hx, hy) + radius
        else:
            _, cx, cy, r = shape
            reach = r + radius
        c0, c1 = np.searchsorted(xs, [cx - reach, cx + reach])
        r0, r1 = np.searchsorted(ys, [cy - reach, cy + reach])
        if c0 >= c1 or r0 >= r1:
            continue
        dx = xs[None, c0:c1] - cx
        dy = ys[r0:r1, None] - cy
        if shape[0] == "box":
            cos, sin = math.cos(yaw), math.sin(yaw)
            qx = np.abs(cos * dx + sin * dy) - hx
            qy = np.abs(-sin * dx + cos * dy) - hy
            dist = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        else:
            dist = np.hypot(dx, dy) - r
        occupied[r0:r1, c0:c1] |= dist < radius
    return OccupancyGrid((float(amin[0]), float(amin[1])), float(resolution), occupied)


# --------------------------------------------------------------------------- geodesic fields


def _moves(reach: int = NEIGHBOUR_REACH) -> list[tuple[int, int]]:
    """Grid moves (drow, dcol) with max(|drow|, |dcol|) <= reach and gcd 1 (32 for reach 3)."""
    return [(dr, dc) for dr in range(-reach, reach + 1) for dc in range(-reach, reach + 1)
            if (dr, dc) != (0, 0) and math.gcd(dr, dc) == 1]


def _crossed(dr: int, dc: int) -> set[tuple[int, int]]:
    """Cells a straight move from cell (0, 0) to cell (dr, dc) passes through."""
    n = 32 * max(abs(dr), abs(dc))
    t = (np.arange(n) + 0.5) / n
    cells = zip(np.floor(t * dr + 0.5).astype(int), np.floor(t * dc + 0.5).astype(int))
    return set(cells) | {(0, 0), (dr, dc)}


def move_masks(free: np.ndarray, reach: int = NEIGHBOUR_REACH) -> tuple[list[tuple[int, int]], np.ndarray]:
    """The moves and, per move, the bool mask of cells from which that move stays in free cells."""
    rows, cols = free.shape
    padded = np.zeros((rows + 2 * reach, cols + 2 * reach), dtype=bool)
    padded[reach:reach + rows, reach:reach + cols] = free
    moves = _moves(reach)
    masks = np.empty((len(moves), rows, cols), dtype=bool)
    for k, (dr, dc) in enumerate(moves):
        ok = free.copy()
        for i, j in _crossed(dr, dc):
            ok &= padded[reach + i:reach + i + rows, reach + j:reach + j + cols]
        masks[k] = ok
    return moves, masks


def geodesic_values(nav: OccupancyGrid, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Path lengths (n_goals, rows, cols) from every cell centre to each goal, and the bool
    mask (n_goals, rows, cols) of free cells connected to the goal. Unreached cells get the
    value of the nearest reached cell plus the distance to it (straight-line distance to the
    goal when nothing is reached)."""
    from scipy import ndimage
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    free = ~nav.occupied
    rows, cols = free.shape
    n = rows * cols
    res = nav.resolution
    moves, masks = move_masks(free)
    src, dst, weight = [], [], []
    for (dr, dc), mask in zip(moves, masks):
        s = np.flatnonzero(mask)
        src.append(s)
        dst.append(s + dr * cols + dc)
        weight.append(np.full(s.size, res * math.hypot(dr, dc)))
    # one extra node per goal, linked to the free cells around it with their exact distances
    centres = nav.centre(*np.indices((rows, cols)))
    nearest_free = ndimage.distance_transform_edt(~free, return_distances=False, return_indices=True)
    for g, goal in enumerate(goals):
        d = np.hypot(centres[..., 0] - goal[0], centres[..., 1] - goal[1])
        link = free & (d <= 1.5 * res)
        if not link.any() and free.any():
            r, c = nav.cell_of(np.clip(goal, centres[0, 0], centres[-1, -1]))
            r, c = nearest_free[0][r, c], nearest_free[1][r, c]
            link = np.zeros_like(free)
            link[r, c] = True
        s = np.flatnonzero(link)
        src.append(np.full(s.size, n + g))
        dst.append(s)
        weight.append(d.ravel()[s])
    graph = csr_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))),
                       shape=(n + len(goals), n + len(goals)))
    dist = dijkstra(graph, directed=True, indices=np.arange(n, n + len(goals)))[:, :n]
    values = dist.reshape(len(goals), rows, cols)
    reached = np.isfinite(values)
    for g, goal in enumerate(goals):
        if not reached[g].any():
            values[g] = np.hypot(centres[..., 0] - goal[0], centres[..., 1] - goal[1])
            continue
        gap, (ri, ci) = ndimage.distance_transform_edt(~reached[g], return_indices=True)
        values[g] = values[g][ri, ci] + gap * res
    return values, reached


@dataclass(frozen=True, eq=False)
class GeodesicField:
    """Shortest obstacle-avoiding path length to one goal, sampled at the navigation grid's
    cell centres (`values[row, col]`), with `reached` marking free cells connected to it."""

    goal: str
    position: tuple[float, float]
    grid: OccupancyGrid
    values: np.ndarray
    reached: np.ndarray

    def reachable(self, x: float, y: float) -> bool:
        """The navigation cell containing (x, y) is free and connected to the goal."""
        r, c = self.grid.cell_of(np.array([x, y]))
        rows, cols = self.reached.shape
        return bool(0 <= r < rows and 0 <= c < cols and self.reached[r, c])


def _bilinear(grid: OccupancyGrid, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Interpolate stacked fields `values` (n, rows, cols) at points `xy` (..., 2) -> (..., n).
    Points beyond the outermost cell centres take the edge value plus the distance to it."""
    rows, cols = values.shape[1:]
    fx = (xy[..., 0] - grid.origin[0]) / grid.resolution - 0.5
    fy = (xy[..., 1] - grid.origin[1]) / grid.resolution - 0.5
    cx, cy = np.clip(fx, 0, cols - 1), np.clip(fy, 0, rows - 1)
    beyond = np.hypot(fx - cx, fy - cy) * grid.resolution
    c0 = np.minimum(np.floor(cx).astype(np.int64), max(cols - 2, 0))
    r0 = np.minimum(np.floor(cy).astype(np.int64), max(rows - 2, 0))
    c1, r1 = np.minimum(c0 + 1, cols - 1), np.minimum(r0 + 1, rows - 1)
    tx, ty = (cx - c0)[..., None], (cy - r0)[..., None]
    v = np.moveaxis(values, 0, -1)
    top = v[r0, c0] * (1 - tx) + v[r0, c1] * tx
    bottom = v[r1, c0] * (1 - tx) + v[r1, c1] * tx
    return top * (1 - ty) + bottom * ty + beyond[..., None]


# --------------------------------------------------------------------------- world maps


@dataclass(frozen=True, eq=False)
class WorldMaps:
    """The occupancy grid and the per-goal geodesic fields of one world."""

    world: str
    digest: str  # `maps_digest`: of what the maps are made of, shared by worlds that differ in no more
    grid: OccupancyGrid
    nav: OccupancyGrid
    values: np.ndarray
    reached: np.ndarray
    goals: Mapping[str, tuple[float, float]]

    @property
    def goal_names(self) -> list[str]:
        """The goal names, in goal order."""
        return list(self.goals)

    def check_goals(self, names: Sequence[str], positions: Mapping[str, Sequence[float]] | None = None) -> None:
        """InputError unless `names` are these maps' goals in their order (and `positions`, when
        given, theirs): every per-goal array of the maps is in that order."""
        if list(names) != self.goal_names:
            raise InputError(f"goals {', '.join(names)} are not the goals of world {self.world!r}'s maps "
                             f"({', '.join(self.goal_names)}, in this order)")
        if positions is None:
            return
        for g in names:
            if math.dist(map(float, positions[g]), self.goals[g]) > 1e-6:
                raise InputError(f"goal {g}: {list(positions[g])} is not where world {self.world!r}'s maps have it "
                                 f"({list(self.goals[g])})")

    @property
    def fields(self) -> list[GeodesicField]:
        """One field per goal, in goal order."""
        return [self.field(g) for g in self.goals]

    def field(self, goal: str) -> GeodesicField:
        """The field of one goal."""
        i = self._index(goal)
        return GeodesicField(goal, self.goals[goal], self.nav, self.values[i], self.reached[i])

    def __post_init__(self) -> None:
        # goal-last copy of the fields: one point's four neighbours are 4 contiguous vectors
        self._by_cell: np.ndarray
        object.__setattr__(self, "_by_cell", np.ascontiguousarray(np.moveaxis(self.values, 0, -1)))
        # One WorldMaps serves the simulator and every estimator (maps_for caches it): read-only,
        # so that no estimator can change what the others, or the next trials, see.
        object.__setattr__(self, "goals", ReadOnlyDict(self.goals))
        for array in (self.values, self.reached, self.grid.occupied, self.nav.occupied, self._by_cell):
            array.flags.writeable = False

    def __getstate__(self) -> dict[str, Any]:
        # the derived arrays (leading _) are made again
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def _cell(self, x: float, y: float) -> tuple[int, int, float, float, float, float]:
        """Where (x, y) falls among the cell centres (a grid of at least 2 x 2): the row and
        column of the cell's lower corner, the bilinear weights tx, ty in [0, 1] within it, and
        how far, in cells, (x, y) lies beyond the outermost centres in x and y (0 inside)."""
        nav = self.nav
        rows, cols = nav.occupied.shape
        fx = (x - nav.origin[0]) / nav.resolution - 0.5
        fy = (y - nav.origin[1]) / nav.resolution - 0.5
        cx, cy = min(max(fx, 0.0), cols - 1.0), min(max(fy, 0.0), rows - 1.0)
        c0, r0 = min(int(cx), cols - 2), min(int(cy), rows - 2)
        return r0, c0, cx - c0, cy - r0, fx - cx, fy - cy

    def path_lengths(self, x: float, y: float) -> np.ndarray:
        """Path lengths (n_goals,) from (x, y) to every goal, in goal order (scalar fast path of
        `path_lengths_at`, same values)."""
        nav = self.nav
        rows, cols = nav.occupied.shape
        if rows < 2 or cols < 2:
            return _bilinear(nav, self.values, np.array([x, y], dtype=float))
        r0, c0, tx, ty, off_x, off_y = self._cell(x, y)
        weights = np.array([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty])
        corners = self._by_cell[r0:r0 + 2, c0:c0 + 2].reshape(4, -1)
        out = weights @ corners
        if off_x or off_y:
            out += math.hypot(off_x, off_y) * nav.resolution
        return out

    def path_gradients(self, x: float, y: float) -> list[tuple[float, float]]:
        """The gradient (d/dx, d/dy) of every goal's path length at (x, y), in metres per metre
        and goal order: minus it is the direction the shortest path to the goal leaves (x, y)
        in. Bilinear like `path_lengths`; beyond the outermost cell centres it points away from
        the nearest centre. The goals are few, so this is done with Python floats (numpy's
        per-call overhead would cost more)."""
        rows, cols = self.nav.occupied.shape
        if rows < 2 or cols < 2:
            raise ValueError("path gradients need a grid of at least 2 x 2 cells")
        r0, c0, tx, ty, off_x, off_y = self._cell(x, y)
        gap = math.hypot(off_x, off_y)
        if gap > 0.0:
            return [(off_x / gap, off_y / gap)] * len(self.goals)
        res = self.nav.resolution
        (v00, v01), (v10, v11) = self._by_cell[r0:r0 + 2, c0:c0 + 2].tolist()
        sx, sy = 1.0 - tx, 1.0 - ty
        return [(((b - a) * sy + (d - c) * ty) / res, ((c - a) * sx + (d - b) * tx) / res)
                for a, b, c, d in zip(v00, v01, v10, v11)]

    def path_lengths_at(self, xy: np.ndarray) -> np.ndarray:
        """Path lengths (..., n_goals) from points `xy` (..., 2) to every goal."""
        return _bilinear(self.nav, self.values, np.asarray(xy, dtype=float))

    def path_length(self, goal: str, x: float, y: float) -> float:
        """Path length from (x, y) to `goal`."""
        return float(self.path_lengths(x, y)[self._index(goal)])

    def reachable(self, goal: str, x: float, y: float) -> bool:
        """(x, y) lies in a free navigation cell connected to `goal`."""
        return self.field(goal).reachable(x, y)

    def route(self, goal: str, x: float, y: float) -> np.ndarray:
        """An obstacle-avoiding polyline (k, 2) from (x, y) to the goal: steepest descent of the
        goal's field over the 32-neighbour moves, then shortcut wherever the (inflated)
        navigation grid has line of sight. Starts at (x, y) and ends at the goal."""
        g = self._index(goal)
        target = np.array(self.goals[goal], dtype=float)
        cells = self._descent(g, np.array([x, y], dtype=float))
        points = np.vstack([[x, y], self.nav.centre(cells[:, 0], cells[:, 1]), target])
        return _shortcut(self.nav, points)

    def _descent(self, g: int, start: np.ndarray) -> np.ndarray:
        from scipy import ndimage

        rows, cols = self.nav.shape
        reached = self.reached[g]
        if not reached.any():
            return np.empty((0, 2), dtype=np.int64)
        row, col = self.nav.cell_of(start)
        r, c = int(np.clip(row, 0, rows - 1)), int(np.clip(col, 0, cols - 1))
        if not reached[r, c]:
            idx = ndimage.distance_transform_edt(~reached, return_distances=False, return_indices=True)
            r, c = int(idx[0][r, c]), int(idx[1][r, c])
        # Steepest descent as a pointer walk in plain floats: per cell, the moves that stay in
        # free cells are the set bits of one integer; the first cheapest neighbour is taken
        # (np.argmin's tie rule), so the cells are exactly those of the per-cell numpy version.
        # (numpy's stubs give ndarray the buffer protocol only from Python 3.12 on)
        offsets, cost, bit_sets = self._walk_tables()
        bits = memoryview(bit_sets)  # type: ignore[arg-type]
        values = memoryview(np.ascontiguousarray(self.values[g]).reshape(-1))  # type: ignore[arg-type]
        gx, gy = self.goals[self.goal_names[g]]
        gx, gy = float(gx), float(gy)
        after = self._next_cells(g)
        f = r * cols + c
        path = [f]
        for _ in range(reached.size):
            nf = after.get(f)
            if nf is None:
                nf = after[f] = self._next_cell(f, values, offsets, cost, bits[f], gx, gy)
            if nf < 0:
                break
            f = nf
            path.append(f)
        cells = np.array(path, dtype=np.int64)
        return np.stack([cells // cols, cells % cols], axis=1)

    def _next_cell(self, f: int, values: memoryview, offsets: list[int], cost: list[float], ok: int,
                   gx: float, gy: float) -> int:
        """The descent's move from flat cell `f` (-1: stop there): none within 1.5 cells of the
        goal, when no move is allowed, or when the cheapest neighbour is not lower."""
        res = self.nav.resolution
        cols = self.nav.shape[1]
        near = 1.5 * res
        dx = self.nav.origin[0] + (f % cols + 0.5) * res - gx
        dy = self.nav.origin[1] + (f // cols + 0.5) * res - gy
        if (abs(dx) <= near and abs(dy) <= near and float(np.hypot(dx, dy)) <= near) or not ok:
            return -1
        best, best_total = -1, math.inf
        for k in range(len(offsets)):
            if ok >> k & 1:
                total = values[f + offsets[k]] + cost[k]
                if total < best_total or best < 0:
                    best, best_total = k, total
        nf = f + offsets[best]
        return -1 if values[nf] >= values[f] else nf

    def _next_cells(self, g: int) -> dict[int, int]:
        """Goal g's memo of descent moves, flat cell -> next flat cell (-1: stop), filled as
        routes walk (routes to one goal share most of their cells)."""
        memo = self.__dict__.setdefault("_next_memo", {})
        return memo.setdefault(g, {})

    def _walk_tables(self) -> tuple[list[int], list[float], np.ndarray]:
        """The descent's tables: flat-index offset and length of each move, and per cell the
        bit set (uint32, bit k = move k stays in free cells) of the allowed moves."""
        cached = self.__dict__.get("_walk_cache")
        if cached is None:
            moves, masks = self._moves()
            cols = self.nav.shape[1]
            step = np.array(moves)
            cost = (self.nav.resolution * np.hypot(step[:, 0], step[:, 1])).tolist()
            bits = np.zeros(masks.shape[1:], dtype=np.uint32)
            for k in range(len(moves)):
                bits |= masks[k].astype(np.uint32) << np.uint32(k)
            cached = ([dr * cols + dc for dr, dc in moves], cost, bits.reshape(-1))
            object.__setattr__(self, "_walk_cache", cached)
        return cached

    def _moves(self) -> tuple[list[tuple[int, int]], np.ndarray]:
        cached = self.__dict__.get("_move_cache")
        if cached is None:
            cached = move_masks(~self.nav.occupied)
            object.__setattr__(self, "_move_cache", cached)
        return cached

    def _index(self, goal: str) -> int:
        try:
            return self.goal_names.index(goal)
        except ValueError:
            raise InputError(f"unknown goal {goal!r} (goals are {', '.join(self.goals)})") from None


def _shortcut(grid: OccupancyGrid, points: np.ndarray) -> np.ndarray:
    """Line-of-sight shortcutting: a greedy forward pass (jump while the next point is still
    visible) thins the dense descent path, then each kept point links to the farthest later
    one it sees. A step without line of sight (a start inside the inflation) is kept as is."""
    keep = [0]
    i, last = 0, len(points) - 1
    while i < last:
        j = i + 1
        while j < last and grid.line_of_sight(points[i], points[j + 1]):
            j += 1
        keep.append(j)
        i = j
    thin = points[keep]
    out, i = [thin[0]], 0
    while i < len(thin) - 1:
        j = next((j for j in range(len(thin) - 1, i + 1, -1) if grid.line_of_sight(thin[i], thin[j])), i + 1)
        out.append(thin[j])
        i = j
    path = np.array(out)
    return path[np.r_[True, np.any(np.diff(path, axis=0) != 0, axis=1)]]


def build_maps(world: World, *, resolution: float = DEFAULT_RESOLUTION,
               field_resolution: float = DEFAULT_FIELD_RESOLUTION, radius: float = ROBOT_RADIUS) -> WorldMaps:
    """Rasterise `world` and compute its geodesic fields (no caching)."""
    shapes = _footprints(world)
    grid = rasterise(world, resolution, radius, shapes)
    nav = grid if field_resolution == resolution else rasterise(world, field_resolution, radius, shapes)
    values, reached = geodesic_values(nav, world.goal_array)
    digest = maps_digest(world, resolution, field_resolution, radius)
    return WorldMaps(world.name, digest, grid, nav, values, reached, dict(world.goals))


# --------------------------------------------------------------------------- caching

_MEMORY: dict[str, WorldMaps] = {}


def maps_digest(world: World, resolution: float, field_resolution: float, radius: float) -> str:
    """A digest of what the maps are made of (the arena, its walls, the obstacles, a URDF by its
    file's contents, the goals in their order) and the map parameters. A world's description,
    start and task are not in it, so editing them keeps the maps."""
    obstacles = [repr(("urdf", file_sha256(o.path), o.pose, o.scale)) if isinstance(o, UrdfObstacle) else repr(o)
                 for o in world.obstacles]
    params = "|".join([f"v{FORMAT_VERSION}", repr((world.arena_min, world.arena_max, world.walls)), *obstacles,
                       repr(list(world.goals.items())), repr(resolution), repr(field_resolution), repr(radius),
                       str(NEIGHBOUR_REACH)])
    return hashlib.sha256(params.encode()).hexdigest()[:16]


def cache_key(world: World, resolution: float, field_resolution: float, radius: float) -> str:
    """The maps' cache name: the world's name and `maps_digest`."""
    return f"{world.name}-{maps_digest(world, resolution, field_resolution, radius)}"


def maps_for(world: World | str | os.PathLike, *, resolution: float = DEFAULT_RESOLUTION,
             field_resolution: float = DEFAULT_FIELD_RESOLUTION, radius: float = ROBOT_RADIUS,
             use_disk: bool = True, check: bool = True) -> WorldMaps:
    """The maps of `world`, from the in-memory cache, the disk cache or built (and cached).
    With `check`, a world no trial can be driven in is refused (`check_world`). A world name or
    path is loaded first."""
    world = as_world(world)
    key = cache_key(world, resolution, field_resolution, radius)
    maps = _MEMORY.get(key)
    if maps is None:
        path = cache_folder("maps") / f"{key}.npz"
        maps = _load(path, key, world) if use_disk else None
        if maps is None:
            maps = build_maps(world, resolution=resolution, field_resolution=field_resolution, radius=radius)
            if use_disk:
                _save(path, key, maps)
        _MEMORY[key] = maps
    if check:
        check_world(world, maps, radius)
    return maps


def check_free(maps: WorldMaps, xy: Sequence[float], field: str, radius: float = ROBOT_RADIUS) -> None:
    """InputError `field: [x, y] lies inside an obstacle ...` unless (x, y) is a free cell of the
    maps' grid (inflated by the robot's `radius`)."""
    if not maps.grid.is_free(*xy):
        raise InputError(f"{field}: {list(xy)} lies inside an obstacle or within {radius:g} m (the robot's radius) "
                         "of an obstacle or wall")


def check_world(world: World, maps: WorldMaps, radius: float = ROBOT_RADIUS) -> None:
    """InputError naming the field unless the start and every goal lie in free space and every
    goal is reachable from the start: otherwise a trial drives until its time runs out."""
    start = list(world.start.pose[:2])
    check_free(maps, start, f"{world.where}: start.pose", radius)
    for goal, xy in world.goals.items():
        check_free(maps, xy, f"{world.where}: goals.{goal}", radius)
        if not maps.reachable(goal, *start):
            raise InputError(f"{world.where}: goals.{goal}: {list(xy)} is not reachable from the start {start}")


def clear_memory_cache() -> None:
    """Forget the maps built in this process (the disk cache stays)."""
    _MEMORY.clear()


def _save(path: Path, key: str, maps: WorldMaps) -> None:
    """Write the maps atomically; a cache that cannot be written is skipped silently."""
    try:
        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez_compressed(
                fh, key=np.array(key), occupied=maps.grid.occupied, nav=maps.nav.occupied,
                values=maps.values, reached=maps.reached,
                grid_geometry=np.array([*maps.grid.origin, maps.grid.resolution]),
                nav_geometry=np.array([*maps.nav.origin, maps.nav.resolution]),
            )
    except (OSError, InputError):  # not writable, or a device, pipe or socket in the way: not cached
        pass


def _load(path: Path, key: str, world: World) -> WorldMaps | None:
    """Read a cache file; None when it is missing, corrupt, for other parameters, or no
    regular file (a pipe there would block the open)."""
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:  # np.load's own handle can leak
            if str(data["key"]) != key:
                return None
            g, v = data["grid_geometry"], data["nav_geometry"]
            grid = OccupancyGrid((float(g[0]), float(g[1])), float(g[2]), data["occupied"].astype(bool))
            nav = OccupancyGrid((float(v[0]), float(v[1])), float(v[2]), data["nav"].astype(bool))
            values, reached = data["values"].astype(float), data["reached"].astype(bool)
    except Exception:  # any unreadable file (truncated zip, bad pickle-free array...) is rebuilt
        return None
    n = len(world.goals)
    if values.shape != (n, *nav.shape) or reached.shape != values.shape or not np.isfinite(values).all():
        return None
    return WorldMaps(world.name, key.rpartition("-")[2], grid, nav, values, reached, dict(world.goals))
