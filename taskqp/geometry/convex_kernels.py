"""Exact distances of robot convex hulls (mesh links) by GJK, compiled: one call per update for every pair.

The pair-table kernels first fill every row with the distance of the link's containing capsule (a lower bound
of the hull's distance); the kernels of ``hull_table`` then replace the rows of hull links within the range a
caller needs by the exact hull distance computed here. No Python runs per pair.

GJK (Gilbert–Johnson–Keerthi) finds the point of the Minkowski difference A − B closest to the origin from
support points only; here A is a hull (support: climb the hull's vertex graph from the last support vertex) and
B a point, a segment (capsule axis), a box or another hull. Radii are subtracted after: a sphere or capsule is
its core shape grown by its radius, so the signed distance stays exact while the core shapes are apart. When
the cores touch or overlap GJK gives no depth: the row keeps its capsule value (a deeper, conservative
penetration). The closest simplex point uses the Voronoi-region tests of Ericson's "Real-Time Collision
Detection" (ch. 5.1), with the origin as the query point. The helpers are inlined into ``gjk`` (numba
``inline="always"``): as separate calls, their array arguments' reference counting made ``gjk`` 4–5× slower.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel

POINT, SEGMENT, BOX, HULL = 0, 1, 2, 3
#: Hull vertex count above which supports climb the vertex graph instead of scanning.
_SCAN_LIMIT = 24
_MAX_ITERATIONS = 64
_RELATIVE_GAP = 1e-12   # stop when ‖v‖² − v·w ≤ this · ‖v‖² (distance exact to ~1e-12 relative)
_TOUCH = 1e-20          # m²: cores closer than 1e-10 m are treated as touching (no GJK depth)


@kernel(inline="always")
def _support(kind: int, geo: np.ndarray, start: int, count: int, points: np.ndarray, nb_start: np.ndarray,
             nb: np.ndarray, warm: np.ndarray, side: int, dx: float, dy: float, dz: float,
             out: np.ndarray) -> None:
    """out = the point of shape (kind, geo) farthest along (dx, dy, dz), world frame.

    POINT: geo[0:3]; SEGMENT: a = geo[0:3], u = geo[3:6]; BOX: centre geo[0:3], rotation column-major
    geo[3:12], half edges geo[12:15]; HULL: rotation column-major geo[0:9], translation geo[9:12], vertices
    points[start:start + count] in the hull's frame, ``warm[side]`` the last support vertex (updated)."""
    if kind == POINT:
        out[0], out[1], out[2] = geo[0], geo[1], geo[2]
    elif kind == SEGMENT:
        t = 1.0 if geo[3] * dx + geo[4] * dy + geo[5] * dz > 0.0 else 0.0
        out[0], out[1], out[2] = geo[0] + t * geo[3], geo[1] + t * geo[4], geo[2] + t * geo[5]
    elif kind == BOX:
        out[0], out[1], out[2] = geo[0], geo[1], geo[2]
        for k in range(3):
            c = 3 + 3 * k
            s = geo[12 + k] if geo[c] * dx + geo[c + 1] * dy + geo[c + 2] * dz > 0.0 else -geo[12 + k]
            out[0] += s * geo[c]
            out[1] += s * geo[c + 1]
            out[2] += s * geo[c + 2]
    else:
        lx = geo[0] * dx + geo[1] * dy + geo[2] * dz  # Rᵀ d
        ly = geo[3] * dx + geo[4] * dy + geo[5] * dz
        lz = geo[6] * dx + geo[7] * dy + geo[8] * dz
        if count <= _SCAN_LIMIT:
            best, best_dot = start, -math.inf
            for v in range(start, start + count):
                d = points[v, 0] * lx + points[v, 1] * ly + points[v, 2] * lz
                if d > best_dot:
                    best, best_dot = v, d
        else:  # steepest ascent on the vertex graph: a local maximum of a linear function is global
            best = warm[side]
            if best < start or best >= start + count:
                best = start
            best_dot = points[best, 0] * lx + points[best, 1] * ly + points[best, 2] * lz
            while True:
                step, step_dot = -1, best_dot
                for e in range(nb_start[best], nb_start[best + 1]):
                    n = nb[e]
                    d = points[n, 0] * lx + points[n, 1] * ly + points[n, 2] * lz
                    if d > step_dot:
                        step, step_dot = n, d
                if step < 0:
                    break
                best, best_dot = step, step_dot
            warm[side] = best
        x, y, z = points[best, 0], points[best, 1], points[best, 2]
        out[0] = geo[0] * x + geo[3] * y + geo[6] * z + geo[9]
        out[1] = geo[1] * x + geo[4] * y + geo[7] * z + geo[10]
        out[2] = geo[2] * x + geo[5] * y + geo[8] * z + geo[11]


@kernel(inline="always")
def _dot(S: np.ndarray, i: int, j: int) -> float:
    return S[0, i, 0] * S[0, j, 0] + S[0, i, 1] * S[0, j, 1] + S[0, i, 2] * S[0, j, 2]


@kernel(inline="always")
def _triangle(S: np.ndarray, a: int, b: int, c: int, keep: np.ndarray, lam: np.ndarray) -> int:
    """Closest point of triangle (S[0,a], S[0,b], S[0,c]) to the origin: the kept vertices (``keep``) and
    their barycentric weights (``lam``); returns how many are kept (Ericson 5.1.5, query point 0)."""
    aa, ab, ac, bb, bc, cc = _dot(S, a, a), _dot(S, a, b), _dot(S, a, c), _dot(S, b, b), _dot(S, b, c), _dot(S, c, c)
    d1, d2 = aa - ab, aa - ac        # (b − a)·(0 − a), (c − a)·(0 − a)
    if d1 <= 0.0 and d2 <= 0.0:
        keep[0], lam[0] = a, 1.0
        return 1
    d3, d4 = ab - bb, ab - bc        # (b − a)·(0 − b), (c − a)·(0 − b)
    if d3 >= 0.0 and d4 <= d3:
        keep[0], lam[0] = b, 1.0
        return 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
        v = d1 / (d1 - d3)
        keep[0], keep[1], lam[0], lam[1] = a, b, 1.0 - v, v
        return 2
    # (b − a)·(0 − c), (c − a)·(0 − c)
    d5, d6 = ac - bc, ac - cc
    if d6 >= 0.0 and d5 <= d6:
        keep[0], lam[0] = c, 1.0
        return 1
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        w = d2 / (d2 - d6)
        keep[0], keep[1], lam[0], lam[1] = a, c, 1.0 - w, w
        return 2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        keep[0], keep[1], lam[0], lam[1] = b, c, 1.0 - w, w
        return 2
    denom = va + vb + vc
    if denom <= 0.0:  # degenerate (collinear) triangle: the best of its edges is found by the callers' tests
        keep[0], lam[0] = a, 1.0
        return 1
    v, w = vb / denom, vc / denom
    keep[0], keep[1], keep[2], lam[0], lam[1], lam[2] = a, b, c, 1.0 - v - w, v, w
    return 3


@kernel(inline="always")
def _combine(S: np.ndarray, keep: np.ndarray, lam: np.ndarray, m: int) -> float:
    """‖Σ lam_i S[0, keep_i]‖²."""
    x = y = z = 0.0
    for i in range(m):
        x += lam[i] * S[0, keep[i], 0]
        y += lam[i] * S[0, keep[i], 1]
        z += lam[i] * S[0, keep[i], 2]
    return x * x + y * y + z * z


@kernel(inline="always")
def _outside(S: np.ndarray, a: int, b: int, c: int, d: int) -> bool:
    """True when the origin and vertex d lie on different sides of the plane (a, b, c) (or d is on it)."""
    ux, uy, uz = S[0, b, 0] - S[0, a, 0], S[0, b, 1] - S[0, a, 1], S[0, b, 2] - S[0, a, 2]
    vx, vy, vz = S[0, c, 0] - S[0, a, 0], S[0, c, 1] - S[0, a, 1], S[0, c, 2] - S[0, a, 2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    side_o = -(nx * S[0, a, 0] + ny * S[0, a, 1] + nz * S[0, a, 2])
    side_d = nx * (S[0, d, 0] - S[0, a, 0]) + ny * (S[0, d, 1] - S[0, a, 1]) + nz * (S[0, d, 2] - S[0, a, 2])
    return side_o * side_d <= 0.0


@kernel(inline="always")
def _reduce(S: np.ndarray, T: np.ndarray, n: int, lam: np.ndarray, keep: np.ndarray, trial: np.ndarray,
            trial_lam: np.ndarray) -> int:
    """Replace the simplex S[:, :n] (rows: Minkowski points, A points, B points) by its smallest face that
    holds the point closest to the origin, with barycentric weights ``lam``; returns its size (4: the origin
    is inside the tetrahedron)."""
    if n == 1:
        lam[0] = 1.0
        return 1
    if n == 2:
        d = _dot(S, 1, 1) - 2.0 * _dot(S, 0, 1) + _dot(S, 0, 0)
        t = (_dot(S, 0, 0) - _dot(S, 0, 1)) / d if d > 0.0 else 0.0
        if t <= 0.0:
            keep[0], lam[0], m = 0, 1.0, 1
        elif t >= 1.0:
            keep[0], lam[0], m = 1, 1.0, 1
        else:
            keep[0], keep[1], lam[0], lam[1], m = 0, 1, 1.0 - t, t, 2
    elif n == 3:
        m = _triangle(S, 0, 1, 2, keep, lam)
    else:
        m, best = 0, math.inf
        for f in range(4):
            if f == 0:
                a, b, c, d = 0, 1, 2, 3
            elif f == 1:
                a, b, c, d = 0, 2, 3, 1
            elif f == 2:
                a, b, c, d = 0, 3, 1, 2
            else:
                a, b, c, d = 1, 3, 2, 0
            if not _outside(S, a, b, c, d):
                continue
            k = _triangle(S, a, b, c, trial, trial_lam)
            dist = _combine(S, trial, trial_lam, k)
            if dist < best:
                best, m = dist, k
                for i in range(k):
                    keep[i], lam[i] = trial[i], trial_lam[i]
        if m == 0:
            return 4
    for i in range(m):
        for s in range(3):
            for c in range(3):
                T[s, i, c] = S[s, keep[i], c]
    for i in range(m):
        for s in range(3):
            for c in range(3):
                S[s, i, c] = T[s, i, c]
    return m


@kernel
def gjk(kind_a: int, geo_a: np.ndarray, start_a: int, count_a: int, kind_b: int, geo_b: np.ndarray, start_b: int,
        count_b: int, points: np.ndarray, nb_start: np.ndarray, nb: np.ndarray, warm: np.ndarray,
        nx: float, ny: float, nz: float, stop_above: float, work: np.ndarray, iwork: np.ndarray,
        out: np.ndarray) -> float:
    """Distance (m) between the core shapes A and B, their closest points in out[0:3] (A) and out[3:6] (B);
    −1 when they touch or overlap; −2 as soon as the distance is known to exceed ``stop_above`` (m), with that
    lower bound in out[6]. (nx, ny, nz): a guess of the direction from B to A. ``work``, ``iwork``: scratch
    from ``gjk_workspace``."""
    S = work[:36].reshape(3, 4, 3)
    T = work[36:72].reshape(3, 4, 3)
    lam = work[72:76]
    keep = iwork[:4]
    trial = iwork[4:8]
    trial_lam = work[76:80]
    sa = work[80:83]
    sb = work[83:86]
    _support(kind_a, geo_a, start_a, count_a, points, nb_start, nb, warm, 0, -nx, -ny, -nz, sa)
    _support(kind_b, geo_b, start_b, count_b, points, nb_start, nb, warm, 1, nx, ny, nz, sb)
    for c in range(3):
        S[0, 0, c], S[1, 0, c], S[2, 0, c] = sa[c] - sb[c], sa[c], sb[c]
    n = 1
    lam[0] = 1.0
    vx, vy, vz = S[0, 0, 0], S[0, 0, 1], S[0, 0, 2]
    for _ in range(_MAX_ITERATIONS):
        vv = vx * vx + vy * vy + vz * vz
        if vv < _TOUCH:
            return -1.0
        _support(kind_a, geo_a, start_a, count_a, points, nb_start, nb, warm, 0, -vx, -vy, -vz, sa)
        _support(kind_b, geo_b, start_b, count_b, points, nb_start, nb, warm, 1, vx, vy, vz, sb)
        wx, wy, wz = sa[0] - sb[0], sa[1] - sb[1], sa[2] - sb[2]
        vw = vx * wx + vy * wy + vz * wz
        if vw > 0.0 and vw * vw > stop_above * stop_above * vv:  # v·w/‖v‖ bounds the distance from below
            out[6] = vw / math.sqrt(vv)
            return -2.0
        if vv - vw <= _RELATIVE_GAP * vv:
            break
        for c in range(3):
            S[0, n, c], S[1, n, c], S[2, n, c] = sa[c] - sb[c], sa[c], sb[c]
        n = _reduce(S, T, n + 1, lam, keep, trial, trial_lam)
        if n == 4:
            return -1.0
        ux = uy = uz = 0.0
        for i in range(n):
            ux += lam[i] * S[0, i, 0]
            uy += lam[i] * S[0, i, 1]
            uz += lam[i] * S[0, i, 2]
        progress = ux * ux + uy * uy + uz * uz < vv
        vx, vy, vz = ux, uy, uz
        if not progress:  # rounding: v is as close as it gets
            break
    for c in range(6):
        out[c] = 0.0
    for i in range(n):
        for c in range(3):
            out[c] += lam[i] * S[1, i, c]
            out[3 + c] += lam[i] * S[2, i, c]
    vv = vx * vx + vy * vy + vz * vz
    return math.sqrt(vv) if vv >= _TOUCH else -1.0


def gjk_workspace() -> tuple[np.ndarray, np.ndarray]:
    """Scratch memory of ``gjk`` (floats, integers), reused across calls."""
    return np.zeros(86), np.zeros(8, dtype=np.int64)


#: Size of ``gjk``'s output array: closest points of A and B, then the lower bound of an early stop.
OUT_SIZE = 7
