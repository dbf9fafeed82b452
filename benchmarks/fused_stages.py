"""``python -m benchmarks.fused_stages``: where the time of the fused (a) step goes (medians, µs, interleaved).

Stages of ``tq.Controller.step`` on case (a) along the benchmark's circle: pinocchio's joint kinematics
(``computeJointJacobians``), the copy of the task and constraint parameters into the kernel's arrays (Python),
the fused kernel (frame kinematics, rows, bounds, normal equations and solve) split into its solve part (the
normal equations' Cholesky and, when bounds bind, the box active-set, timed alone on the same buffers) and the
rest (assembly), and the Python overhead of ``step`` (the whole step minus the stages above). Also the two other
parts of the benchmark's loop step: the target update (``FrameTask.set_target``) and ``robot.integrate``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

from taskqp.solvers import _fused_kernels as fk
from taskqp.solvers import _kernels as kern
from taskqp.solvers.fused import FusedRows

from . import cases as loops
from . import scenario as scen


def stage_breakdown(steps: int = 2000, rounds: int = 20) -> dict[str, float]:
    """Median µs per stage over ``steps`` configurations of the (a) loop, the stages interleaved in rounds."""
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
    x = rows.x
    work = {name: view for name, view in zip(fk.WORK_BLOCKS, _work_views(rows), strict=True)}
    G, empty = np.zeros((0, ctl.robot.nv)), np.zeros(0)
    side = np.zeros(ctl.robot.nv, dtype=np.int64)
    times = {k: [] for k in ("step", "kinematics", "parameters", "kernel", "solve", "set_target", "integrate")}
    per_round = max(steps // rounds, 1)
    for r0 in range(0, steps, per_round):
        chunk = range(r0, min(r0 + per_round, steps))
        for stage in times:
            for i in chunk:
                q = configurations[i]
                loop.ee.set_target(sc.poses[poses[i]], sc.twists[poses[i]])
                if stage != "step":
                    rows.refresh(q, ctl._model, ctl._data)
                    pin.computeJointJacobians(ctl._model, ctl._data, q)
                t = time.perf_counter_ns()
                if stage == "step":
                    ctl.step(q)
                elif stage == "set_target":
                    loop.ee.set_target(sc.poses[poses[i]], sc.twists[poses[i]])
                elif stage == "integrate":
                    ctl.robot.integrate(q, x, scen.DT)
                elif stage == "kinematics":
                    pin.computeJointJacobians(ctl._model, ctl._data, q)
                elif stage == "parameters":
                    rows.refresh(q, ctl._model, ctl._data)
                elif stage == "kernel":
                    rows.run(q, ctl._oMi, ctl._Jw, ctl.dt, ctl._lam2, True)
                else:
                    rows.run(q, ctl._oMi, ctl._Jw, ctl.dt, ctl._lam2, True)
                    t = time.perf_counter_ns()
                    code = kern.wqp_solve(work["Jr"], work["vel"], work["w"], ctl._lam2, work["lb"], work["ub"],
                                          True, G, empty, empty, work["H"], work["f"], x)
                    if code == kern.NEED_QP:
                        fk.box_qp(work["H"], work["f"], work["lb"], work["ub"], x, side, 4 * x.shape[0] + 8)
                times[stage].append(time.perf_counter_ns() - t)
    med = {k: float(np.median(v)) / 1e3 for k, v in times.items()}
    return {"loop: set_target (Python)": med["set_target"], "loop: robot.integrate": med["integrate"],
            "Controller.step": med["step"], "kinematics": med["kinematics"], "parameters (Python)": med["parameters"],
            "assembly (kernel minus solve)": med["kernel"] - med["solve"], "solve": med["solve"],
            "Python overhead of step": med["step"] - med["kinematics"] - med["parameters"] - med["kernel"]}


def _work_views(rows: FusedRows) -> list[np.ndarray]:
    """The named work blocks of the fused rows' packed work array (Jr, vel, w, ... in WORK_BLOCKS order)."""
    shapes = fk.block_shapes(len(rows.tasks), int(rows.task_starts[-1]), len(rows._frame_names),
                             len(rows.constraints), rows.robot.nv)
    start = 4 + len(fk.INT_BLOCKS) + len(fk.FLOAT_BLOCKS)
    out = []
    for i, name in enumerate(fk.WORK_BLOCKS):
        o = int(rows._ints[start + i])
        out.append(rows._work[o:o + int(np.prod(shapes[name]))].reshape(shapes[name]))
    return out


def main() -> int:
    stages = stage_breakdown()
    print("| stage | median µs |\n|---|---:|")
    for name, value in stages.items():
        print(f"| {name} | {value:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
