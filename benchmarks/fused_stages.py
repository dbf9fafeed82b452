"""``python -m benchmarks.fused_stages``: where the time of the fused (a) step goes (medians, µs, interleaved).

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


def main() -> int:
    stages = stage_breakdown()
    print("| stage | median µs |\n|---|---:|")
    for name, value in stages.items():
        print(f"| {name} | {value:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
