"""Convex parts of robot collision meshes: hulls with their vertex graph, and the capsules that contain them.

A mesh link becomes one or more ``ConvexPart`` objects, each in its parent joint's frame (m):

- ``points``: the hull's vertices; ``neighbours_start`` / ``neighbours``: the hull's edge graph in CSR form, which
  lets the support function of ``convex_kernels`` climb from vertex to vertex instead of scanning them all;
- ``capsule``: a capsule that contains the hull (fitted along the principal axis, smallest volume over a few
  radii). The pair-table kernels compute its distance first; it is a lower bound of the hull's distance, so a
  pair whose capsule is farther than the exact range is never queried exactly (culling), and a robot loaded with
  ``mesh="capsules"`` uses only these capsules (conservative: never farther than the mesh).

A convex mesh is its own hull (exact distances). A non-convex mesh becomes its hull (conservative: the hull
contains the mesh), or with ``convex_parts`` the hulls of ``n`` clusters of its triangles: their union covers
the mesh surface, so the distance to an obstacle outside the mesh is never overestimated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..exceptions import InvalidInputError


@dataclass(frozen=True)
class ConvexPart:
    """A convex hull in a joint frame, its vertex graph and a capsule containing it (m)."""

    points: np.ndarray            # (V, 3) hull vertices
    neighbours_start: np.ndarray  # (V + 1,) CSR row starts into ``neighbours``
    neighbours: np.ndarray        # (E,) vertex indices (local to this part)
    a: np.ndarray                 # capsule axis end, (3,)
    b: np.ndarray                 # capsule axis end, (3,)
    radius: float                 # capsule radius
    exact: bool                   # True when the source shape was convex (the hull is the shape)


def convex_part(points: np.ndarray, exact: bool, name: str = "mesh") -> ConvexPart:
    """The convex hull of ``points`` (N, 3) with its vertex graph and a containing capsule."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or not np.all(np.isfinite(points)):
        raise InvalidInputError(f"collision shape {name!r}: no finite vertices")
    try:
        hull = ConvexHull(points)
        vertices = hull.vertices
        simplices = hull.simplices
    except (QhullError, ValueError):  # flat or degenerate: keep every distinct point, scan them all
        vertices = np.unique(points, axis=0, return_index=True)[1]
        simplices = np.zeros((0, 3), dtype=int)
    local = {int(v): k for k, v in enumerate(vertices)}
    edges: list[set[int]] = [set() for _ in vertices]
    for tri in simplices:
        for u, v in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            edges[local[int(u)]].add(local[int(v)])
            edges[local[int(v)]].add(local[int(u)])
    start = np.zeros(len(vertices) + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(e) for e in edges])
    neighbours = np.array([n for e in edges for n in sorted(e)], dtype=np.int64)
    hull_points = points[vertices].copy()
    a, b, radius = fit_capsule(hull_points)
    return ConvexPart(hull_points, start, neighbours, a, b, radius, exact)


def fit_capsule(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule (axis ends a, b and radius, m) that contains every point: along the principal axis through
    the centroid, the smallest volume over radii from the least covering one to 1.5 times it."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    centre = points.mean(axis=0)
    offsets = points - centre
    if len(points) < 2 or float(np.max(np.abs(offsets))) < 1e-12:
        return centre.copy(), centre.copy(), 0.0
    axis = np.linalg.eigh(offsets.T @ offsets)[1][:, -1]
    along = offsets @ axis
    radial = np.linalg.norm(offsets - np.outer(along, axis), axis=1)
    r_min = float(radial.max())
    best: tuple[float, np.ndarray, np.ndarray, float] | None = None
    for radius in r_min * np.linspace(1.0, 1.5, 11) + 1e-12:
        reach = np.sqrt(np.maximum(radius * radius - radial * radial, 0.0))
        s0, s1 = float(np.max(along - reach)), float(np.min(along + reach))  # axis must span [s0, s1]
        if s0 > s1:  # the caps alone do not cover: a segment from s1 to s0 does
            s0, s1 = s1, s0
        length = s1 - s0
        volume = np.pi * radius * radius * length + 4.0 / 3.0 * np.pi * radius ** 3
        if best is None or volume < best[0]:
            best = (volume, centre + s0 * axis, centre + s1 * axis, float(radius))
    assert best is not None
    _, a, b, radius = best
    # guard against rounding: grow the radius to cover every point of the segment a-b exactly
    radius = max(radius, float(np.max(_segment_distances(points, a, b))))
    return a, b, radius


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    length2 = float(ab @ ab)
    t = np.zeros(len(points)) if length2 < 1e-24 else np.clip((points - a) @ ab / length2, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def mesh_is_convex(vertices: np.ndarray, triangles: np.ndarray | None = None, tolerance: float = 1e-6) -> bool:
    """True when every mesh vertex lies on its convex hull's surface (within ``tolerance`` times its size) and,
    given the triangles, the mesh encloses the hull's volume (to 0.1 %): a prism with a notch passes the first
    test only."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    try:
        hull = ConvexHull(vertices)
    except (QhullError, ValueError):
        return True  # flat: its own hull
    size = float(np.ptp(vertices, axis=0).max())
    # signed plane distances (negative inside); a vertex on the surface has max over the facets ≈ 0
    depth = vertices @ hull.equations[:, :3].T + hull.equations[:, 3]
    if not np.all(depth.max(axis=1) > -tolerance * size):
        return False
    if triangles is None or len(triangles) == 0:
        return True
    a, b, c = (vertices[np.asarray(triangles, dtype=np.int64)[:, k]] for k in range(3))
    volume = abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)  # divergence theorem
    return volume >= (1.0 - 1e-3) * float(hull.volume)


def convex_parts(vertices: np.ndarray, triangles: np.ndarray, count: int, seed: int = 0) -> list[np.ndarray]:
    """Vertex sets of ``count`` clusters of a mesh's triangles (k-means on the triangle centroids): the hulls of
    these sets cover the mesh surface, a tighter conservative cover than one hull for a non-convex mesh."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if count < 1:
        raise InvalidInputError(f"convex decomposition: parts must be at least 1, received {count}")
    if count == 1 or len(triangles) <= count:
        return [vertices]
    centroids = vertices[triangles].mean(axis=1)
    rng = np.random.default_rng(seed)
    centres = centroids[rng.choice(len(centroids), count, replace=False)]
    for _ in range(30):
        label = np.argmin(((centroids[:, None, :] - centres[None]) ** 2).sum(axis=2), axis=1)
        moved = np.array([centroids[label == k].mean(axis=0) if np.any(label == k) else centres[k]
                          for k in range(count)])
        if np.allclose(moved, centres):
            break
        centres = moved
    return [vertices[np.unique(triangles[label == k])] for k in range(count) if np.any(label == k)]
