"""Exact pair-table rows for robot links with convex hulls (meshes, boxes), compiled: one call per update.

Every robot shape has a capsule that contains it (``hulls.ConvexPart``); the kernels of ``pair_kernels`` and
``solid_kernels`` fill the table with the capsules' distances. ``refine_rows`` revisits the rows of the links that
also have a hull, in every section of the table (points, solids, self pairs), not yet ``done`` at this update and
whose capsule distance is below ``upto`` (m): the capsule distance is a lower bound of the hull's, so the other rows
cannot be within that range (bounding-volume culling). ``State`` asks for the range its caller needs (an influence
distance), so rows no one reads stay capsule rows (conservative); GJK stops early on pairs it proves to be beyond
``stop_above`` (their row's distance is raised to that lower bound, and they stay not done, still consistent with
every range asked so far). The rows refined get the exact hull distance by GJK (``convex_kernels.gjk``), with the
same columns: distance, unit normal from the other shape to the robot, robot point, other point, other point's
velocity. Rows whose core shapes overlap keep their capsule values (a deeper penetration than the hull's:
conservative). ``refined_critical_rows`` refines up to an influence distance and writes the critical rows of
``pair_kernels.critical_rows`` in the same call (the critical set of a mesh robot: one call per update).

A hull–point pair whose last GJK simplex was one hull vertex or an edge first tries
``convex_kernels.simplex_restart`` (one pass over a vertex's neighbours); GJK runs only when the closest point has
left that feature.

Hull data, packed once per robot by ``pack``: ``links`` (L, ``LINK_COLUMNS``) per robot shape its joint, the first
vertex of its hull in ``vertices`` and the hull's vertex count (0: no hull); ``vertices`` (V, 3, joint frames, m);
``graph`` the vertex graph in one array: ``graph[v]:graph[v + 1]`` are the positions in ``graph`` of vertex v's
neighbours (global vertex indices), so ``graph`` serves GJK as both its CSR starts and its neighbour list.
``warm`` (rows, ``convex_kernels.WARM_COLUMNS``) each row's GJK memory, kept between updates (GJK restarts from the
row's last simplex; the supports climb a step or two).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from .convex_kernels import (
    BOX,
    HULL,
    IWORK_SIZE,
    OUT_SIZE,
    POINT,
    SEGMENT,
    SIMPLEX_SHAPE,
    WORK_SIZE,
    gjk,
    simplex_restart,
)
from .pair_kernels import _perpendicular, _to_world, critical_rows

#: Columns of ``links``: the shape's joint, the first vertex of its hull, the hull's vertex count (0: none).
LINK_COLUMNS = 3


def pack(capsule_joint: np.ndarray, hull_of: np.ndarray, hull_range: np.ndarray, nb_start: np.ndarray,
         nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(links, graph) for the kernels here, from per-shape joints and hull indices (−1: none), per-hull (first
    vertex, count) and the vertex graph in CSR form (starts ``nb_start`` (V + 1,), global ``nb``)."""
    links = np.zeros((len(capsule_joint), LINK_COLUMNS), dtype=np.int64)
    links[:, 0] = capsule_joint
    has = hull_of >= 0
    links[has, 1:] = hull_range[hull_of[has]]
    graph = np.concatenate([np.asarray(nb_start, dtype=np.int64) + len(nb_start), np.asarray(nb, dtype=np.int64)])
    return links, graph


@kernel
def refine_rows(placements: np.ndarray, capsules: np.ndarray, links: np.ndarray, vertices: np.ndarray,
                graph: np.ndarray, points: np.ndarray, groups: np.ndarray, solids: np.ndarray, self_pairs: np.ndarray,
                table: np.ndarray, warm: np.ndarray, done: np.ndarray, upto: float, stop_above: float) -> None:
    """Exact hull rows below ``upto`` (m) in the whole pair table: robot shape × point group rows first (layout
    of ``pair_kernels.pair_table``), then × solid obstacle (``solid_kernels.solid_table``), then the self pairs
    (``solid_kernels.self_table``). ``capsules`` (L, ``pair_kernels.CAPSULE_COLUMNS``), ``points``/``groups`` the
    point obstacles, ``solids`` (S, ``solid_kernels.SOLID_COLUMNS``), ``self_pairs`` (P, 2) shape indices."""
    simplex = np.zeros(SIMPLEX_SHAPE)
    work = np.zeros(WORK_SIZE)
    iwork = np.zeros(IWORK_SIZE, dtype=np.int64)
    out = np.empty(OUT_SIZE)
    geo_a = np.zeros(15)
    geo_b = np.zeros(15)
    n_point_rows = links.shape[0] * groups.shape[0]
    n_solid_rows = links.shape[0] * solids.shape[0]
    if n_point_rows:
        _refine_points(placements, capsules, links, vertices, graph, points, groups, table, warm, done, upto,
                       stop_above, simplex, work, iwork, out, geo_b)
    if n_solid_rows:
        _refine_solids(placements, links, vertices, graph, solids, table, warm, done, n_point_rows, upto,
                       stop_above, simplex, work, iwork, out, geo_b)
    if self_pairs.shape[0]:
        _refine_self(placements, capsules, links, vertices, graph, self_pairs, table, warm, done,
                     n_point_rows + n_solid_rows, upto, stop_above, simplex, work, iwork, out, geo_a, geo_b)


@kernel
def refined_critical_rows(placements: np.ndarray, J: np.ndarray, support: np.ndarray, joints: np.ndarray,
                          capsules: np.ndarray, links: np.ndarray, vertices: np.ndarray, graph: np.ndarray,
                          points: np.ndarray, groups: np.ndarray, solids: np.ndarray, self_pairs: np.ndarray,
                          table: np.ndarray, warm: np.ndarray, done: np.ndarray, influence: float) -> np.ndarray:
    """``refine_rows`` up to ``influence`` (m), then ``pair_kernels.critical_rows`` of the table (its block)."""
    refine_rows(placements, capsules, links, vertices, graph, points, groups, solids, self_pairs, table, warm, done,
                influence, influence)
    return critical_rows(table, joints, support, J, influence)


@kernel(inline="always")
def _write(row: np.ndarray, d: float, out: np.ndarray, r_a: float, r_b: float) -> None:
    """Row of the cores' closest points out[0:3] (robot) and out[3:6] (other), core distance d > 0, radii."""
    for i in range(3):
        row[1 + i] = (out[i] - out[3 + i]) / d
    row[0] = d - r_a - r_b
    for i in range(3):
        row[7 + i] = out[3 + i] + r_b * row[1 + i]
        row[4 + i] = out[i] - r_a * row[1 + i]


@kernel(inline="always")
def _store(row: np.ndarray, d: float, out: np.ndarray, r_a: float, r_b: float, done: np.ndarray, r: int) -> None:
    """A GJK answer into a row: exact (done), beyond the range (the lower bound, not done: a larger range
    refines it) or overlapping cores (the capsule row stays, done)."""
    if d == -2.0:
        row[0] = max(row[0], out[6] - r_a - r_b)
    else:
        if d >= 0.0:
            _write(row, d, out, r_a, r_b)
        done[r] = 1
    _held = row.size + out.size + done.size  # convex_kernels, _HELD


@kernel(inline="always")
def _refine_points(placements: np.ndarray, capsules: np.ndarray, links: np.ndarray, vertices: np.ndarray,
                   graph: np.ndarray, points: np.ndarray, groups: np.ndarray, table: np.ndarray, warm: np.ndarray,
                   done: np.ndarray, upto: float, stop_above: float, simplex: np.ndarray, work: np.ndarray,
                   iwork: np.ndarray, out: np.ndarray, geo_b: np.ndarray) -> None:
    """Hull shape × point group rows (table rows 0 .. L·G − 1): per group the point with the smallest exact
    distance, skipping points whose capsule distance already exceeds the best found."""
    n_groups = groups.shape[0]
    for link in range(links.shape[0]):
        start, count = links[link, 1], links[link, 2]
        if count == 0:
            continue
        placement = placements[links[link, 0]]
        ax, ay, az = _to_world(placement, capsules[link], 0)
        bx, by, bz = _to_world(placement, capsules[link], 3)
        ux, uy, uz = bx - ax, by - ay, bz - az
        radius, inv_len2 = capsules[link, 6], capsules[link, 7]
        for g in range(n_groups):
            r = link * n_groups + g
            if done[r] or not table[r, 0] < upto:
                continue
            row, memory = table[r], warm[r]
            best, bound = math.inf, math.inf
            for p in range(groups[g, 0], groups[g, 0] + groups[g, 1]):
                t = ((points[p, 0] - ax) * ux + (points[p, 1] - ay) * uy + (points[p, 2] - az) * uz) * inv_len2
                t = min(max(t, 0.0), 1.0)
                ex, ey, ez = ax + t * ux - points[p, 0], ay + t * uy - points[p, 1], az + t * uz - points[p, 2]
                norm = math.sqrt(ex * ex + ey * ey + ez * ez)
                r_p = points[p, 3]
                if norm - radius - r_p >= best:  # its capsule is already farther: so is its hull
                    continue
                d = simplex_restart(placement, start, count, vertices, graph, graph, memory, points[p, 0],
                                   points[p, 1], points[p, 2], out)
                if d < 0.0:
                    geo_b[0], geo_b[1], geo_b[2] = points[p, 0], points[p, 1], points[p, 2]
                    s = norm if norm > 1e-12 else 1.0
                    d = gjk(HULL, placement, start, count, POINT, geo_b, 0, 0, vertices, graph, graph, memory,
                            ex / s, ey / s, ez / s, min(best, stop_above) + r_p, simplex, work, iwork, out)
                if d == -2.0:  # farther than the best point or the range asked for
                    bound = min(bound, out[6] - r_p)
                    continue
                if d >= 0.0:
                    if d - r_p < best:
                        best = d - r_p
                        _write(row, d, out, 0.0, r_p)
                elif norm - radius - r_p < best:  # the point is inside the hull: the capsule's (deeper) row
                    best = norm - radius - r_p
                    if norm > 1e-12:
                        row[1], row[2], row[3] = ex / norm, ey / norm, ez / norm
                    else:
                        _perpendicular(ux, uy, uz, row)
                    row[0] = best
                    for i in range(3):
                        row[7 + i] = points[p, i] + r_p * row[1 + i]
                        row[4 + i] = row[7 + i] + best * row[1 + i]
                else:
                    continue
                for i in range(3):
                    row[10 + i] = points[p, 4 + i]
            if best < math.inf:
                done[r] = 1
            else:  # every point beyond the range: a lower bound, refined if a larger range is asked for
                table[r, 0] = max(table[r, 0], bound)


@kernel(inline="always")
def _refine_solids(placements: np.ndarray, links: np.ndarray, vertices: np.ndarray, graph: np.ndarray,
                   solids: np.ndarray, table: np.ndarray, warm: np.ndarray, done: np.ndarray, first_row: int,
                   upto: float, stop_above: float, simplex: np.ndarray, work: np.ndarray, iwork: np.ndarray,
                   out: np.ndarray, geo_b: np.ndarray) -> None:
    """Hull shape × solid obstacle rows (from ``first_row``; capsule or box obstacles)."""
    n_solids = solids.shape[0]
    for link in range(links.shape[0]):
        start, count = links[link, 1], links[link, 2]
        if count == 0:
            continue
        placement = placements[links[link, 0]]
        for k in range(n_solids):
            r = first_row + link * n_solids + k
            if done[r] or not table[r, 0] < upto:
                continue
            row = table[r]
            if solids[k, 0] == 0.0:  # capsule obstacle: its axis along local z, then the radius
                half, r_b, kind = solids[k, 13], solids[k, 14], SEGMENT
                for i in range(3):
                    geo_b[3 + i] = 2.0 * half * solids[k, 10 + i]
                    geo_b[i] = solids[k, 1 + i] - 0.5 * geo_b[3 + i]
            else:
                r_b, kind = 0.0, BOX
                for i in range(15):
                    geo_b[i] = solids[k, 1 + i]
            d = gjk(HULL, placement, start, count, kind, geo_b, 0, 0, vertices, graph, graph, warm[r], row[1],
                    row[2], row[3], stop_above + r_b, simplex, work, iwork, out)
            _store(row, d, out, 0.0, r_b, done, r)


@kernel(inline="always")
def _refine_self(placements: np.ndarray, capsules: np.ndarray, links: np.ndarray, vertices: np.ndarray,
                 graph: np.ndarray, self_pairs: np.ndarray, table: np.ndarray, warm: np.ndarray, done: np.ndarray,
                 first_row: int, upto: float, stop_above: float, simplex: np.ndarray, work: np.ndarray,
                 iwork: np.ndarray, out: np.ndarray, geo_a: np.ndarray, geo_b: np.ndarray) -> None:
    """Self-collision rows (from ``first_row``) where either shape has a hull: hull or capsule axis against hull
    or capsule axis, radii subtracted after."""
    for k in range(self_pairs.shape[0]):
        i, j = self_pairs[k, 0], self_pairs[k, 1]
        r = first_row + k
        if done[r] or (links[i, 2] == 0 and links[j, 2] == 0) or not table[r, 0] < upto:
            continue
        row = table[r]
        kind_a, r_a, sa, ca = _core(placements[links[i, 0]], capsules[i], links[i, 1], links[i, 2], geo_a)
        kind_b, r_b, sb, cb = _core(placements[links[j, 0]], capsules[j], links[j, 1], links[j, 2], geo_b)
        d = gjk(kind_a, geo_a, sa, ca, kind_b, geo_b, sb, cb, vertices, graph, graph, warm[r], row[1], row[2],
                row[3], stop_above + r_a + r_b, simplex, work, iwork, out)
        _store(row, d, out, r_a, r_b, done, r)


@kernel(inline="always")
def _core(placement: np.ndarray, capsule: np.ndarray, start: int, count: int,
          geo: np.ndarray) -> tuple[int, float, int, int]:
    """A robot shape's GJK core: its hull (kind, 0 radius, vertex range; count > 0) or its capsule axis and
    radius."""
    if count > 0:
        for i in range(12):
            geo[i] = placement[i]
        return HULL, 0.0, start, count
    ax, ay, az = _to_world(placement, capsule, 0)
    bx, by, bz = _to_world(placement, capsule, 3)
    geo[0], geo[1], geo[2], geo[3], geo[4], geo[5] = ax, ay, az, bx - ax, by - ay, bz - az
    return (SEGMENT if capsule[7] > 0.0 else POINT), capsule[6], 0, 0
