"""An exact reference for the geodesic fields: shortest paths over the visibility graph of the
obstacles inflated by the robot radius (rounded shapes replaced by fine circumscribed convex
polygons), inside the arena shrunk by the radius."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import shortest_path

from testbed.world import Box, Cylinder, World

EPS = 1e-7


def inflated_polygons(world: World, radius: float, arc: int = 8, circle: int = 96) -> list[np.ndarray]:
    """Counter-clockwise convex polygons (k, 2) containing each obstacle inflated by `radius`."""
    polys = []
    for o in world.obstacles:
        if isinstance(o, Box):
            hx, hy = o.size[0] / 2, o.size[1] / 2
            rho = radius / math.cos(math.pi / (4 * arc))
            pts = []
            for (cx, cy), a0 in (((hx, -hy), -90), ((hx, hy), 0), ((-hx, hy), 90), ((-hx, -hy), 180)):
                for j in range(arc):
                    t = math.radians(a0 + (j + 0.5) * 90 / arc)
                    pts.append((cx + rho * math.cos(t), cy + rho * math.sin(t)))
            pts = np.array(pts)
            c, s = math.cos(o.yaw), math.sin(o.yaw)
            polys.append(pts @ np.array([[c, s], [-s, c]]) + o.center)
        elif isinstance(o, Cylinder):
            rho = (o.radius + radius) / math.cos(math.pi / circle)
            t = (np.arange(circle) + 0.5) * 2 * math.pi / circle
            polys.append(np.c_[np.cos(t), np.sin(t)] * rho + o.center)
        else:
            raise ValueError("the reference handles boxes and cylinders only")
    return polys


def _halfplanes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward normals n (k, 2) and offsets c (k,) with n . x <= c inside."""
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.c_[edges[:, 1], -edges[:, 0]]
    normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
    return normals, np.einsum("ij,ij->i", normals, poly)


def blocked(p: np.ndarray, q: np.ndarray, polys: list[np.ndarray]) -> np.ndarray:
    """Bool (m,): segment p[i]-q[i] passes through the interior of some polygon (Cyrus-Beck)."""
    d = q - p
    out = np.zeros(len(p), dtype=bool)
    for poly in polys:
        n, c = _halfplanes(poly)
        num = (c - EPS)[None, :] - p @ n.T          # > 0: p strictly inside that half-plane
        den = d @ n.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        enter = np.where(den < 0, t, -np.inf).max(axis=1, initial=-np.inf)
        leave = np.where(den > 0, t, np.inf).min(axis=1, initial=np.inf)
        parallel_out = ((np.abs(den) <= 1e-15) & (num <= 0)).any(axis=1)
        lo, hi = np.maximum(enter, 0.0), np.minimum(leave, 1.0)
        out |= (hi - lo > 1e-9) & ~parallel_out
    return out


def _inside_any(points: np.ndarray, polys: list[np.ndarray]) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for poly in polys:
        n, c = _halfplanes(poly)
        inside |= (points @ n.T < c[None, :] - 1e-6).all(axis=1)
    return inside


def _segment_intersections(a0, a1, b0, b1) -> np.ndarray:
    """Intersection points of every segment a with every segment b."""
    da, db = a1 - a0, b1 - b0
    cross = da[:, None, 0] * db[None, :, 1] - da[:, None, 1] * db[None, :, 0]
    w = b0[None, :, :] - a0[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (w[..., 0] * db[None, :, 1] - w[..., 1] * db[None, :, 0]) / cross
        u = (w[..., 0] * da[:, None, 1] - w[..., 1] * da[:, None, 0]) / cross
    ok = (np.abs(cross) > 1e-12) & (s >= 0) & (s <= 1) & (u >= 0) & (u <= 1)
    i, _ = np.nonzero(ok)
    return a0[i] + s[ok][:, None] * da[i]


class VisibilityGraph:
    """Exact shortest obstacle-avoiding path lengths to one goal."""

    def __init__(self, world: World, radius: float, goal: tuple[float, float]):
        self.polys = inflated_polygons(world, radius)
        lo = np.array(world.arena_min) + (radius if world.walls else 0.0)
        hi = np.array(world.arena_max) - (radius if world.walls else 0.0)
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        starts = [poly for poly in self.polys]
        edges = [(poly, np.roll(poly, -1, axis=0)) for poly in starts] + [(box, np.roll(box, -1, axis=0))]
        a0 = np.vstack([e[0] for e in edges])
        a1 = np.vstack([e[1] for e in edges])
        # corners of the free space: polygon vertices and crossings of obstacle/arena boundaries
        candidates = np.vstack([*self.polys, _segment_intersections(a0, a1, a0, a1)])
        keep = (candidates >= lo - 1e-9).all(axis=1) & (candidates <= hi + 1e-9).all(axis=1)
        candidates = candidates[keep]
        candidates = candidates[~_inside_any(candidates, self.polys)]
        self.goal = np.asarray(goal, dtype=float)
        self.nodes = np.vstack([self.goal, np.unique(np.round(candidates, 9), axis=0)])
        n = len(self.nodes)
        i, j = np.triu_indices(n, 1)
        free = ~blocked(self.nodes[i], self.nodes[j], self.polys)
        weights = np.zeros((n, n))
        lengths = np.hypot(*(self.nodes[j] - self.nodes[i]).T)
        weights[i[free], j[free]] = lengths[free]
        weights = weights + weights.T
        self.dist = shortest_path(weights, method="D", directed=False, indices=0)

    def path_lengths(self, points: np.ndarray) -> np.ndarray:
        """Exact path lengths from points (m, 2) to the goal (inf where unreachable)."""
        out = np.full(len(points), np.inf)
        for k, p in enumerate(points):
            seen = ~blocked(np.repeat(p[None], len(self.nodes), axis=0), self.nodes, self.polys)
            total = np.hypot(*(self.nodes - p).T) + self.dist
            out[k] = total[seen].min() if seen.any() else np.inf
        return out
