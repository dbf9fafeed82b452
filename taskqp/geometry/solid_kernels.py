"""Compiled kernels of ``State`` for solid shapes: robot capsule – capsule and robot capsule – box distances.

They fill rows of the same pair table as ``pair_kernels.pair_table`` (distance, normal from the other shape to
the robot, robot point, other point, other point's velocity), so the critical set, the collision rows and the
avoidance task treat every pair alike (eq. 9–14):

- ``solid_table``: each robot capsule against each capsule or box obstacle (``SOLID_COLUMNS`` per obstacle);
- ``self_table``: pairs of robot capsules (self-collision, e.g. between the two arms of dual_lwr).

Capsule–capsule: the closest points of the two axes (segments), minus both radii. Capsule–box: the signed
distance of the box is convex, so along the capsule's axis it is a convex function of the axis parameter,
minimised by golden-section search to below 1e-15 of the axis; the radius is subtracted after. Distances are
signed (negative inside), in m.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from .pair_kernels import _perpendicular, _to_world

#: Columns of a solid obstacle: kind (CAPSULE or BOX), centre (3), rotation column-major (9), then for a
#: capsule (half length, radius, 0) and for a box its half edge lengths (3), velocity (3, m/s).
SOLID_COLUMNS = 19
CAPSULE, BOX = 0.0, 1.0
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)
_SEARCH_STEPS = 80  # 0.618^80 ≈ 2e-17: the axis parameter to machine precision


@kernel
def _world_axis(placement: np.ndarray, capsule: np.ndarray, a: np.ndarray, u: np.ndarray) -> None:
    """A robot capsule's axis in the world: a = first end, u = second end − first end (m)."""
    a[0], a[1], a[2] = _to_world(placement, capsule, 0)
    bx, by, bz = _to_world(placement, capsule, 3)
    u[0], u[1], u[2] = bx - a[0], by - a[1], bz - a[2]


@kernel
def _segment_parameters(a1: np.ndarray, u1: np.ndarray, a2: np.ndarray, u2: np.ndarray) -> tuple[float, float]:
    """(s, t) in [0, 1]² minimising |a1 + s u1 − (a2 + t u2)| (either segment may be a point)."""
    ww = u1[0] * u1[0] + u1[1] * u1[1] + u1[2] * u1[2]
    vv = u2[0] * u2[0] + u2[1] * u2[1] + u2[2] * u2[2]
    uv = u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2]
    d = a1 - a2
    ud = u1[0] * d[0] + u1[1] * d[1] + u1[2] * d[2]
    vd = u2[0] * d[0] + u2[1] * d[1] + u2[2] * d[2]
    tiny = 1e-24
    if ww < tiny and vv < tiny:
        return 0.0, 0.0
    if ww < tiny:  # the first is a point: project it on the second
        return 0.0, min(max(vd / vv, 0.0), 1.0)
    if vv < tiny:
        return min(max(-ud / ww, 0.0), 1.0), 0.0
    det = ww * vv - uv * uv  # >= 0; 0 for parallel axes
    s = min(max((uv * vd - vv * ud) / det, 0.0), 1.0) if det > 1e-14 * ww * vv else 0.0
    t = (uv * s + vd) / vv  # the best t for this s, then clamp and correct s once
    if t < 0.0:
        t = 0.0
        s = min(max(-ud / ww, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((uv - ud) / ww, 0.0), 1.0)
    return s, t


@kernel(inline="always")
def _box_local(p: np.ndarray, solid: np.ndarray) -> tuple[float, float, float]:
    """Rᵀ (p − c): world point p in the frame of the box ``solid`` (R column-major in solid[4:13])."""
    dx, dy, dz = p[0] - solid[1], p[1] - solid[2], p[2] - solid[3]
    return (solid[4] * dx + solid[5] * dy + solid[6] * dz, solid[7] * dx + solid[8] * dy + solid[9] * dz,
            solid[10] * dx + solid[11] * dy + solid[12] * dz)


@kernel
def _box_signed_distance(p: np.ndarray, solid: np.ndarray) -> float:
    """Signed distance (m) from world point p to the box ``solid`` (negative inside); no allocation, for the
    line search."""
    lx, ly, lz = _box_local(p, solid)
    gx, gy, gz = abs(lx) - solid[13], abs(ly) - solid[14], abs(lz) - solid[15]  # |local| − half edges
    if gx > 0.0 or gy > 0.0 or gz > 0.0:
        ox, oy, oz = max(gx, 0.0), max(gy, 0.0), max(gz, 0.0)
        return math.sqrt(ox * ox + oy * oy + oz * oz)
    return max(gx, gy, gz)


@kernel
def _box_distance(p: np.ndarray, solid: np.ndarray, closest: np.ndarray, normal: np.ndarray) -> float:
    """Signed distance (m) from world point p to the box ``solid``; its closest surface point and the unit
    normal from the box towards p (outward through the nearest face when p is inside)."""
    dist = _box_signed_distance(p, solid)
    lx, ly, lz = _box_local(p, solid)
    local = (lx, ly, lz)
    c_local = np.empty(3)
    n_local = np.zeros(3)
    if dist > 0.0:  # outside: the clamped point, the normal along p minus it
        for i in range(3):
            h = solid[13 + i]
            c_local[i] = min(max(local[i], -h), h)
            n_local[i] = (local[i] - c_local[i]) / dist
    else:  # inside or on the surface: through the nearest face
        k, gap = 0, -math.inf
        for i in range(3):
            if abs(local[i]) - solid[13 + i] > gap:
                k, gap = i, abs(local[i]) - solid[13 + i]
        sign = 1.0 if local[k] >= 0.0 else -1.0
        for i in range(3):
            c_local[i] = local[i]
        c_local[k] = sign * solid[13 + k]
        n_local[k] = sign
    for i in range(3):
        closest[i] = solid[1 + i] + solid[4 + i] * c_local[0] + solid[7 + i] * c_local[1] + solid[10 + i] * c_local[2]
        normal[i] = solid[4 + i] * n_local[0] + solid[7 + i] * n_local[1] + solid[10 + i] * n_local[2]
    return dist


@kernel
def _capsule_box(a: np.ndarray, u: np.ndarray, solid: np.ndarray, point: np.ndarray, closest: np.ndarray,
                 normal: np.ndarray) -> float:
    """Signed distance from the segment a + t u, t ∈ [0, 1], to a box: the minimum over t (convex) by
    golden-section search; ``point`` gets the segment's closest point, ``closest`` / ``normal`` the box's."""
    lo, hi = 0.0, 1.0
    x1 = hi - _GOLDEN * (hi - lo)
    x2 = lo + _GOLDEN * (hi - lo)
    for i in range(3):
        point[i] = a[i] + x1 * u[i]
    f1 = _box_signed_distance(point, solid)
    for i in range(3):
        point[i] = a[i] + x2 * u[i]
    f2 = _box_signed_distance(point, solid)
    for _ in range(_SEARCH_STEPS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _GOLDEN * (hi - lo)
            for i in range(3):
                point[i] = a[i] + x1 * u[i]
            f1 = _box_signed_distance(point, solid)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _GOLDEN * (hi - lo)
            for i in range(3):
                point[i] = a[i] + x2 * u[i]
            f2 = _box_signed_distance(point, solid)
    best_t, best_f = 0.5 * (lo + hi), min(f1, f2)
    for end in (0.0, 1.0):  # the minimum may sit on an end of the axis
        for i in range(3):
            point[i] = a[i] + end * u[i]
        f = _box_signed_distance(point, solid)
        if f < best_f:
            best_t, best_f = end, f
    for i in range(3):
        point[i] = a[i] + best_t * u[i]
    return _box_distance(point, solid, closest, normal)


@kernel
def _capsule_row(a1: np.ndarray, u1: np.ndarray, r1: float, a2: np.ndarray, u2: np.ndarray, r2: float,
                 row: np.ndarray) -> None:
    """Table row of two capsules (axis a + t u, radius r): the first is the robot's."""
    s, t = _segment_parameters(a1, u1, a2, u2)
    norm = 0.0
    for i in range(3):
        row[4 + i] = a1[i] + s * u1[i]  # the robot's axis point
        row[7 + i] = a2[i] + t * u2[i]  # the other axis point
        row[1 + i] = row[4 + i] - row[7 + i]
        norm += row[1 + i] * row[1 + i]
    norm = math.sqrt(norm)
    if norm > 1e-12:
        for i in range(3):
            row[1 + i] /= norm
    else:  # the axes meet: perpendicular to both (or to the robot's axis when they are parallel)
        cx, cy, cz = u1[1] * u2[2] - u1[2] * u2[1], u1[2] * u2[0] - u1[0] * u2[2], u1[0] * u2[1] - u1[1] * u2[0]
        c = math.sqrt(cx * cx + cy * cy + cz * cz)
        if c > 1e-12:
            row[1], row[2], row[3] = cx / c, cy / c, cz / c
        else:
            _perpendicular(u1[0], u1[1], u1[2], row)
    d = norm - r1 - r2
    row[0] = d
    for i in range(3):
        row[7 + i] += r2 * row[1 + i]
        row[4 + i] = row[7 + i] + d * row[1 + i]


@kernel
def solid_table(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, solids: np.ndarray,
                table: np.ndarray) -> None:
    """Fill ``table`` (L·S rows, capsule-major) with every robot capsule – solid obstacle pair (m, m/s).

    ``placements`` (njoints, 12) world joint placements; ``capsules`` (L, CAPSULE_COLUMNS) in joint frames;
    ``solids`` (S, SOLID_COLUMNS) in world coordinates.
    """
    n_solids = solids.shape[0]
    a = np.empty(3)
    u = np.empty(3)
    a2 = np.empty(3)
    u2 = np.empty(3)
    point = np.empty(3)
    closest = np.empty(3)
    normal = np.empty(3)
    for link in range(capsules.shape[0]):
        _world_axis(placements[capsule_joint[link]], capsules[link], a, u)
        radius = capsules[link, 6]
        for k in range(n_solids):
            solid = solids[k]
            row = table[link * n_solids + k]
            if solid[0] == CAPSULE:
                half = solid[13]
                for i in range(3):  # the axis is the local z axis: column 2 of the rotation
                    u2[i] = 2.0 * half * solid[10 + i]
                    a2[i] = solid[1 + i] - 0.5 * u2[i]
                _capsule_row(a, u, radius, a2, u2, solid[14], row)
            else:
                d = _capsule_box(a, u, solid, point, closest, normal)
                row[0] = d - radius
                for i in range(3):
                    row[1 + i] = normal[i]
                    row[7 + i] = closest[i]
                    row[4 + i] = closest[i] + row[0] * normal[i]
            for i in range(3):
                row[10 + i] = solid[16 + i]


@kernel
def self_table(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, pairs: np.ndarray,
               table: np.ndarray) -> None:
    """Fill ``table`` with one row per pair of robot capsules (``pairs`` (P, 2) capsule indices): the first
    is the robot point, the second plays the obstacle (its velocity column is 0: its motion enters through
    its joint in the critical rows)."""
    a1 = np.empty(3)
    u1 = np.empty(3)
    a2 = np.empty(3)
    u2 = np.empty(3)
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        _world_axis(placements[capsule_joint[i]], capsules[i], a1, u1)
        _world_axis(placements[capsule_joint[j]], capsules[j], a2, u2)
        row = table[k]
        _capsule_row(a1, u1, capsules[i, 6], a2, u2, capsules[j, 6], row)
        row[10] = row[11] = row[12] = 0.0
