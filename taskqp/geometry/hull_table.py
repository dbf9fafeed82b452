"""Exact pair-table rows for robot links with convex hulls (meshes, boxes), compiled: one call per table section.

Every robot shape has a capsule that contains it (``hulls.ConvexPart``); the kernels of ``pair_kernels`` and
``solid_kernels`` fill the table with the capsules' distances. The three kernels here revisit the rows of the
links that also have a hull (``capsule_hull[link] >= 0``), not yet ``done`` at this update, and whose capsule
distance is below ``upto`` (m): the capsule distance is a lower bound of the hull's, so the other rows cannot be
within that range (bounding-volume culling). ``State`` asks for the range its caller needs (an influence
distance), so rows no one reads stay capsule rows (conservative); GJK stops early on pairs it proves to be
beyond ``stop_above`` (their row's distance is raised to that lower bound, and they stay not done, still
consistent with every range asked so far). The rows refined get the exact hull distance
by GJK (``convex_kernels.gjk``), with the same columns: distance, unit normal from the other shape to the robot,
robot point, other point, other point's velocity.
Rows whose core shapes overlap keep their capsule values (a deeper penetration than the hull's: conservative).

Hull data: ``hull_range`` (H, 2) first vertex and count in ``hull_points`` (V, 3, joint frames, m), the vertex
graph in ``nb_start`` (V + 1) / ``nb`` (global vertex indices); ``warm`` (rows, ``convex_kernels.WARM_COLUMNS``)
each row's GJK memory, kept between updates (GJK restarts from the row's last simplex; the supports climb a step
or two).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from .convex_kernels import BOX, HULL, IWORK_SIZE, OUT_SIZE, POINT, SEGMENT, SIMPLEX_SHAPE, WORK_SIZE, gjk
from .pair_kernels import _perpendicular, _to_world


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
        return
    if d >= 0.0:
        _write(row, d, out, r_a, r_b)
    done[r] = 1


@kernel
def refine_points(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, capsule_hull: np.ndarray,
                  hull_range: np.ndarray, hull_points: np.ndarray, nb_start: np.ndarray, nb: np.ndarray,
                  points: np.ndarray, groups: np.ndarray, table: np.ndarray, warm: np.ndarray, done: np.ndarray,
                  upto: float, stop_above: float) -> None:
    """Hull link × point group rows (layout of ``pair_kernels.pair_table``): per group the point with the
    smallest exact distance, skipping points whose capsule distance already exceeds the best found."""
    n_groups = groups.shape[0]
    simplex = np.zeros(SIMPLEX_SHAPE)
    work = np.zeros(WORK_SIZE)
    iwork = np.zeros(IWORK_SIZE, dtype=np.int64)
    out = np.empty(OUT_SIZE)
    geo_b = np.zeros(15)
    for link in range(capsules.shape[0]):
        h = capsule_hull[link]
        if h < 0:
            continue
        placement = placements[capsule_joint[link]]
        ax, ay, az = _to_world(placement, capsules[link], 0)
        bx, by, bz = _to_world(placement, capsules[link], 3)
        ux, uy, uz = bx - ax, by - ay, bz - az
        radius, inv_len2 = capsules[link, 6], capsules[link, 7]
        start, count = hull_range[h, 0], hull_range[h, 1]
        for g in range(n_groups):
            r = link * n_groups + g
            row = table[r]
            if done[r] or not row[0] < upto:
                continue
            best, bound = math.inf, math.inf
            for p in range(groups[g, 0], groups[g, 0] + groups[g, 1]):
                t = ((points[p, 0] - ax) * ux + (points[p, 1] - ay) * uy + (points[p, 2] - az) * uz) * inv_len2
                t = min(max(t, 0.0), 1.0)
                ex, ey, ez = ax + t * ux - points[p, 0], ay + t * uy - points[p, 1], az + t * uz - points[p, 2]
                norm = math.sqrt(ex * ex + ey * ey + ez * ez)
                r_p = points[p, 3]
                if norm - radius - r_p >= best:  # its capsule is already farther: so is its hull
                    continue
                geo_b[0], geo_b[1], geo_b[2] = points[p, 0], points[p, 1], points[p, 2]
                s = norm if norm > 1e-12 else 1.0
                d = gjk(HULL, placement, start, count, POINT, geo_b, 0, 0, hull_points, nb_start, nb, warm[r],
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
                row[0] = max(row[0], bound)


@kernel
def refine_solids(placements: np.ndarray, capsule_joint: np.ndarray, capsule_hull: np.ndarray,
                  hull_range: np.ndarray, hull_points: np.ndarray, nb_start: np.ndarray, nb: np.ndarray,
                  solids: np.ndarray, table: np.ndarray, warm: np.ndarray, done: np.ndarray, upto: float,
                  stop_above: float) -> None:
    """Hull link × solid obstacle rows (layout of ``solid_kernels.solid_table``; capsule or box obstacles)."""
    n_solids = solids.shape[0]
    simplex = np.zeros(SIMPLEX_SHAPE)
    work = np.zeros(WORK_SIZE)
    iwork = np.zeros(IWORK_SIZE, dtype=np.int64)
    out = np.empty(OUT_SIZE)
    geo_b = np.zeros(15)
    for link in range(capsule_hull.shape[0]):
        h = capsule_hull[link]
        if h < 0:
            continue
        placement = placements[capsule_joint[link]]
        for k in range(n_solids):
            r = link * n_solids + k
            row = table[r]
            if done[r] or not row[0] < upto:
                continue
            solid = solids[k]
            if solid[0] == 0.0:  # capsule obstacle: its axis along local z, then the radius
                half, r_b, kind = solid[13], solid[14], SEGMENT
                for i in range(3):
                    geo_b[3 + i] = 2.0 * half * solid[10 + i]
                    geo_b[i] = solid[1 + i] - 0.5 * geo_b[3 + i]
            else:
                r_b, kind = 0.0, BOX
                for i in range(15):
                    geo_b[i] = solid[1 + i]
            d = gjk(HULL, placement, hull_range[h, 0], hull_range[h, 1], kind, geo_b, 0, 0, hull_points, nb_start,
                    nb, warm[r], row[1], row[2], row[3], stop_above + r_b, simplex, work, iwork, out)
            _store(row, d, out, 0.0, r_b, done, r)


@kernel
def refine_self(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, capsule_hull: np.ndarray,
                hull_range: np.ndarray, hull_points: np.ndarray, nb_start: np.ndarray, nb: np.ndarray,
                pairs: np.ndarray, table: np.ndarray, warm: np.ndarray, done: np.ndarray, upto: float,
                stop_above: float) -> None:
    """Self-collision rows (layout of ``solid_kernels.self_table``) where either shape has a hull: hull or
    capsule axis against hull or capsule axis, radii subtracted after."""
    simplex = np.zeros(SIMPLEX_SHAPE)
    work = np.zeros(WORK_SIZE)
    iwork = np.zeros(IWORK_SIZE, dtype=np.int64)
    out = np.empty(OUT_SIZE)
    geo_a = np.zeros(15)
    geo_b = np.zeros(15)
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        hi, hj = capsule_hull[i], capsule_hull[j]
        row = table[k]
        if done[k] or (hi < 0 and hj < 0) or not row[0] < upto:
            continue
        kind_a, r_a, sa, ca = _core(placements[capsule_joint[i]], capsules[i], hi, hull_range, geo_a)
        kind_b, r_b, sb, cb = _core(placements[capsule_joint[j]], capsules[j], hj, hull_range, geo_b)
        d = gjk(kind_a, geo_a, sa, ca, kind_b, geo_b, sb, cb, hull_points, nb_start, nb, warm[k], row[1], row[2],
                row[3], stop_above + r_a + r_b, simplex, work, iwork, out)
        _store(row, d, out, r_a, r_b, done, k)


@kernel(inline="always")
def _core(placement: np.ndarray, capsule: np.ndarray, hull: int, hull_range: np.ndarray,
          geo: np.ndarray) -> tuple[int, float, int, int]:
    """A robot shape's GJK core: its hull (kind, 0 radius, vertex range) or its capsule axis and radius."""
    if hull >= 0:
        for i in range(12):
            geo[i] = placement[i]
        return HULL, 0.0, hull_range[hull, 0], hull_range[hull, 1]
    ax, ay, az = _to_world(placement, capsule, 0)
    bx, by, bz = _to_world(placement, capsule, 3)
    geo[0], geo[1], geo[2], geo[3], geo[4], geo[5] = ax, ay, az, bx - ax, by - ay, bz - az
    return (SEGMENT if capsule[7] > 0.0 else POINT), capsule[6], 0, 0
