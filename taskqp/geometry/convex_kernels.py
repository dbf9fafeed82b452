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
Detection" (ch. 5.1), with the origin as the query point. Each pair keeps its final simplex (as support ids)
between calls, and GJK restarts from it at the new poses: at control rate the closest features rarely change,
so most queries end after one support evaluation. The helpers are inlined into ``gjk`` (numba
``inline="always"``): as separate calls, their array arguments' reference counting made ``gjk`` 4–5× slower;
``gjk`` itself is inlined into the kernels that call it per pair (``hull_table``): called, its nine array
arguments took 350 ns of a warm hull–sphere query, inlined 190 ns (this 2-core machine).

_HELD: every inlined helper here reads each of its array arguments once more at its one exit (``_held = a.size
+ ...``). Inlining binds the caller's arrays to new names, each holding a reference; numba drops a reference
after its name's last use, and when that last use sits in a branch the drop is duplicated into every branch,
which its reference-count pruning cannot match with the taking: every call then pays an atomic increment and
decrement per array (about 25 ns for a helper with six arrays, measured here, against 1 ns with the final read).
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
#: A pair's GJK memory (``warm``): the last support vertex of A and of B (where the climbs start), then the size
#: of the last final simplex and its support ids on A (3) and on B (3).
WARM_COLUMNS = 9
_SIMPLEX = 2


# Scratch layout (``gjk_workspace``): ``simplex`` (6, 4, 3) rows 0–2 the simplex (Minkowski, A and B points), rows
# 3–5 a copy used while reducing it; ``work``: weights [0:4], trial weights [4:8], support points of A [8:11] and
# B [11:14]; ``iwork``: kept vertices [0:4], trial vertices [4:8], support ids of A [8:12] and B [12:16], copy
# [16:24]. The kernels index these parameters with offsets and make no views: numba counts the references of
# every view along every exit path, which cost more than the arithmetic of a GJK iteration.
_LAM, _TRIAL_LAM, _SA, _SB = 0, 4, 8, 11
_KEEP, _TRIAL, _IDS = 0, 4, 8


@kernel(inline="always")
def _support(kind: int, geo: np.ndarray, start: int, count: int, points: np.ndarray, nb_start: np.ndarray,
             nb: np.ndarray, warm: np.ndarray, side: int, dx: float, dy: float, dz: float, work: np.ndarray,
             o: int) -> int:
    """work[o:o + 3] = the point of shape (kind, geo) farthest along (dx, dy, dz), world frame; returns its id
    (see ``_vertex``).

    POINT: geo[0:3]; SEGMENT: a = geo[0:3], u = geo[3:6]; BOX: centre geo[0:3], rotation column-major
    geo[3:12], half edges geo[12:15]; HULL: rotation column-major geo[0:9], translation geo[9:12], vertices
    points[start:start + count] in the hull's frame, ``warm[side]`` the last support vertex (updated)."""
    best = 0
    if kind == POINT:
        work[o], work[o + 1], work[o + 2] = geo[0], geo[1], geo[2]
    elif kind == SEGMENT:
        best = 1 if geo[3] * dx + geo[4] * dy + geo[5] * dz > 0.0 else 0
        work[o], work[o + 1], work[o + 2] = geo[0] + best * geo[3], geo[1] + best * geo[4], geo[2] + best * geo[5]
    elif kind == BOX:
        x, y, z = geo[0], geo[1], geo[2]
        for k in range(3):
            c = 3 + 3 * k
            s = -geo[12 + k]
            if geo[c] * dx + geo[c + 1] * dy + geo[c + 2] * dz > 0.0:
                s = geo[12 + k]
                best += 1 << k
            x += s * geo[c]
            y += s * geo[c + 1]
            z += s * geo[c + 2]
        work[o], work[o + 1], work[o + 2] = x, y, z
    else:
        lx = geo[0] * dx + geo[1] * dy + geo[2] * dz  # HULL: Rᵀ d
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
        work[o] = geo[0] * x + geo[3] * y + geo[6] * z + geo[9]
        work[o + 1] = geo[1] * x + geo[4] * y + geo[7] * z + geo[10]
        work[o + 2] = geo[2] * x + geo[5] * y + geo[8] * z + geo[11]
    _held = geo.size + points.size + nb_start.size + nb.size + warm.size + work.size  # _HELD (module docstring)
    return best


@kernel(inline="always")
def _vertex(kind: int, geo: np.ndarray, start: int, count: int, points: np.ndarray, index: int,
            work: np.ndarray, o: int) -> bool:
    """work[o:o + 3] = the support point with id ``index`` of shape (kind, geo), world frame: POINT 0; SEGMENT 0
    (a) or 1 (a + u); BOX a corner, bit k set for +half edge k; HULL a vertex index. False for an id the shape
    does not have (work then unchanged). One exit, as in every helper here (see the scratch layout note)."""
    x, y, z = geo[0], geo[1], geo[2]
    if kind == POINT:
        valid = index == 0
    elif kind == SEGMENT:
        valid = index == 0 or index == 1
        x, y, z = x + index * geo[3], y + index * geo[4], z + index * geo[5]
    elif kind == BOX:
        valid = 0 <= index < 8
        for k in range(3):
            c = 3 + 3 * k
            s = geo[12 + k] if (index >> k) & 1 else -geo[12 + k]
            x += s * geo[c]
            y += s * geo[c + 1]
            z += s * geo[c + 2]
    else:
        valid = start <= index < start + count
        if valid:
            px, py, pz = points[index, 0], points[index, 1], points[index, 2]
            x = geo[0] * px + geo[3] * py + geo[6] * pz + geo[9]
            y = geo[1] * px + geo[4] * py + geo[7] * pz + geo[10]
            z = geo[2] * px + geo[5] * py + geo[8] * pz + geo[11]
    if valid:
        work[o], work[o + 1], work[o + 2] = x, y, z
    _held = geo.size + points.size + work.size  # _HELD (module docstring)
    return valid


@kernel(inline="always")
def _dot(S: np.ndarray, i: int, j: int) -> float:
    return S[0, i, 0] * S[0, j, 0] + S[0, i, 1] * S[0, j, 1] + S[0, i, 2] * S[0, j, 2]


@kernel(inline="always")
def _triangle(S: np.ndarray, a: int, b: int, c: int, iwork: np.ndarray, ko: int, work: np.ndarray,
              lo: int) -> int:
    """Closest point of triangle (S[0,a], S[0,b], S[0,c]) to the origin: the kept vertices (iwork[ko:]) and
    their barycentric weights (work[lo:]); returns how many are kept (Ericson 5.1.5, query point 0)."""
    aa, ab, ac, bb, bc, cc = _dot(S, a, a), _dot(S, a, b), _dot(S, a, c), _dot(S, b, b), _dot(S, b, c), _dot(S, c, c)
    d1, d2 = aa - ab, aa - ac        # (b − a)·(0 − a), (c − a)·(0 − a)
    d3, d4 = ab - bb, ab - bc        # (b − a)·(0 − b), (c − a)·(0 − b)
    d5, d6 = ac - bc, ac - cc        # (b − a)·(0 − c), (c − a)·(0 − c)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    m = 1
    if d1 <= 0.0 and d2 <= 0.0:
        iwork[ko], work[lo] = a, 1.0
    elif d3 >= 0.0 and d4 <= d3:
        iwork[ko], work[lo] = b, 1.0
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
        v = d1 / (d1 - d3)
        iwork[ko], iwork[ko + 1], work[lo], work[lo + 1], m = a, b, 1.0 - v, v, 2
    elif d6 >= 0.0 and d5 <= d6:
        iwork[ko], work[lo] = c, 1.0
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        w = d2 / (d2 - d6)
        iwork[ko], iwork[ko + 1], work[lo], work[lo + 1], m = a, c, 1.0 - w, w, 2
    elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        iwork[ko], iwork[ko + 1], work[lo], work[lo + 1], m = b, c, 1.0 - w, w, 2
    elif va + vb + vc <= 0.0:  # degenerate (collinear) triangle: the best of its edges is found by the callers' tests
        iwork[ko], work[lo] = a, 1.0
    else:
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        iwork[ko], iwork[ko + 1], iwork[ko + 2] = a, b, c
        work[lo], work[lo + 1], work[lo + 2] = 1.0 - v - w, v, w
        m = 3
    _held = S.size + iwork.size + work.size  # _HELD (module docstring)
    return m


@kernel(inline="always")
def _combine(S: np.ndarray, iwork: np.ndarray, ko: int, work: np.ndarray, lo: int, m: int) -> float:
    """‖Σ_i work[lo + i] S[0, iwork[ko + i]]‖²."""
    x = y = z = 0.0
    for i in range(m):
        k, w = iwork[ko + i], work[lo + i]
        x += w * S[0, k, 0]
        y += w * S[0, k, 1]
        z += w * S[0, k, 2]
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
def _reduce(S: np.ndarray, n: int, work: np.ndarray, iwork: np.ndarray) -> int:
    """Replace the simplex S[0:3, :n] (and its support ids) by its smallest face that holds the point closest
    to the origin, with barycentric weights work[_LAM:]; returns its size (4: the origin is inside the
    tetrahedron, the simplex is left as it was)."""
    m = 1
    if n == 1:
        iwork[_KEEP], work[_LAM] = 0, 1.0
    elif n == 2:
        d = _dot(S, 1, 1) - 2.0 * _dot(S, 0, 1) + _dot(S, 0, 0)
        t = (_dot(S, 0, 0) - _dot(S, 0, 1)) / d if d > 0.0 else 0.0
        if t <= 0.0:
            iwork[_KEEP], work[_LAM] = 0, 1.0
        elif t >= 1.0:
            iwork[_KEEP], work[_LAM] = 1, 1.0
        else:
            iwork[_KEEP], iwork[_KEEP + 1], work[_LAM], work[_LAM + 1], m = 0, 1, 1.0 - t, t, 2
    elif n == 3:
        m = _triangle(S, 0, 1, 2, iwork, _KEEP, work, _LAM)
    else:
        m, best = 4, math.inf
        for f in range(4):
            if f == 0:
                a, b, c, d = 0, 1, 2, 3
            elif f == 1:
                a, b, c, d = 0, 2, 3, 1
            elif f == 2:
                a, b, c, d = 0, 3, 1, 2
            else:
                a, b, c, d = 1, 3, 2, 0
            if _outside(S, a, b, c, d):
                k = _triangle(S, a, b, c, iwork, _TRIAL, work, _TRIAL_LAM)
                dist = _combine(S, iwork, _TRIAL, work, _TRIAL_LAM, k)
                if dist < best:
                    best, m = dist, k
                    for i in range(k):
                        iwork[_KEEP + i], work[_LAM + i] = iwork[_TRIAL + i], work[_TRIAL_LAM + i]
    same = m == n
    for i in range(m):
        same = same and iwork[_KEEP + i] == i
    if m < 4 and not same:  # keep the chosen vertices, in order, as the first m (nothing to move when all stay)
        for i in range(m):
            k = iwork[_KEEP + i]
            iwork[_IDS + 8 + i], iwork[_IDS + 12 + i] = iwork[_IDS + k], iwork[_IDS + 4 + k]
            for s in range(3):
                for c in range(3):
                    S[3 + s, i, c] = S[s, k, c]
        for i in range(m):
            iwork[_IDS + i], iwork[_IDS + 4 + i] = iwork[_IDS + 8 + i], iwork[_IDS + 12 + i]
            for s in range(3):
                for c in range(3):
                    S[s, i, c] = S[3 + s, i, c]
    _held = S.size + work.size + iwork.size  # _HELD (module docstring)
    return m


@kernel(inline="always")
def _remember(warm: np.ndarray, iwork: np.ndarray, n: int) -> None:
    """Keep the final simplex's support ids for the pair's next call."""
    warm[_SIMPLEX] = n
    for i in range(n):
        warm[_SIMPLEX + 1 + i], warm[_SIMPLEX + 4 + i] = iwork[_IDS + i], iwork[_IDS + 4 + i]


@kernel(inline="always")
def _push(S: np.ndarray, i: int, work: np.ndarray) -> None:
    """Simplex point i from the support points of A and B in ``work``."""
    for c in range(3):
        a, b = work[_SA + c], work[_SB + c]
        S[0, i, c], S[1, i, c], S[2, i, c] = a - b, a, b


@kernel(inline="always")
def gjk(kind_a: int, geo_a: np.ndarray, start_a: int, count_a: int, kind_b: int, geo_b: np.ndarray, start_b: int,
        count_b: int, points: np.ndarray, nb_start: np.ndarray, nb: np.ndarray, warm: np.ndarray,
        nx: float, ny: float, nz: float, stop_above: float, simplex: np.ndarray, work: np.ndarray,
        iwork: np.ndarray, out: np.ndarray) -> float:
    """Distance (m) between the core shapes A and B, their closest points in out[0:3] (A) and out[3:6] (B);
    −1 when they touch or overlap; −2 as soon as the distance is known to exceed ``stop_above`` (m), with that
    lower bound in out[6]. (nx, ny, nz): a guess of the direction from B to A. ``warm`` (``WARM_COLUMNS``) is
    the pair's memory from its last call: GJK restarts from that call's final simplex (the same support ids at
    the new poses), so a pair that moved a little is done in one or two iterations; the guess is then unused.
    ``simplex``, ``work``, ``iwork``: scratch from ``gjk_workspace``."""
    S = simplex
    n = 0
    m = warm[_SIMPLEX]
    if 0 < m < 4:  # the last simplex at the new poses (any points of A − B are a valid start)
        valid = True
        for i in range(m):
            iwork[_IDS + i], iwork[_IDS + 4 + i] = warm[_SIMPLEX + 1 + i], warm[_SIMPLEX + 4 + i]
            valid = (valid and _vertex(kind_a, geo_a, start_a, count_a, points, iwork[_IDS + i], work, _SA)
                     and _vertex(kind_b, geo_b, start_b, count_b, points, iwork[_IDS + 4 + i], work, _SB))
            _push(S, i, work)
        if valid:
            n = _reduce(S, m, work, iwork)
    if n == 0 or n == 4:  # cold start: one support point along the guess
        iwork[_IDS] = _support(kind_a, geo_a, start_a, count_a, points, nb_start, nb, warm, 0, -nx, -ny, -nz,
                               work, _SA)
        iwork[_IDS + 4] = _support(kind_b, geo_b, start_b, count_b, points, nb_start, nb, warm, 1, nx, ny, nz,
                                   work, _SB)
        _push(S, 0, work)
        n = 1
        work[_LAM] = 1.0
    vx = vy = vz = 0.0
    for i in range(n):
        vx += work[_LAM + i] * S[0, i, 0]
        vy += work[_LAM + i] * S[0, i, 1]
        vz += work[_LAM + i] * S[0, i, 2]
    warm[_SIMPLEX] = 0
    result = 0.0  # one exit (below): numba's reference-count pruning gives up on many return paths
    for _ in range(_MAX_ITERATIONS):
        vv = vx * vx + vy * vy + vz * vz
        if vv < _TOUCH:
            result = -1.0
            break
        id_a = _support(kind_a, geo_a, start_a, count_a, points, nb_start, nb, warm, 0, -vx, -vy, -vz, work, _SA)
        id_b = _support(kind_b, geo_b, start_b, count_b, points, nb_start, nb, warm, 1, vx, vy, vz, work, _SB)
        wx, wy, wz = work[_SA] - work[_SB], work[_SA + 1] - work[_SB + 1], work[_SA + 2] - work[_SB + 2]
        vw = vx * wx + vy * wy + vz * wz
        if vw > 0.0 and vw * vw > stop_above * stop_above * vv:  # v·w/‖v‖ bounds the distance from below
            out[6] = vw / math.sqrt(vv)
            result = -2.0
            break
        if vv - vw <= _RELATIVE_GAP * vv:
            break
        iwork[_IDS + n], iwork[_IDS + 4 + n] = id_a, id_b
        _push(S, n, work)
        n = _reduce(S, n + 1, work, iwork)
        if n == 4:
            result = -1.0
            break
        ux = uy = uz = 0.0
        for i in range(n):
            ux += work[_LAM + i] * S[0, i, 0]
            uy += work[_LAM + i] * S[0, i, 1]
            uz += work[_LAM + i] * S[0, i, 2]
        progress = ux * ux + uy * uy + uz * uz < vv
        vx, vy, vz = ux, uy, uz
        if not progress:  # rounding: v is as close as it gets
            break
    if result == 0.0:
        vv = vx * vx + vy * vy + vz * vz
        if vv < _TOUCH:
            result = -1.0
        else:
            result = math.sqrt(vv)
            for c in range(6):
                out[c] = 0.0
            for i in range(n):
                for c in range(3):
                    out[c] += work[_LAM + i] * S[1, i, c]
                    out[3 + c] += work[_LAM + i] * S[2, i, c]
    if result != -1.0:
        _remember(warm, iwork, n)
    _held = (geo_a.size + geo_b.size + points.size + nb_start.size + nb.size + warm.size  # _HELD (module docstring)
             + simplex.size + work.size + iwork.size + out.size)
    return result


@kernel(inline="always")
def simplex_restart(geo: np.ndarray, start: int, count: int, points: np.ndarray, nb_start: np.ndarray,
                    nb: np.ndarray, warm: np.ndarray, px: float, py: float, pz: float, out: np.ndarray) -> float:
    """The cheap restart of a hull–point pair whose last final simplex was one hull vertex or two: the distance
    (m) from the hull (geo, vertices points[start:start + count], as in ``gjk``) to the world point p when the
    point q of that simplex closest to p is still the hull's closest point, with q in out[0:3] and p in out[3:6];
    −1 otherwise (GJK then runs).

    q is the closest point of a convex set to p when the set's support along d = p − q goes no farther than q:
    GJK's own stopping test, d·(x − q) ≤ 1e-12 ‖d‖² for the support x (exact when the simplex is one vertex).
    The support is found from the simplex vertex nearest to q in one pass over its neighbours on the vertex
    graph: that vertex lies on q's level along d, and a vertex no neighbour of which goes farther along d is the
    support (a local maximum of a linear function on a polytope is global). So a pair whose closest feature has
    not changed costs one pass over a vertex's neighbours instead of a GJK iteration. −1 as well for a larger
    simplex, a stale id, a vertex without neighbours (flat hulls have no graph) or p within 1e-10 m of q
    (touching: GJK's answer)."""
    result = -1.0
    m = warm[_SIMPLEX]
    v1 = warm[_SIMPLEX + 1]
    v2 = warm[_SIMPLEX + 2] if m == 2 else v1
    if ((m == 1 or m == 2) and start <= v1 < start + count and start <= v2 < start + count
            and nb_start[v1] < nb_start[v1 + 1] and nb_start[v2] < nb_start[v2 + 1]):
        x, y, z = px - geo[9], py - geo[10], pz - geo[11]
        lx = geo[0] * x + geo[1] * y + geo[2] * z  # p in the hull's frame: Rᵀ (p − t)
        ly = geo[3] * x + geo[4] * y + geo[5] * z
        lz = geo[6] * x + geo[7] * y + geo[8] * z
        ax, ay, az = points[v1, 0], points[v1, 1], points[v1, 2]
        ex, ey, ez = points[v2, 0] - ax, points[v2, 1] - ay, points[v2, 2] - az
        ee = ex * ex + ey * ey + ez * ez
        t = min(max(((lx - ax) * ex + (ly - ay) * ey + (lz - az) * ez) / ee, 0.0), 1.0) if ee > 0.0 else 0.0
        qx, qy, qz = ax + t * ex, ay + t * ey, az + t * ez  # q, hull frame
        dx, dy, dz = lx - qx, ly - qy, lz - qz           # d = p − q, hull frame (the same length as in the world)
        dd = dx * dx + dy * dy + dz * dz
        if dd >= _TOUCH:
            top = qx * dx + qy * dy + qz * dz + _RELATIVE_GAP * dd
            v = v1 if t < 0.5 else v2
            result = math.sqrt(dd)
            for e in range(nb_start[v], nb_start[v + 1]):
                n = nb[e]
                if points[n, 0] * dx + points[n, 1] * dy + points[n, 2] * dz > top:
                    result = -1.0
                    break
            if result > 0.0:
                out[0] = geo[0] * qx + geo[3] * qy + geo[6] * qz + geo[9]
                out[1] = geo[1] * qx + geo[4] * qy + geo[7] * qz + geo[10]
                out[2] = geo[2] * qx + geo[5] * qy + geo[8] * qz + geo[11]
                out[3], out[4], out[5] = px, py, pz
    _held = geo.size + points.size + nb_start.size + nb.size + warm.size + out.size  # _HELD (module docstring)
    return result


def gjk_workspace() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scratch memory of ``gjk`` (simplex, floats, integers), reused across calls."""
    return np.zeros(SIMPLEX_SHAPE), np.zeros(WORK_SIZE), np.zeros(IWORK_SIZE, dtype=np.int64)


def gjk_memory(pairs: int) -> np.ndarray:
    """A fresh GJK memory per pair, (pairs, WARM_COLUMNS): ``gjk`` of pair k takes row k as ``warm``."""
    return np.zeros((pairs, WARM_COLUMNS), dtype=np.int64)


#: Size of ``gjk``'s output array: closest points of A and B, then the lower bound of an early stop.
OUT_SIZE = 7
#: Scratch sizes of ``gjk``: the simplex and its copy (Minkowski, A and B points), floats, integers.
SIMPLEX_SHAPE, WORK_SIZE, IWORK_SIZE = (6, 4, 3), 14, 24
