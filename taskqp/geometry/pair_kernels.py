"""Compiled kernels of ``State``: robot capsule – obstacle point distances and critical-point Jacobians.

Two numba kernels replace a few dozen small numpy calls per control step (each costs 1–3 µs here):

- ``pair_table`` fills one row per (robot capsule, obstacle group) pair: signed distance, unit normal from the
  obstacle to the robot, closest points and the obstacle point's velocity (eq. 9–11). A group is one sphere or
  one point cloud, whose closest point is kept.
- ``critical_rows`` selects the pairs closer than an influence distance and computes their point Jacobians
  J_o (eq. 9) and their projections n^T J_o (eq. 14) from the world-frame joint Jacobians.
- ``damper_rows`` writes the velocity-damper rows of a CollisionConstraint straight from the pair table
  (n^T J_o only, no 3-D Jacobians).

Table columns (``TABLE_COLUMNS``): distance, normal (3), robot point (3), obstacle point (3), obstacle point
velocity (3). Joint placements are read as rows of 12 numbers: the rotation column-major, then the translation
(pinocchio's SE3 memory layout).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel

TABLE_COLUMNS = 13
DISTANCE, NORMAL, POINT_ROBOT, POINT_OBSTACLE, VELOCITY = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 13)
#: Columns of the capsule table: local end a (3), local end b (3), radius (m), 1/|b − a|² (0 for a sphere).
CAPSULE_COLUMNS = 8


@kernel
def _to_world(placement: np.ndarray, local: np.ndarray, start: int) -> tuple[float, float, float]:
    """R p + t for the local point local[start:start + 3] and a 12-number placement row."""
    x, y, z = local[start], local[start + 1], local[start + 2]
    return (placement[0] * x + placement[3] * y + placement[6] * z + placement[9],
            placement[1] * x + placement[4] * y + placement[7] * z + placement[10],
            placement[2] * x + placement[5] * y + placement[8] * z + placement[11])


@kernel
def pair_table(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, points: np.ndarray,
               groups: np.ndarray, table: np.ndarray) -> None:
    """Fill ``table`` (L·G rows, capsule-major) with every capsule–group pair (distances in m).

    ``placements`` (njoints, 12) world joint placements; ``capsules`` (L, CAPSULE_COLUMNS) in joint frames;
    ``points`` (P, 7): position (3, m), radius (m), velocity (3, m/s); ``groups`` (G, 2): first point, count.
    """
    n_groups = groups.shape[0]
    for link in range(capsules.shape[0]):
        placement = placements[capsule_joint[link]]
        ax, ay, az = _to_world(placement, capsules[link], 0)
        bx, by, bz = _to_world(placement, capsules[link], 3)
        ux, uy, uz = bx - ax, by - ay, bz - az  # the capsule axis a -> b
        radius, inv_len2 = capsules[link, 6], capsules[link, 7]
        for g in range(n_groups):
            best, best_d, best_norm = -1, math.inf, 0.0
            dx = dy = dz = 0.0
            for p in range(groups[g, 0], groups[g, 0] + groups[g, 1]):
                t = ((points[p, 0] - ax) * ux + (points[p, 1] - ay) * uy + (points[p, 2] - az) * uz) * inv_len2
                t = min(max(t, 0.0), 1.0)
                ex = ax + t * ux - points[p, 0]  # obstacle point -> closest axis point
                ey = ay + t * uy - points[p, 1]
                ez = az + t * uz - points[p, 2]
                norm = math.sqrt(ex * ex + ey * ey + ez * ez)
                d = norm - radius - points[p, 3]
                if d < best_d:
                    best, best_d, best_norm, dx, dy, dz = p, d, norm, ex, ey, ez
            row = table[link * n_groups + g]
            if best < 0:  # an empty point cloud
                row[:] = 0.0
                row[0] = math.inf
                continue
            if best_norm > 1e-12:
                row[1], row[2], row[3] = dx / best_norm, dy / best_norm, dz / best_norm
            else:  # the obstacle point lies on the axis: a deterministic direction perpendicular to it
                _perpendicular(ux, uy, uz, row)
            r_obstacle = points[best, 3]
            row[0] = best_d
            for i in range(3):
                row[7 + i] = points[best, i] + r_obstacle * row[1 + i]
                row[4 + i] = row[7 + i] + best_d * row[1 + i]
                row[10 + i] = points[best, 4 + i]


@kernel
def _perpendicular(ux: float, uy: float, uz: float, row: np.ndarray) -> None:
    """row[1:4] = a unit vector perpendicular to the axis u (z when u is zero: a spherical shape)."""
    length = math.sqrt(ux * ux + uy * uy + uz * uz)
    if length < 1e-12:
        row[1], row[2], row[3] = 0.0, 0.0, 1.0
        return
    hx, hy = (1.0, 0.0) if abs(ux) < 0.9 * length else (0.0, 1.0)
    cx, cy, cz = -uz * hy, uz * hx, ux * hy - uy * hx  # u x (hx, hy, 0)
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    row[1], row[2], row[3] = cx / n, cy / n, cz / n


@kernel(inline="always")
def _rate_row(table: np.ndarray, r: int, own: int, other: int, support: np.ndarray, J: np.ndarray, out: np.ndarray,
              k: int, start: int) -> None:
    """out[k, start:start + nv] = n^T J_o = n^T J_v + (p × n)^T J_ω over the joints that move the robot point of
    table row r, minus the same for the other point of a self-collision pair (eq. 14). Scalar loops only."""
    nx, ny, nz = table[r, 1], table[r, 2], table[r, 3]
    px, py, pz, qx, qy, qz = table[r, 4], table[r, 5], table[r, 6], table[r, 7], table[r, 8], table[r, 9]
    ax, ay, az = py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx  # p x n
    bx, by, bz = qy * nz - qz * ny, qz * nx - qx * nz, qx * ny - qy * nx  # q x n
    for c in range(J.shape[1]):
        rate = 0.0
        linear = nx * J[0, c] + ny * J[1, c] + nz * J[2, c]
        if support[own, c] != 0.0:
            rate = linear + ax * J[3, c] + ay * J[4, c] + az * J[5, c]
        if support[other, c] != 0.0:
            rate -= linear + bx * J[3, c] + by * J[4, c] + bz * J[5, c]
        out[k, start + c] = rate


#: Columns of a ``critical_rows`` block before the Jacobians: the table row, then the pair's row index.
ROW_INDEX = TABLE_COLUMNS
JACOBIAN_START = TABLE_COLUMNS + 1


@kernel
def critical_rows(table: np.ndarray, joints: np.ndarray, support: np.ndarray, J: np.ndarray,
                  influence: float) -> np.ndarray:
    """One block row per pair with distance < ``influence`` (m): its table row, its row index, J_o (3 x nv,
    row-major, eq. 9) and n^T J_o (nv, eq. 14). One array, so that one object crosses back into Python.

    ``joints`` (N, 2): the joint carrying the robot point and, for a self-collision pair, the joint carrying
    the other point (0 otherwise); ``support`` (njoints, nv) is 1 where a joint moves the points of a joint's
    body; ``J`` (6, nv) the world-frame joint Jacobians (linear rows first). For a self-collision pair n^T J_o
    is the rate of the distance, n^T (J_robot − J_other) (eq. 14 for two moving points). Scalar loops only: no
    array expressions (numba compiles those slowly).
    """
    count = 0
    for r in range(table.shape[0]):
        if table[r, 0] < influence:
            count += 1
    nv = J.shape[1]
    block = np.empty((count, JACOBIAN_START + 4 * nv))
    j3 = JACOBIAN_START
    j1 = JACOBIAN_START + 3 * nv
    k = 0
    for r in range(table.shape[0]):
        if not table[r, 0] < influence:
            continue
        for i in range(TABLE_COLUMNS):
            block[k, i] = table[r, i]
        block[k, ROW_INDEX] = r
        px, py, pz = table[r, 4], table[r, 5], table[r, 6]
        own, other = joints[r, 0], joints[r, 1]
        for c in range(nv):
            jx = jy = jz = 0.0
            if support[own, c] != 0.0:
                vx, vy, vz, wx, wy, wz = J[0, c], J[1, c], J[2, c], J[3, c], J[4, c], J[5, c]
                jx = vx + wy * pz - wz * py  # v + ω x p
                jy = vy + wz * px - wx * pz
                jz = vz + wx * py - wy * px
            block[k, j3 + c], block[k, j3 + nv + c], block[k, j3 + 2 * nv + c] = jx, jy, jz
        _rate_row(table, r, own, other, support, J, block, k, j1)
        k += 1
    return block


@kernel
def damper_rows(table: np.ndarray, joints: np.ndarray, support: np.ndarray, J: np.ndarray, d_s: float, d_i: float,
                xi: float, G: np.ndarray, lower: np.ndarray, rows: np.ndarray, qdot_previous: np.ndarray,
                a_max: np.ndarray, reaction_time: float, margins: np.ndarray) -> int:
    """Velocity-damper rows ``n^T J_o q̇ ≥ −ξ (d − d_s − m)/(d_i − d_s) + n^T v_obstacle`` (m/s) for the pairs with
    d < d_i + m, written into the first K rows of ``G`` / ``lower`` (their table rows into ``rows``, their margins
    m into ``margins``); the other rows are relaxed (0, −inf), as are the rows of points no joint moves
    (|n^T J_o| < 1e-9). Returns K.

    The margin m (m) is 0 when ``reaction_time`` <= 0, else the separation that the approach speed eats before
    the arm has stopped (ISO/TS 15066 speed and separation monitoring): with the obstacle's approach speed
    v_h = max(n^T v_obstacle, 0), the robot point's v_r = max(−n^T J_o q̇_previous, 0) (m/s), its largest
    deceleration along n a_r = Σ_c |n^T J_o|_c a_max,c (m/s²) and stopping time T_s = v_r / a_r,
    ``m = v_h (T_r + T_s) + v_r T_r + v_r² / (2 a_r)``, T_r = ``reaction_time`` (s)."""
    nv = J.shape[1]
    k = 0
    speed_scaled = reaction_time > 0.0
    for r in range(table.shape[0]):
        if not speed_scaled and not table[r, 0] < d_i:
            continue
        s = 0.0
        _rate_row(table, r, joints[r, 0], joints[r, 1], support, J, G, k, 0)
        for c in range(nv):
            s += G[k, c] * G[k, c]
        approach = table[r, 1] * table[r, 10] + table[r, 2] * table[r, 11] + table[r, 3] * table[r, 12]
        margin = 0.0
        if speed_scaled:
            v_r = 0.0
            a_r = 0.0
            for c in range(nv):
                v_r -= G[k, c] * qdot_previous[c]
                a_r += abs(G[k, c]) * a_max[c]
            v_r = max(v_r, 0.0)
            stop = v_r / a_r if a_r > 0.0 else 0.0
            margin = max(approach, 0.0) * (reaction_time + stop) + v_r * reaction_time + 0.5 * v_r * stop
            if not table[r, 0] < d_i + margin:
                continue
        lower[k] = -math.inf if s < 1e-18 else -xi * (table[r, 0] - d_s - margin) / (d_i - d_s) + approach
        rows[k] = r
        margins[k] = margin
        k += 1
    for i in range(k, G.shape[0]):
        lower[i] = -math.inf
        for c in range(nv):
            G[i, c] = 0.0
    return k


@kernel
def all_finite(values: np.ndarray) -> bool:
    """True when no entry is NaN or infinite (one pass, no temporary arrays)."""
    for v in values:  # noqa: SIM110 (a generator is not compiled as a loop)
        if not math.isfinite(v):
            return False
    return True
