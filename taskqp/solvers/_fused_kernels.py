"""The fused "wqp" control step in one compiled call: frame placements and world-aligned frame Jacobians from
pinocchio's joint kinematics, the task rows, the joint bounds, the normal equations and an exact box QP solver.

Inputs are what ``pin.computeJointJacobians`` leaves in ``data``: ``oMi`` as (njoints, 12) placement rows
(rotation column-major, then translation, m) and ``data.J`` (6 x nv, spatial velocity [v; ω] of each joint axis
at the world origin). The rows are written by the same kernels as ``Task.write_rows`` (``frame_rows``,
``selection_rows``), the bounds by those of the constraints (``position_box``, ``symmetric_box``) and the
unconstrained minimiser by ``wqp_solve``, so the fused step and ``tq.solve`` compute the same arithmetic.

When the unconstrained minimiser leaves the box, a primal active-set method on the box bounds finds the exact
minimiser of the strictly convex QP (Nocedal & Wright, Algorithm 16.3, with bounds only): it starts from the
minimiser clipped into the box, solves the equality QP of the free variables by Cholesky, steps to the first
blocking bound, and releases the bound of most negative multiplier; it ends with the KKT conditions satisfied.

With a CollisionConstraint (``fused_wqp_collision``) the velocity dampers (eq. 14 rows) are written from the
State's pair table by ``geometry.pair_kernels.damper_rows``, the kernel of ``CollisionConstraint.damper``, and a
violated row or bound is answered by the dual active-set method of ``_dual_qp`` (Goldfarb–Idnani), exact for the
strictly convex QP; a pair inside d_s, an infeasible or an undecided problem is left to the caller.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..constraints._bounds_kernel import position_box, symmetric_box
from ..geometry.pair_kernels import damper_rows
from ..tasks._row_kernels import frame_rows, selection_rows
from ._dual_qp import DUAL_INFEASIBLE, DUAL_SOLVED, dual_qp
from ._kernels import BOX_EMPTY, NEED_QP, NOT_FINITE, NOT_PD, SOLVED, box_state, wqp_solve
from ._small_linalg import cholesky_in_place, cholesky_solve_in_place

#: Result codes of :func:`fused_wqp` (SOLVED, NOT_FINITE and NOT_PD as in ``_kernels``).
SOLVED_ACTIVE_SET = 2  # x solves the box QP (active-set method)
BAD_Q = -3  # q holds NaN or inf
EMPTY_BOX = -4  # some lower bound is above its upper bound: the caller relaxes (tq.solve)
UNDECIDED = -5  # the active-set method did not conclude: the caller solves the QP (tq.solve, daqp)
ROWS_READY = 3  # (``solve=False``) the rows and bounds are written, finite, the box not empty
SOLVED_DUAL = 4  # x solves the QP with the collision rows (dual active-set method, ``_dual_qp``)
BREACHED = -6  # a collision pair is inside d_s, or a point no joint moves is: the caller reports it (tq.solve)
INFEASIBLE = -7  # the collision rows and the bounds cannot all hold: the caller relaxes them (tq.solve)

#: Task kinds of the ``task_kind`` array.
KIND_FRAME, KIND_SELECTION = 0, 1
#: Constraint kinds of the ``con_kind`` array.
CON_JOINT_LIMITS, CON_VELOCITY_LIMITS, CON_COLLISION = 0, 1, 2



@numba.njit(cache=True)
def frame_kinematics(oMi: np.ndarray, Jw: np.ndarray, joint: int, local: np.ndarray, support: np.ndarray,
                     placement: np.ndarray, J6: np.ndarray) -> None:
    """placement = oMi[joint] · local (12 numbers: rotation column-major, translation m); J6 = the frame's
    LOCAL_WORLD_ALIGNED Jacobian: per supporting column, [v + ω × p; ω] from the world-frame column [v; ω]."""
    M = oMi[joint]
    for c in range(3):  # rotation column c of R_i R_f
        for r in range(3):
            placement[3 * c + r] = (M[r] * local[3 * c] + M[3 + r] * local[3 * c + 1] + M[6 + r] * local[3 * c + 2])
    for r in range(3):
        placement[9 + r] = M[9 + r] + M[r] * local[9] + M[3 + r] * local[10] + M[6 + r] * local[11]
    px, py, pz = placement[9], placement[10], placement[11]
    for j in range(J6.shape[1]):
        if support[j]:
            wx, wy, wz = Jw[3, j], Jw[4, j], Jw[5, j]
            J6[0, j] = Jw[0, j] + wy * pz - wz * py
            J6[1, j] = Jw[1, j] + wz * px - wx * pz
            J6[2, j] = Jw[2, j] + wx * py - wy * px
            J6[3, j], J6[4, j], J6[5, j] = wx, wy, wz
        else:
            for r in range(6):
                J6[r, j] = 0.0


@numba.njit(cache=True)
def box_qp(H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray, x: np.ndarray, side: np.ndarray,
           max_iter: int) -> bool:
    """min ½xᵀHx + fᵀx subject to lb ≤ x ≤ ub (H positive definite) by a primal active-set method from
    x clipped into the box. On True, x is the minimiser and side[i] is −1 / +1 for a variable at its lower / upper
    bound, 0 when free; False when the method did not conclude within ``max_iter`` iterations."""
    n = x.shape[0]
    for i in range(n):
        side[i] = 0
        if x[i] <= lb[i]:
            x[i], side[i] = lb[i], -1
        elif x[i] >= ub[i]:
            x[i], side[i] = ub[i], 1
    scale = 1.0
    for i in range(n):
        scale = max(scale, abs(f[i]))
        for j in range(n):
            scale = max(scale, abs(H[i, j]) * (1.0 + abs(x[j])))
    tol = 1e-13 * scale
    free = np.empty(n, dtype=np.int64)
    L = np.empty((n, n))
    xs = np.empty(n)
    for _ in range(max_iter):
        nf = np.int64(0)  # not the literal 0: the Cholesky helpers would compile a second specialisation
        for i in range(n):
            if side[i] == 0:
                free[nf] = i
                nf += 1
        for a in range(nf):  # equality QP of the free variables, the others at their bounds
            i = free[a]
            t = -f[i]
            for j in range(n):
                if side[j] != 0:
                    t -= H[i, j] * x[j]
            xs[a] = t
            for b in range(nf):
                L[a, b] = H[i, free[b]]
        if not cholesky_in_place(L, nf):
            return False
        cholesky_solve_in_place(L, nf, xs)
        alpha, block, block_side = 1.0, -1, 0
        for a in range(nf):  # ratio test: the first bound met on the way to the equality-QP point
            i = free[a]
            d = xs[a] - x[i]
            if d < 0.0 and lb[i] > -math.inf:
                step = (lb[i] - x[i]) / d
                if step < alpha:
                    alpha, block, block_side = step, i, -1
            elif d > 0.0 and ub[i] < math.inf:
                step = (ub[i] - x[i]) / d
                if step < alpha:
                    alpha, block, block_side = step, i, 1
        if block < 0:
            for a in range(nf):
                x[free[a]] = xs[a]
        else:
            for a in range(nf):
                i = free[a]
                x[i] += alpha * (xs[a] - x[i])
            x[block] = lb[block] if block_side < 0 else ub[block]
            side[block] = block_side
            continue
        worst, worst_value = -1, -tol  # multipliers of the fixed bounds: g_i ≥ 0 at a lower, ≤ 0 at an upper
        for i in range(n):
            if side[i] != 0 and lb[i] < ub[i]:
                g = f[i]
                for j in range(n):
                    g += H[i, j] * x[j]
                mu = g if side[i] < 0 else -g
                if mu < worst_value:
                    worst, worst_value = i, mu
        if worst < 0:
            return True
        side[worst] = 0
    return False


#: The packed layout of :func:`fused_wqp`: ``ints[:HEADER]`` holds the sizes (T tasks, M rows, F frame tasks,
#: C constraints) and then the offset of every block, in the order of INT_BLOCKS, FLOAT_BLOCKS, WORK_BLOCKS.
INT_BLOCKS = ("task_kind", "task_index", "task_r0", "task_r1", "row_axis", "frame_joint", "frame_support",
              "frame_needs_rotation", "con_kind", "side", "collision_out")
#: ``frame_target[k]`` is frame task k's target as ``FrameTask.set_target`` writes it: [p_d; R_d (rows); v_d; ω_d].
FLOAT_BLOCKS = ("task_weight", "task_cap", "row_gain", "frame_target", "row_target", "row_ff", "frame_local",
                "con_scalar", "con_vector", "q_min", "q_max", "collision")
#: ``q_next`` = q + q̇ dt (the integrated configuration, for joints whose configuration space is a vector space).
#: ``previous`` (zeros) is the previous q̇ and joint acceleration limits of the dampers without speed margins.
WORK_BLOCKS = ("Jr", "vel", "w", "err", "lb", "ub", "H", "f", "x", "placements", "q_next", "J6", "target",
               "previous")
HEADER = 4 + len(INT_BLOCKS) + len(FLOAT_BLOCKS) + len(WORK_BLOCKS)


def block_shapes(T: int, M: int, F: int, C: int, nv: int) -> dict[str, tuple[int, ...]]:
    """The shape of every block of the packed arrays for T tasks, M rows, F frame tasks and C constraints."""
    return {"task_kind": (T,), "task_index": (T,), "task_r0": (T,), "task_r1": (T,), "row_axis": (M,),
            "frame_joint": (F,), "frame_support": (F, nv), "frame_needs_rotation": (F,), "con_kind": (C,),
            "side": (nv,), "task_weight": (T,), "task_cap": (T,), "row_gain": (M,), "row_ff": (M,),
            "row_target": (M,), "frame_local": (F, 12), "frame_target": (F, 6, 3), "con_scalar": (C,),
            "con_vector": (C, nv), "q_min": (nv,), "q_max": (nv,),
            "Jr": (M, nv), "vel": (M,), "w": (M,), "err": (M,), "lb": (nv,), "ub": (nv,), "H": (nv, nv),
            "f": (nv,), "x": (nv,), "placements": (F, 12), "q_next": (nv,), "J6": (6, nv),
            "target": (18,), "collision_out": (2,), "collision": (3,), "previous": (nv,)}


_I = 4  # first offset slot of the int blocks
_P = _I + len(INT_BLOCKS)  # of the parameter (float) blocks
_W = _P + len(FLOAT_BLOCKS)  # of the work blocks


@numba.njit(cache=True)
def fused_wqp(q: np.ndarray, oMi: np.ndarray, Jw: np.ndarray, ints: np.ndarray, floats: np.ndarray,
              work: np.ndarray, dt: float, lam2: float, solve: bool) -> int:
    """One "wqp" step: rows of every task (``Task.write_rows``' kernels), bounds of every constraint, then
    ``min Σ w (J q̇ − ẋ)² + λ² ‖q̇‖²`` subject to lb ≤ q̇ ≤ ub into the block x (rad/s). The three packed arrays
    follow ``block_shapes`` and the offsets of ``ints[:HEADER]`` (one argument each: few unboxings per call).
    Returns SOLVED (the unconstrained minimiser), SOLVED_ACTIVE_SET, or BAD_Q / NOT_FINITE / NOT_PD / EMPTY_BOX /
    UNDECIDED for the caller; with a solution the block q_next holds q + q̇ dt (rad or m). ``solve=False`` stops
    after the rows and bounds (ROWS_READY, NOT_FINITE, BAD_Q or EMPTY_BOX): the "hqp" path hands them to the
    hierarchy solver."""
    nv = Jw.shape[1]
    no_values = work[0:0]  # empty views of the packed arrays for the collision arguments: no allocation
    no_index = ints[0:0]
    return _fused_step(q, oMi, Jw, ints, floats, work, dt, lam2, solve, no_values.reshape((0, 13)),
                       no_index.reshape((0, 2)), no_values.reshape((0, nv)), no_values.reshape((0, nv)), no_values,
                       no_values, no_index, no_values, no_values)


@numba.njit(cache=True)
def fused_wqp_collision(q: np.ndarray, oMi: np.ndarray, Jw: np.ndarray, ints: np.ndarray, floats: np.ndarray,
                        work: np.ndarray, dt: float, lam2: float, solve: bool, table: np.ndarray,
                        table_joints: np.ndarray, support: np.ndarray, G: np.ndarray, lower: np.ndarray,
                        upper: np.ndarray, rows: np.ndarray, margins: np.ndarray, multipliers: np.ndarray) -> int:
    """:func:`fused_wqp` with the velocity dampers of a CollisionConstraint (``geometry.pair_kernels.
    damper_rows``, from the State's pair table ``table`` / ``table_joints`` / ``support``) as hard rows
    ``G q̇ ≥ lower``: the active rows' count and the unprotected points' count go to the block collision_out,
    their pair rows to ``rows``, the multipliers of the dual method (``_dual_qp`` numbering: lower, upper bounds,
    then the rows' lower and upper sides; 2 nv + 2 len(G) values) to ``multipliers``. Solved by the dual
    active-set method when the unconstrained minimiser violates a row or bound: SOLVED_DUAL, or BREACHED (a pair
    inside d_s), INFEASIBLE or UNDECIDED for the caller (``tq.solve`` then relaxes and diagnoses)."""
    return _fused_step(q, oMi, Jw, ints, floats, work, dt, lam2, solve, table, table_joints, support, G, lower,
                       upper, rows, margins, multipliers)


@numba.njit(cache=True)
def _fused_step(q: np.ndarray, oMi: np.ndarray, Jw: np.ndarray, ints: np.ndarray, floats: np.ndarray,
                work: np.ndarray, dt: float, lam2: float, solve: bool, table: np.ndarray, table_joints: np.ndarray,
                support: np.ndarray, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, rows: np.ndarray,
                margins: np.ndarray, multipliers: np.ndarray) -> int:
    """The body of :func:`fused_wqp` and :func:`fused_wqp_collision` (an empty ``table``: no collision rows)."""
    nv = Jw.shape[1]
    T, M, F, C = ints[0], ints[1], ints[2], ints[3]
    for i in range(q.shape[0]):
        if not math.isfinite(q[i]):
            return BAD_Q
    task_kind = ints[ints[_I]:ints[_I] + T]
    task_index = ints[ints[_I + 1]:ints[_I + 1] + T]
    task_r0 = ints[ints[_I + 2]:ints[_I + 2] + T]
    task_r1 = ints[ints[_I + 3]:ints[_I + 3] + T]
    row_axis = ints[ints[_I + 4]:ints[_I + 4] + M]
    frame_joint = ints[ints[_I + 5]:ints[_I + 5] + F]
    frame_support = ints[ints[_I + 6]:ints[_I + 6] + F * nv].reshape((F, nv))
    frame_needs_rotation = ints[ints[_I + 7]:ints[_I + 7] + F]
    con_kind = ints[ints[_I + 8]:ints[_I + 8] + C]
    side = ints[ints[_I + 9]:ints[_I + 9] + nv]
    collision_out = ints[ints[_I + 10]:ints[_I + 10] + 2]
    task_weight = floats[ints[_P]:ints[_P] + T]
    task_cap = floats[ints[_P + 1]:ints[_P + 1] + T]
    row_gain = floats[ints[_P + 2]:ints[_P + 2] + M]
    frame_target = floats[ints[_P + 3]:ints[_P + 3] + F * 18].reshape((F, 18))
    row_target = floats[ints[_P + 4]:ints[_P + 4] + M]
    row_ff = floats[ints[_P + 5]:ints[_P + 5] + M]
    frame_local = floats[ints[_P + 6]:ints[_P + 6] + F * 12].reshape((F, 12))
    con_scalar = floats[ints[_P + 7]:ints[_P + 7] + C]
    con_vector = floats[ints[_P + 8]:ints[_P + 8] + C * nv].reshape((C, nv))
    q_min = floats[ints[_P + 9]:ints[_P + 9] + nv]
    q_max = floats[ints[_P + 10]:ints[_P + 10] + nv]
    collision = floats[ints[_P + 11]:ints[_P + 11] + 3]
    Jr = work[ints[_W]:ints[_W] + M * nv].reshape((M, nv))
    vel = work[ints[_W + 1]:ints[_W + 1] + M]
    w = work[ints[_W + 2]:ints[_W + 2] + M]
    err = work[ints[_W + 3]:ints[_W + 3] + M]
    lb = work[ints[_W + 4]:ints[_W + 4] + nv]
    ub = work[ints[_W + 5]:ints[_W + 5] + nv]
    H = work[ints[_W + 6]:ints[_W + 6] + nv * nv].reshape((nv, nv))
    f = work[ints[_W + 7]:ints[_W + 7] + nv]
    x = work[ints[_W + 8]:ints[_W + 8] + nv]
    placements = work[ints[_W + 9]:ints[_W + 9] + F * 12].reshape((F, 12))
    q_next = work[ints[_W + 10]:ints[_W + 10] + nv]
    J6 = work[ints[_W + 11]:ints[_W + 11] + 6 * nv].reshape((6, nv))  # scratch blocks: no allocation per call
    scratch = work[ints[_W + 12]:ints[_W + 12] + 18]
    previous = work[ints[_W + 13]:ints[_W + 13] + nv]  # zeros: no speed margins (reaction_time 0)
    position, rotation, feedforward = scratch[0:3], scratch[3:12].reshape((3, 3)), scratch[12:18]
    for t in range(T):
        r0, r1 = task_r0[t], task_r1[t]
        k = task_index[t]
        if task_kind[t] == KIND_FRAME:
            frame_kinematics(oMi, Jw, frame_joint[k], frame_local[k], frame_support[k], placements[k], J6)
            target = frame_target[k]
            for i in range(3):
                position[i] = target[i]
                for j in range(3):
                    rotation[i, j] = target[3 + 3 * i + j]
            for i in range(6):
                feedforward[i] = target[12 + i]
            frame_rows(J6, row_axis[r0:r1], placements[k], position, rotation, frame_needs_rotation[k] != 0,
                       feedforward, row_gain[r0:r1], task_cap[t], task_weight[t], Jr[r0:r1], vel[r0:r1], w[r0:r1],
                       err[r0:r1])
        else:
            for r in range(r0, r1):
                err[r] = row_target[r] - q[row_axis[r]]
            selection_rows(row_axis[r0:r1], err[r0:r1], row_ff[r0:r1], row_gain[r0:r1], task_cap[t],
                           task_weight[t], Jr[r0:r1], vel[r0:r1], w[r0:r1])
    for i in range(nv):
        lb[i], ub[i] = -math.inf, math.inf
    for c in range(C):
        if con_kind[c] == CON_JOINT_LIMITS:
            position_box(q, q_min, q_max, con_scalar[c], dt, con_vector[c], lb, ub)
        elif con_kind[c] == CON_VELOCITY_LIMITS:
            symmetric_box(con_vector[c], con_scalar[c], lb, ub)
    box = box_state(lb, ub) if C else 0
    if box == BOX_EMPTY:
        return EMPTY_BOX
    K = 0
    collision_out[0], collision_out[1] = 0, 0
    if table.shape[0]:  # the collision rows: a pair inside d_s goes to tq.solve (status "relaxed", "breached")
        d_s, d_i, xi = collision[0], collision[1], collision[2]
        for r in range(table.shape[0]):
            if table[r, 0] < d_s:
                return BREACHED
        K = damper_rows(table, table_joints, support, Jw, d_s, d_i, xi, G, lower, rows, previous, previous, 0.0,
                        margins)
        unprotected = 0
        for i in range(K):  # relaxed rows (|n^T J_o| ~ 0) inside d_s + margin: unprotected points
            if lower[i] == -math.inf and table[rows[i], 0] < d_s + margins[i]:
                unprotected += 1
        collision_out[0], collision_out[1] = K, unprotected
        if unprotected:
            return BREACHED
        total = 0.0
        for i in range(K):
            if lower[i] > -math.inf:
                total += lower[i]
            for c in range(nv):
                total += G[i, c]
        if not math.isfinite(total):  # NaN in the pair table: tq.solve names the bad rows
            return UNDECIDED
    if not solve:
        total = 0.0
        for r in range(M):
            total += vel[r] + w[r]
            for j in range(nv):
                total += Jr[r, j]
        return ROWS_READY if math.isfinite(total) else NOT_FINITE
    code = wqp_solve(Jr, vel, w, lam2, lb, ub, box != 0, G[:K], lower[:K], upper[:K], H, f, x)
    if code == NEED_QP:
        if K == 0:
            code = SOLVED_ACTIVE_SET if box_qp(H, f, lb, ub, x, side, 4 * nv + 8) else UNDECIDED
        else:  # the collision rows bind (or rows and bounds together)
            dual = dual_qp(H, x, G[:K], lower[:K], upper[:K], lb, ub, box != 0, multipliers[:2 * nv + 2 * K],
                           8 * (nv + K) + 16)
            code = SOLVED_DUAL if dual == DUAL_SOLVED else (INFEASIBLE if dual == DUAL_INFEASIBLE else UNDECIDED)
    if code != SOLVED_DUAL:
        for i in range(min(2 * nv + 2 * K, multipliers.shape[0])):
            multipliers[i] = 0.0
    if code >= 0:  # SOLVED, SOLVED_ACTIVE_SET or SOLVED_DUAL (the failure codes are negative)
        for i in range(nv):  # finite rows and a positive definite H give a finite x; overflow is left to tq.solve
            if not math.isfinite(x[i]):
                return UNDECIDED
            q_next[i] = q[i] + x[i] * dt  # q ⊕ q̇ dt where the joint's configuration space is a vector space
    return code


__all__ = [
    "BAD_Q",
    "BREACHED",
    "CON_COLLISION",
    "EMPTY_BOX",
    "FLOAT_BLOCKS",
    "HEADER",
    "INFEASIBLE",
    "INT_BLOCKS",
    "NOT_FINITE",
    "NOT_PD",
    "ROWS_READY",
    "SOLVED",
    "SOLVED_ACTIVE_SET",
    "SOLVED_DUAL",
    "UNDECIDED",
    "WORK_BLOCKS",
    "block_shapes",
    "box_qp",
    "frame_kinematics",
    "fused_wqp",
    "fused_wqp_collision",
]
