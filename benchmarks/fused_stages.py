"""``python -m benchmarks.fused_stages [--collision]``: where the time of the fused (a) step goes (medians, µs,
interleaved); ``--collision``: the same for the (b) steps with collision rows (the Controller with 20 spheres and
``tq.solve`` with 10, see :func:`collision_breakdown`).

Stages of ``tq.Controller.step(q, integrate=True)`` on case (a) along the benchmark's circle: pinocchio's joint
kinematics (``computeJointJacobians``), the parameter check (``FusedRows.refresh``: version compares, the
parameters being pushed when set), the fused kernel (frame kinematics, rows, bounds, normal equations, solve and
integration) split into its solve part (the normal equations' Cholesky and, when bounds bind, the box active-set,
timed alone on the same buffers) and the rest (assembly), and the Python overhead of ``step`` (the whole step
minus the stages above). Also the loop's target update (``FrameTask.set_target``, which writes the target into
the kernel's parameters). Per-thread CPU time (``time.thread_time_ns``) of batches of calls: the machine's speed
varies between runs, and wall time counts other processes.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

import taskqp as tq
from taskqp.solvers import _dual_qp as dq
from taskqp.solvers import _fused_kernels as fk
from taskqp.solvers import _kernels as kern

from . import cases as loops
from . import scenario as scen


def stage_breakdown(steps: int = 2000, rounds: int = 20, batch: int = 20) -> dict[str, float]:
    """Median µs per stage (per-thread CPU time of ``batch`` calls, divided) over ``steps`` configurations of the
    (a) loop, the stages interleaved in ``rounds``."""
    sc = scen.build_scenario()
    loop = loops.FusedLoop(sc, "wqp", 0, loops._limits())
    ctl = loop.controller
    if not ctl.fused:  # pragma: no cover - case (a) is always fusable
        raise RuntimeError(f"case (a) did not fuse: {ctl.fell_back}")
    configurations, poses = [], []
    for _ in range(steps):
        poses.append(loop.k % sc.samples)
        configurations.append(loop.q.copy())
        loop.step()
    rows = ctl._rows
    work = rows.blocks
    x = work["x"]
    G, empty = np.zeros((0, ctl.robot.nv)), np.zeros(0)
    side = np.zeros(ctl.robot.nv, dtype=np.int64)
    model, data = ctl._model, ctl._data
    ints, floats, packed = rows.arguments
    times: dict[str, list[float]] = {k: [] for k in ("step", "kinematics", "parameters", "kernel", "solve",
                                                     "set_target")}
    per_round = max(steps // rounds, batch)
    for r0 in range(0, steps - batch + 1, per_round):
        for stage in times:
            for b0 in range(r0, min(r0 + per_round, steps) - batch + 1, batch):
                chunk = range(b0, b0 + batch)
                i = chunk[0]
                q = configurations[i]
                loop.ee.set_target(sc.poses[poses[i]], sc.twists[poses[i]])
                rows.refresh(q, model, data)
                pin.computeJointJacobians(model, data, q)
                if stage == "solve":
                    fk.fused_wqp(q, ctl._oMi, ctl._Jw, ints, floats, packed, ctl.dt, ctl._lam2, True)
                t = time.thread_time_ns()
                for _ in chunk:
                    if stage == "step":
                        ctl.step(q, integrate=True)
                    elif stage == "set_target":
                        loop.ee.set_target(sc.poses[poses[i]], sc.twists[poses[i]])
                    elif stage == "kinematics":
                        pin.computeJointJacobians(model, data, q)
                    elif stage == "parameters":
                        rows.refresh(q, model, data)
                    elif stage == "kernel":
                        fk.fused_wqp(q, ctl._oMi, ctl._Jw, ints, floats, packed, ctl.dt, ctl._lam2, True)
                    else:
                        if kern.wqp_solve(work["Jr"], work["vel"], work["w"], ctl._lam2, work["lb"], work["ub"],
                                          True, G, empty, empty, work["H"], work["f"], x) == kern.NEED_QP:
                            fk.box_qp(work["H"], work["f"], work["lb"], work["ub"], x, side, 4 * x.shape[0] + 8)
                times[stage].append((time.thread_time_ns() - t) / batch)
    med = {k: float(np.median(v)) / 1e3 for k, v in times.items()}
    return {"loop: set_target (Python + one compiled check and copy)": med["set_target"],
            "Controller.step(q, integrate=True)": med["step"], "kinematics": med["kinematics"],
            "parameters (version compares)": med["parameters"],
            "assembly (kernel minus solve)": med["kernel"] - med["solve"], "solve": med["solve"],
            "Python overhead of step": med["step"] - med["kinematics"] - med["parameters"] - med["kernel"]}


def _collision_constraints() -> list:
    return [*loops._limits(), tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)]


def collision_breakdown(steps: int = 2000, rounds: int = 20, batch: int = 20) -> dict[str, float]:
    """Median µs per stage of the (b) steps, per-thread CPU time of ``batch`` calls over ``steps`` configurations
    of each loop, interleaved in ``rounds``: ``tq.Controller.step(q, integrate=True)`` with 20 spheres (State.update,
    parameters, the fused kernel with the dampers, its solve part — the normal equations and the dual active-set
    method, timed alone on the same buffers — and the Python rest) and ``tq.solve`` with 10 spheres (the loop's
    ``State.update``, then the call, its fused kernel and the Python rest)."""
    sc = scen.build_scenario()
    fused = loops.FusedLoop(sc, "wqp", 20, _collision_constraints())
    general = loops.TaskqpLoop(sc, "wqp", 10, constraints=_collision_constraints())
    ctl = fused.controller
    if not ctl.fused:  # pragma: no cover - case (b) fuses
        raise RuntimeError(f"case (b) did not fuse: {ctl.fell_back}")
    state = ctl._collision_state
    assert state is not None
    rows = ctl._rows
    work = rows.blocks
    records = []  # per configuration: (q, pose index) of each loop
    for _ in range(steps):
        records.append((fused.q.copy(), fused.k % sc.samples, general.q.copy(), general.k % sc.samples))
        fused.step()
        general.step()
    problem = next(iter(tq.solvers.problem._PROBLEMS[general.state].values()))
    prows = problem.fused
    assert prows is not None
    ints, floats, packed = rows.arguments
    x0 = np.empty(ctl.robot.nv)
    stages = ("step", "update", "parameters", "run_state", "kernel", "solve", "solve_loop", "solve_update",
              "solve_call", "solve_kernel")
    times: dict[str, list[float]] = {k: [] for k in stages}
    per_round = max(steps // rounds, batch)
    for r0 in range(0, steps - batch + 1, per_round):
        for stage in stages:
            for b0 in range(r0, min(r0 + per_round, steps) - batch + 1, batch):
                q, k, qg, kg = records[b0]
                if stage.startswith("solve_"):
                    general.ee.set_target(sc.poses[kg], sc.twists[kg])
                    general.state.update(qg)
                    t = time.thread_time_ns()
                    for _ in range(batch):
                        if stage == "solve_loop":
                            general.q = qg
                            general.k = kg
                            general.step()
                        elif stage == "solve_update":
                            general.state.update(qg)
                        elif stage == "solve_call":
                            tq.solve(general.state, general.stack, "wqp", constraints=general.constraints,
                                     damping=scen.DAMPING, dt=scen.DT)
                        else:
                            prows.run_state(general.state, general.state._placements, scen.DT, ctl._lam2, True)
                    times[stage].append((time.thread_time_ns() - t) / batch)
                    continue
                fused.ee.set_target(sc.poses[k], sc.twists[k])
                rows.refresh(q, ctl._model, ctl._data)
                state.update(q)
                code = rows.run_state(state, state._placements, ctl.dt, ctl._lam2, True)
                K = int(work["collision_out"][0])
                G, lower, upper = rows._G[:K], rows._lower[:K], rows._upper[:K]
                multipliers = rows._multipliers[:2 * x0.shape[0] + 2 * K]
                args = (state.q, state._placements, state.data.J, ints, floats, packed, ctl.dt, ctl._lam2, True,
                        state._table, state._table_joints, state._support, rows._G, rows._lower, rows._upper,
                        rows._pair_rows, rows._margins, rows._multipliers)
                t = time.thread_time_ns()
                for _ in range(batch):
                    if stage == "step":
                        ctl.step(q, integrate=True)
                    elif stage == "update":
                        state.update(q)
                    elif stage == "parameters":
                        rows.refresh(q, ctl._model, ctl._data)
                    elif stage == "run_state":
                        rows.run_state(state, state._placements, ctl.dt, ctl._lam2, True)
                    elif stage == "kernel":
                        fk.fused_wqp_collision(*args)
                    elif kern.wqp_solve(work["Jr"], work["vel"], work["w"], ctl._lam2, work["lb"], work["ub"], True,
                                        G, lower, upper, work["H"], work["f"], x0) == kern.NEED_QP and K:
                        dq.dual_qp(work["H"], x0, G, lower, upper, work["lb"], work["ub"], True, multipliers,
                                   8 * (x0.shape[0] + K) + 16)
                times[stage].append((time.thread_time_ns() - t) / batch)
                del code
    med = {k: float(np.median(v)) / 1e3 for k, v in times.items()}
    return {"Controller (b, 20 spheres): step(q, integrate=True)": med["step"],
            "— State.update (kinematics, frame placements, pair table)": med["update"],
            "— parameters (version compares)": med["parameters"],
            "— fused kernel: assembly and dampers (kernel minus solve)": med["kernel"] - med["solve"],
            "— fused kernel: solve (normal equations; dual active-set when rows or bounds bind)": med["solve"],
            "— run_state's Python (hull refinement check, buffer check, the call)": med["run_state"] - med["kernel"],
            "— Python overhead of step": med["step"] - med["update"] - med["parameters"] - med["run_state"],
            "tq.solve loop (b, 10 spheres): update, set_target, solve, integrate": med["solve_loop"],
            "— State.update": med["solve_update"],
            "— tq.solve": med["solve_call"],
            "—— of which the fused kernel (run_state)": med["solve_kernel"],
            "—— of which Python (problem lookup, parameters, Solution)": med["solve_call"] - med["solve_kernel"]}


def main(argv: list[str] | None = None) -> int:
    stages = collision_breakdown() if "--collision" in (sys.argv[1:] if argv is None else argv) else stage_breakdown()
    print("| stage | median µs |\n|---|---:|")
    for name, value in stages.items():
        print(f"| {name} | {value:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
