"""Compiled kernels of ``State``: robot capsule – obstacle point distances and critical-point Jacobians.

Two numba kernels replace a few dozen small numpy calls per control step (each costs 1–3 µs here):

- ``pair_table`` fills one row per (robot capsule, obstacle group) pair: signed distance, unit normal from the
  obstacle to the robot, closest points and the obstacle point's velocity (eq. 9–11). A group is one sphere or
  one point cloud, whose closest point is kept.
- ``critical_rows`` selects the pairs closer than an influence distance and computes their point Jacobians
  J_o (eq. 9) and their projections n^T J_o (eq. 14) from the world-frame joint Jacobians.

Table columns (``TABLE_COLUMNS``): distance, normal (3), robot point (3), obstacle point (3), obstacle point
velocity (3). Joint placements are read as rows of 12 numbers: the rotation column-major, then the translation
(pinocchio's SE3 memory layout).
"""

from __future__ import annotations

import math

import numba
import numpy as np

TABLE_COLUMNS = 13
DISTANCE, NORMAL, POINT_ROBOT, POINT_OBSTACLE, VELOCITY = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 13)
#: Columns of the capsule table: local end a (3), local end b (3), radius (m), 1/|b − a|² (0 for a sphere).
CAPSULE_COLUMNS = 8


@numba.njit(cache=True)
def _to_world(placement: np.ndarray, local: np.ndarray, start: int, out: np.ndarray) -> None:
    """out = R p + t for the local point local[start:start + 3] and a 12-number placement row."""
    x, y, z = local[start], local[start + 1], local[start + 2]
    for i in range(3):
        out[i] = placement[i] * x + placement[3 + i] * y + placement[6 + i] * z + placement[9 + i]


@numba.njit(cache=True)
def pair_table(placements: np.ndarray, capsules: np.ndarray, capsule_joint: np.ndarray, points: np.ndarray,
               groups: np.ndarray, table: np.ndarray) -> None:
    """Fill ``table`` (L·G rows, capsule-major) with every capsule–group pair (distances in m).

    ``placements`` (njoints, 12) world joint placements; ``capsules`` (L, CAPSULE_COLUMNS) in joint frames;
    ``points`` (P, 7): position (3, m), radius (m), velocity (3, m/s); ``groups`` (G, 2): first point, count.
    """
    n_groups = groups.shape[0]
    a = np.empty(3)
    b = np.empty(3)
    axis = np.empty(3)
    for link in range(capsules.shape[0]):
        placement = placements[capsule_joint[link]]
        _to_world(placement, capsules[link], 0, a)
        _to_world(placement, capsules[link], 3, b)
        for i in range(3):
            axis[i] = b[i] - a[i]
        radius, inv_len2 = capsules[link, 6], capsules[link, 7]
        for g in range(n_groups):
            best, best_d, best_t = -1, math.inf, 0.0
            for p in range(groups[g, 0], groups[g, 0] + groups[g, 1]):
                t = ((points[p, 0] - a[0]) * axis[0] + (points[p, 1] - a[1]) * axis[1]
                     + (points[p, 2] - a[2]) * axis[2]) * inv_len2
                t = min(max(t, 0.0), 1.0)
                d2 = 0.0
                for i in range(3):
                    delta = a[i] + t * axis[i] - points[p, i]
                    d2 += delta * delta
                d = math.sqrt(d2) - radius - points[p, 3]
                if d < best_d:
                    best, best_d, best_t = p, d, t
            row = table[link * n_groups + g]
            if best < 0:  # an empty point cloud
                row[:] = 0.0
                row[0] = math.inf
                continue
            norm = 0.0
            for i in range(3):
                row[4 + i] = a[i] + best_t * axis[i] - points[best, i]  # obstacle centre -> axis point
                norm += row[4 + i] * row[4 + i]
            norm = math.sqrt(norm)
            if norm > 1e-12:
                for i in range(3):
                    row[1 + i] = row[4 + i] / norm
            else:  # the obstacle point lies on the axis: a deterministic direction perpendicular to it
                _perpendicular(axis, row)
            r_obstacle = points[best, 3]
            row[0] = best_d
            for i in range(3):
                row[7 + i] = points[best, i] + r_obstacle * row[1 + i]
                row[4 + i] = row[7 + i] + best_d * row[1 + i]
                row[10 + i] = points[best, 4 + i]


@numba.njit(cache=True)
def _perpendicular(axis: np.ndarray, row: np.ndarray) -> None:
    """row[1:4] = a unit vector perpendicular to ``axis`` (z when the axis is zero: a spherical shape)."""
    length = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if length < 1e-12:
        row[1], row[2], row[3] = 0.0, 0.0, 1.0
        return
    hx, hy = (1.0, 0.0) if abs(axis[0]) < 0.9 * length else (0.0, 1.0)
    cx, cy, cz = -axis[2] * hy, axis[2] * hx, axis[0] * hy - axis[1] * hx  # axis x (hx, hy, 0)
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    row[1], row[2], row[3] = cx / n, cy / n, cz / n


#: Columns of a ``critical_rows`` block before the Jacobians: the table row, then the pair's row index.
ROW_INDEX = TABLE_COLUMNS
JACOBIAN_START = TABLE_COLUMNS + 1


@numba.njit(cache=True)
def critical_rows(table: np.ndarray, joints: np.ndarray, support: np.ndarray, J: np.ndarray,
                  influence: float) -> np.ndarray:
    """One block row per pair with distance < ``influence`` (m): its table row, its row index, J_o (3 x nv,
    row-major, eq. 9) and n^T J_o (nv, eq. 14). One array, so that one object crosses back into Python.

    ``joints`` (N, 2): the joint carrying the robot point and, for a self-collision pair, the joint carrying
    the other point (0 otherwise); ``support`` (njoints, nv) is 1 where a joint moves the points of a joint's
    body; ``J`` (6, nv) the world-frame joint Jacobians (linear rows first). For a self-collision pair n^T J_o
    is the rate of the distance, n^T (J_robot − J_other) (eq. 14 for two moving points).
    """
    count = 0
    for r in range(table.shape[0]):
        if table[r, 0] < influence:
            count += 1
    nv = J.shape[1]
    block = np.empty((count, JACOBIAN_START + 4 * nv))
    k = 0
    for r in range(table.shape[0]):
        if not table[r, 0] < influence:
            continue
        out = block[k]
        out[:TABLE_COLUMNS] = table[r]
        out[ROW_INDEX] = r
        nx, ny, nz = table[r, 1], table[r, 2], table[r, 3]
        px, py, pz = table[r, 4], table[r, 5], table[r, 6]
        qx, qy, qz = table[r, 7], table[r, 8], table[r, 9]
        own, other = joints[r, 0], joints[r, 1]
        j3 = JACOBIAN_START
        j1 = JACOBIAN_START + 3 * nv
        for c in range(nv):
            vx, vy, vz, wx, wy, wz = J[0, c], J[1, c], J[2, c], J[3, c], J[4, c], J[5, c]
            s = support[own, c]
            jx = s * (vx + wy * pz - wz * py)  # v + ω x p
            jy = s * (vy + wz * px - wx * pz)
            jz = s * (vz + wx * py - wy * px)
            out[j3 + c], out[j3 + nv + c], out[j3 + 2 * nv + c] = jx, jy, jz
            rate = nx * jx + ny * jy + nz * jz
            s = support[other, c]
            if s != 0.0:
                rate -= s * (nx * (vx + wy * qz - wz * qy) + ny * (vy + wz * qx - wx * qz)
                             + nz * (vz + wx * qy - wy * qx))
            out[j1 + c] = rate
        k += 1
    return block


@numba.njit(cache=True)
def all_finite(values: np.ndarray) -> bool:
    """True when no entry is NaN or infinite (one pass, no temporary arrays)."""
    for v in values:  # noqa: SIM110 (a generator is not compiled as a loop)
        if not math.isfinite(v):
            return False
    return True
