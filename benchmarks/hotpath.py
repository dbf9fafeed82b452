"""``python -m benchmarks.hotpath``: where the time of a taskqp step goes.

Two views of the (a)/(b) "wqp" step and of ``State.update`` + ``critical_points`` (lwr, 10 spheres):

* phases in context: the step is replayed call by call (the same library calls, in the order ``tq.solve``
  and ``qp_bridge.solve_qp`` make them) with a clock read between phases, so every phase is timed inside a
  real step (warm caches for the step as a whole, not for one function called in a tight loop, which
  under-reports Python code by 1.5–2×); medians over many steps, µs;
* cProfile of the real step, per function, tottime and cumtime in µs per step (the profiler inflates small
  Python calls: read the relative sizes there and the absolute times in the phases).

The replay mirrors taskqp's private helpers as they are now (``qp_bridge._hard``, ``_term``, ``_cache``,
``State._compute_distances`` ...); it is a diagnostic, not part of the benchmark.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import pstats
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

import taskqp as tq
from taskqp.constraints.base import StepContext
from taskqp.solvers import qp_bridge
from taskqp.solvers.qp import _check_damping, assemble_normal_equations

from . import cases as loops
from . import scenario as scen

_solve_module = importlib.import_module("taskqp.solve")  # ``taskqp.solve`` the attribute is the function


class Phases:
    """Accumulates named durations (ns) over steps; ``mark(name)`` closes the phase that started last."""

    def __init__(self) -> None:
        self.data: dict[str, list[int]] = {}
        self._clock = time.perf_counter_ns
        self._t = 0

    def start(self) -> None:
        self._t = self._clock()

    def mark(self, name: str) -> None:
        t = self._clock()
        self.data.setdefault(name, []).append(t - self._t)
        self._t = self._clock()

    def table(self, skip: int = 0) -> list[tuple[str, float]]:
        return [(name, float(np.median(v[skip:])) / 1e3) for name, v in self.data.items()]


def wqp_step_phases(sc: scen.Scenario, n_spheres: int, steps: int) -> list[tuple[str, float]]:
    """The (a) (``n_spheres`` = 0) or (b) "wqp" step replayed phase by phase, median µs per phase."""
    SV = _solve_module
    constraints = loops._limits() + ([tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)] if n_spheres else [])
    loop = loops.TaskqpLoop(sc, "wqp", n_spheres, constraints=constraints)
    for _ in range(100):
        loop.step()
    state, robot, model, data = loop.state, loop.robot, loop.robot.model, loop.state.data
    ph = Phases()
    sub = Phases()
    total = []
    for _ in range(steps):
        k = loop.k % sc.samples
        loop.k += 1
        t0 = time.perf_counter_ns()
        ph.start()
        # State.update
        q = robot.check_q(loop.q)
        ph.mark("State.update: robot.check_q (as_vector validation)")
        state.q = q
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        ph.mark("State.update: computeJointJacobians + updateFramePlacements (native)")
        state._compute_distances()
        state._cache.clear()
        ph.mark("State.update: _compute_distances (+ cache clear)")
        loop.ee.set_target(sc.poses[k], sc.twists[k])
        ph.mark("FrameTask.set_target(SE3, twist)")
        # tq.solve
        levels = SV.normalize_stack(loop.stack)
        lam = SV.positive(scen.DAMPING, "damping", allow_zero=True)
        dt = SV.positive(scen.DT, "dt")
        ph.mark("solve: method/stack/damping/dt checks")
        te = loop.ee.evaluate(state)
        ph.mark("solve: FrameTask.evaluate")
        tp = loop.posture.evaluate(state)
        ph.mark("solve: PostureTask.evaluate")
        terms = [[te, tp]]
        SV._check_terms(state, levels, terms)
        context = StepContext(dt, None)
        rows = [c.rows(state, context) for c in SV._check_constraints(loop.constraints)]
        ph.mark("solve: _check_terms + constraint rows")
        # qp_bridge.solve_qp ("wqp"): the real call (its own fast path, whatever it is now) ...
        qdot, status, active = qp_bridge.solve_qp(state, "wqp", levels, terms, rows, lam, None, {})
        ph.mark("solve_qp (as called by tq.solve)")
        # ... and, replayed after it on the same data, the pieces it is made of (not part of the total)
        t_sub = time.perf_counter_ns()
        _solve_qp_pieces(sub, state, levels, terms, rows, lam)
        t0 += time.perf_counter_ns() - t_sub
        ph.start()
        ok = bool(np.all(np.isfinite(qdot)))
        residuals = {task.name: float(np.linalg.norm(t.jacobian @ qdot - t.velocity))
                     for level, level_terms in zip(levels, terms, strict=True)
                     for task, t in zip(level, level_terms, strict=True)}
        halted = any(isinstance(task, SV.AvoidanceTask) and task.halts(state) for level in levels for task in level)
        SV.Solution(qdot, status if ok else "failed", residuals, active, "wqp", halted, 0.0, {})
        ph.mark("solve: isfinite + residuals + halted + Solution")
        loop.q = robot.integrate(loop.q, qdot, scen.DT)
        ph.mark("robot.integrate")
        total.append(time.perf_counter_ns() - t0)
    out = ph.table()
    out.append(("total of the replayed step", float(np.median(total)) / 1e3))
    out += [("  " + name, us) for name, us in sub.table()]
    real = loops.TaskqpLoop(sc, "wqp", n_spheres, constraints=constraints)
    out.append(("the real step (TaskqpLoop.step), for comparison", _median_step_us(real.step, steps)))
    return out


def _solve_qp_pieces(ph: Phases, state: tq.State, levels: list, terms: list, rows: list, lam: float) -> None:
    """The pieces of ``qp_bridge.solve_qp`` for "wqp" with bounds only or rows (its fast path: hard
    constraints stacked, normal equations, one warm workspace call, binding rows), each timed."""
    nv = state.robot.nv
    ph.start()
    hard = qp_bridge._hard(rows, state)
    ph.mark("solve_qp piece: _hard (stack rows, intersect bounds, LinearConstraints validation)")
    cache = qp_bridge._cache(state, "wqp", None)
    workspace = cache.get(0, nv, hard.m, 0, hard.lb is not None)
    ph.mark("solve_qp piece: _cache + workspace lookup")
    if hasattr(qp_bridge, "_fast_wqp"):  # the current fast path builds N, r inline
        N = np.zeros((nv, nv))
        N.flat[:: nv + 1] = lam * lam
        r = np.zeros(nv)
        for level_terms in terms:
            for t in level_terms:
                AtW = t.jacobian.T * t.weights
                N += AtW @ t.jacobian
                r += AtW @ t.velocity
        np.isfinite(N.sum() + r.sum())
        ph.mark("solve_qp piece: normal equations (per task AᵀW, AᵀWA, AᵀWb)")
    else:
        lsq = [qp_bridge._term(task, t) for task, t in zip(levels[0], terms[0], strict=True)]
        ph.mark("solve_qp piece: LSQTerm x2 (validation)")
        N, r = assemble_normal_equations(lsq, nv, _check_damping(lam))
        ph.mark("solve_qp piece: assemble_normal_equations")
    res = workspace.solve(N, -r, hard.G, hard.upper, hard.lower, hard.lb, hard.ub, check=False)
    ph.mark("solve_qp piece: DaqpWorkspace.solve (buffers + daqp update/solve + QPResult)")
    if res.ok:
        hard.active(res.x)
    ph.mark("solve_qp piece: LinearConstraints.active(x) (binding rows and bounds by name)")


def state_phases(sc: scen.Scenario, n_spheres: int, steps: int, influence: float = 0.4) -> list[tuple[str, float]]:
    """``State.update`` + ``critical_points`` replayed phase by phase, median µs per phase."""
    from taskqp.state import CriticalSet, _point_jacobians

    qs = _configurations(sc)
    state = tq.State(sc.robot, qs[0], sc.scene(n_spheres))
    model, data = state.model, state.data
    geom = scen.pin_collision_model(model, sc.spheres[:n_spheres])
    gdata = pin.GeometryData(geom)
    ph = Phases()
    total = []
    count = 0
    for i in range(steps):
        q = qs[i % len(qs)]
        t0 = time.perf_counter_ns()
        ph.start()
        q = state.robot.check_q(q)
        state.q = q
        ph.mark("update: robot.check_q (as_vector validation)")
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        ph.mark("update: computeJointJacobians + updateFramePlacements (native)")
        H = state._H
        oMi = data.oMi
        for slot, joint in enumerate(state._unique_joints):
            H[slot] = oMi[joint].homogeneous
        ph.mark("update: oMi[j].homogeneous into H (7 SE3 -> 4x4 conversions)")
        table = state._batched_point_pairs(H)
        ph.mark("update: _batched_point_pairs (numpy capsule-point distances)")
        (state._pair_distance, state._pair_point_robot, state._pair_point_obstacle, state._pair_normal,
         state._pair_joint, state._pair_obstacle_velocity, state._pair_links, state._pair_obstacles,
         state._pair_other_joint) = table
        state._cache.clear()
        ph.mark("update: table unpacking + cache clear")
        rows = np.flatnonzero(state._pair_distance < influence)
        links = [state._pair_links[r] for r in rows]
        obstacles = [state._pair_obstacles[r] for r in rows]
        args = (state._pair_distance[rows], state._pair_point_robot[rows], state._pair_point_obstacle[rows],
                state._pair_normal[rows], state._pair_obstacle_velocity[rows], state._J_world.copy(),
                state._support[state._pair_joint[rows]], state._support[state._pair_other_joint[rows]])
        ph.mark("critical_set: select rows, name lists, fancy-index copies, J copy")
        cs = CriticalSet(links, obstacles, *args)
        ph.mark("critical_set: CriticalSet.__init__ (jacobian_1d via _cross_rows)")
        J = _point_jacobians(cs._J_world, cs.point_robot, cs._mask)
        cs._jacobian = J
        ph.mark("points: _point_jacobians (K,3,nv)")
        pts = cs.points()
        count += len(pts)
        ph.mark("points: K CriticalPoint dataclass objects")
        total.append(time.perf_counter_ns() - t0)
    out = ph.table()
    out.append((f"  (K = {count / steps:.1f} critical points on average)", 0.0))
    out.append(("total of the replayed update + critical_points", float(np.median(total)) / 1e3))
    real = loops.StateLoop(sc.robot, sc.scene(n_spheres), qs, influence)
    out.append(("the real State.update + critical_points, for comparison", _median_step_us(real.step, steps)))

    def native() -> None:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        pin.computeDistances(geom, gdata)

    out.append((f"native floor: kinematics + updateGeometryPlacements + computeDistances ({7 * n_spheres} pairs)",
                _median_step_us(native, steps)))
    return out


def _configurations(sc: scen.Scenario, n: int = 200) -> np.ndarray:
    loop = loops.TaskqpLoop(sc, "wqp", 0, constraints=loops._limits())
    out = []
    for _ in range(n):
        loop.step()
        out.append(loop.q.copy())
    return np.array(out)


def _median_step_us(step: Callable[[], None], n: int) -> float:
    clock = time.perf_counter_ns
    for _ in range(100):
        step()
    t = np.empty(n)
    for i in range(n):
        t0 = clock()
        step()
        t[i] = clock() - t0
    return float(np.median(t)) / 1e3


def cprofile(step: Callable[[], None], n: int, top: int) -> str:
    """cProfile of ``n`` steps: the ``top`` functions by tottime, µs per step."""
    for _ in range(100):
        step()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(n):
        step()
    prof.disable()
    stats = pstats.Stats(prof)
    rows = []
    for (file, line, func), (_cc, ncalls, tottime, cumtime, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        short = file.split("/site-packages/")[-1].replace("/work/main/", "")
        rows.append((tottime, cumtime, ncalls, f"{short}:{line}({func})"))
    rows.sort(reverse=True)
    total = sum(r[0] for r in rows)
    lines = [f"cProfile, {n} steps: {1e6 * total / n:.1f} µs/step under the profiler", "",
             f"{'tottime µs/step':>16} {'cumtime µs/step':>16} {'calls/step':>10}  function"]
    for tottime, cumtime, ncalls, name in rows[:top]:
        lines.append(f"{1e6 * tottime / n:16.2f} {1e6 * cumtime / n:16.2f} {ncalls / n:10.1f}  {name}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the phase tables and the cProfile tables."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.hotpath", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000, help="replayed / profiled steps per view")
    p.add_argument("--top", type=int, default=30, help="functions listed by cProfile")
    args = p.parse_args(argv)
    sc = scen.build_scenario()
    for title, table in (("(a) wqp step, lwr, no obstacle", wqp_step_phases(sc, 0, args.steps)),
                         ("(b) wqp step, lwr, 10 spheres", wqp_step_phases(sc, 10, args.steps)),
                         ("State.update + critical_points(0.4), lwr, 10 spheres", state_phases(sc, 10, args.steps))):
        print(f"## phases in context: {title} (median µs)")
        for name, us in table:
            print(f"{us:9.2f}  {name}")
        print()
    loop = loops.TaskqpLoop(sc, "wqp", constraints=loops._limits())
    print("## (a) wqp step: " + cprofile(loop.step, args.steps, args.top))
    print()
    st = loops.StateLoop(sc.robot, sc.scene(10), _configurations(sc))
    print("## State.update + critical_points, lwr, 10 spheres: " + cprofile(st.step, args.steps, args.top))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
