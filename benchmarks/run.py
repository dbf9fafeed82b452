"""``python -m benchmarks [--quick] [--json] [--steps N]``: per-step timings of taskqp, pink, mink, placo and the floor.

All cases run in one process, interleaved: every round runs a slice of steps of each case in turn (the order
rotates between rounds), so that load from other processes and CPU frequency changes hit every case alike.
Each step is timed alone (``perf_counter_ns``, garbage collector paused within a slice); medians and 90th
percentiles are over the steps after warm-up. See ``scenario.py`` for the problem and the matched conventions,
``cases.py`` for what one step is, ``check.py`` for the velocity agreement check.
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from . import cases as loops
from . import placo_peer
from . import scenario as scen
from .panda import panda_cases, panda_goals, panda_ratios

FULL_STEPS, FULL_ROUNDS, FULL_WARMUP = 2000, 10, 200
QUICK_STEPS, QUICK_ROUNDS, QUICK_WARMUP = 200, 4, 30

_DISTRIBUTIONS = {"taskqp": "taskqp", "pinocchio": "pin", "coal": "coal", "daqp": "daqp", "proxsuite": "proxsuite",
                  "qpsolvers": "qpsolvers", "mink": "mink", "pink": "pin-pink", "mujoco": "mujoco",
                  "placo": "placo", "numpy": "numpy", "scipy": "scipy"}
_MODULES = {"taskqp": "taskqp", "pinocchio": "pinocchio", "coal": "coal", "daqp": "daqp", "proxsuite": "proxsuite",
            "qpsolvers": "qpsolvers", "mink": "mink", "pink": "pink", "mujoco": "mujoco", "placo": "placo",
            "numpy": "numpy", "scipy": "scipy"}


# -- environment ---------------------------------------------------------------------------------------------
def versions() -> dict[str, str | None]:
    """Installed versions of taskqp and the libraries it is compared with (None: not installed), plus the CPU."""
    out: dict[str, str | None] = {}
    for name, dist in _DISTRIBUTIONS.items():
        try:
            out[name] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            try:
                module = __import__(_MODULES[name])
                out[name] = str(getattr(module, "__version__", "unknown"))
            except ImportError:
                out[name] = None
    out["python"] = platform.python_version()
    out["cpu"] = cpu_model()
    return out


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo and the number of logical CPUs."""
    model = platform.processor() or "unknown"
    count = 0
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    count += 1
                    if count == 1:
                        model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return f"{model} ({count or '?'} logical CPUs)"


def _available(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


# -- the cases -----------------------------------------------------------------------------------------------
#: Labels of the closed forms run with their exact inverses (``robust=False``), and the ratios robust / exact of
#: the same run: the cost of the singularity-robust inverses (issue 16: at most 10 %). "wqp" has no closed-form
#: inverse to make robust (its Hessian is regularized by the damping in both cases).
EXACT = {"dls": "dls (exact inverses)", "ex": "ex (exact inverses)"}
ROBUST_COST = (("a", "dls", 0, "robust_over_exact_dls_a"), ("a", "ex", 0, "robust_over_exact_ex_a"),
               ("f", "ex", 10, "robust_over_exact_ex_f10"))


def build_cases(sc: scen.Scenario, qs: np.ndarray, peers: bool = True) -> tuple[list[loops.Case], list[str]]:
    """Every timed case (and notes on the ones that could not be built)."""
    import taskqp as tq

    notes: list[str] = []
    cases: list[loops.Case] = []
    urdf = str(scen.urdf_path())

    def taskqp_case(case: str, method: str, n: int, label: str, backend: str | None = None,
                    constraints: list | None = None, stack: str = "pose+posture", floor: str | None = None,
                    note: str = "", ratio: str | None = None, robust: bool = True) -> loops.Case:
        loop = loops.TaskqpLoop(sc, method, n, constraints=constraints, backend=backend, stack=stack, robust=robust)
        shown = (backend or "daqp") if method in ("wqp", "hqp") else "-"
        c = loops.Case(case, "taskqp", label, shown, n, loop.step, floor, note, loop.last_qdot)
        if ratio:
            c.extra["ratio"] = ratio
        return c

    def collision() -> list:
        return [*loops._limits(), tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)]

    # (d) the native floors first: the other cases name them
    def floor_case(key: str, method: str, n: int, qp_n: int | None, calls: int = 1, distances: bool = True,
                   robot: tq.Robot | None = None, robot_urdf: str = urdf, frame: str = "ee",
                   spheres: np.ndarray | None = None, states: np.ndarray | None = None,
                   frame_jacobian: bool = True) -> loops.Case:
        qp = loops.floor_qp(sc, qp_n) if qp_n is not None else None
        loop = loops.FloorLoop(robot or sc.robot, robot_urdf, frame, qs if states is None else states,
                               sc.spheres[:n] if spheres is None else spheres, qp, calls, distances, frame_jacobian)
        case = loops.Case("d", "native", method, "daqp" if qp is not None else "-", n, loop.step)
        case.extra["floor_key"] = key
        return case

    floors = {
        "a": floor_case("a", "kinematics + daqp", 0, 0),
        **{f"b{n}": floor_case(f"b{n}", "kinematics + distances + daqp", n, n) for n in scen.SPHERE_COUNTS},
        "hqp2": floor_case("hqp2", "kinematics + 2 daqp", 0, 0, calls=2),
        "hqp3": floor_case("hqp3", "kinematics + 3 daqp", 0, 0, calls=3),
        "hqp3-10": floor_case("hqp3-10", "kinematics + distances + 3 daqp", 10, 10, calls=3),
        "state10": floor_case("state10", "kinematics + distances", 10, None, frame_jacobian=False),
    }
    planar = tq.load_robot("planar5")
    planar_sphere = _planar_obstacle(planar)
    planar_qs = _planar_configurations(planar)
    floors["planar5"] = floor_case("planar5", "kinematics + distances (planar5)", 1, None, robot=planar,
                                   robot_urdf=str(scen.urdf_path().parent / "planar5.urdf"), frame="ee",
                                   spheres=planar_sphere[None], states=planar_qs, frame_jacobian=False)

    # (a) pose + posture + configuration and velocity limits
    cases.append(taskqp_case("a", "wqp", 0, "wqp", constraints=loops._limits(), floor="a"))
    cases.append(taskqp_case("a", "wqp", 0, "wqp", backend="proxqp", constraints=loops._limits(), floor="a",
                             ratio="taskqp_proxqp_over_floor_a"))
    cases.append(taskqp_case("a", "dls", 0, "dls", floor="a", note="closed form: no limits", ratio="dls_over_floor_a"))
    cases.append(taskqp_case("a", "ex", 0, "ex", stack="ex", floor="a", note="[[ee, posture], avoidance], no limits",
                             ratio="ex_over_floor_a"))
    cases.append(taskqp_case("a", "ex", 1, "ex", stack="ex", floor="b1", note="[[ee, posture], avoidance], no limits",
                             ratio="ex_1sphere_over_floor_b1"))
    # the same closed forms with their exact inverses (robust=False): what the singularity-robust ones cost
    cases.append(taskqp_case("a", "dls", 0, EXACT["dls"], floor="a", note="closed form, exact inverse: no limits",
                             robust=False))
    cases.append(taskqp_case("a", "ex", 0, EXACT["ex"], stack="ex", floor="a",
                             note="[[ee, posture], avoidance], exact inverses, no limits", robust=False))
    # (b) + collision avoidance against n spheres
    for n in scen.SPHERE_COUNTS:
        cases.append(taskqp_case("b", "wqp", n, "wqp", constraints=collision(), floor=f"b{n}"))
    # (c) hierarchies
    cases.append(taskqp_case("c", "hqp", 0, "hqp 2 levels", constraints=loops._limits(), stack="hqp2", floor="hqp2",
                             note="[ee] > [posture]", ratio="hqp2_over_floor"))
    cases.append(taskqp_case("c", "hqp", 0, "hqp 3 levels", constraints=loops._limits(), stack="hqp3", floor="hqp3",
                             note="[position] > [orientation] > [posture]", ratio="hqp3_over_floor"))
    cases.append(taskqp_case("c", "hqp", 10, "hqp 3 levels", constraints=loops._limits(), stack="hqp3-avoid",
                             floor="hqp3-10", note="[avoidance ≥] > [ee] > [posture]",
                             ratio="hqp3_avoid10_over_floor"))
    # fused steps (tq.Controller): (a), (b) with 20 spheres, hqp 3 levels without and with collision rows (10
    # spheres, against the hqp3-10 floor: kinematics, distances, 3 daqp calls); "fused" in the note says whether the
    # controller fused the stack or fell back to tq.solve
    def fused_case(case: str, method: str, n: int, constraints: list, stack: str, floor: str, ratio: str,
                   note: str) -> loops.Case:
        loop = loops.FusedLoop(sc, method, n, constraints, stack)
        how = "fused" if loop.controller.fused else f"tq.solve inside ({loop.controller.fell_back})"
        c = loops.Case(case, "taskqp", f"{method} Controller", "daqp", n, loop.step, floor,
                       f"{note}; {how}" if note else how, loop.last_qdot)
        c.extra["ratio"] = ratio
        return c

    cases.append(fused_case("a", "wqp", 0, loops._limits(), "pose+posture", "a", "fused_over_floor_a", ""))
    cases.append(fused_case("b", "wqp", 20, collision(), "pose+posture", "b20", "fused_b20_over_floor_b20", ""))
    cases.append(fused_case("c", "hqp", 0, loops._limits(), "hqp3", "hqp3", "fused_hqp3_over_floor",
                            "[position] > [orientation] > [posture]"))
    cases.append(fused_case("c", "hqp", 10, collision(), "hqp3", "hqp3-10", "fused_hqp3_collision10_over_floor",
                            "[position] > [orientation] > [posture] + CollisionConstraint"))
    # (f) foundation / tasks items
    state_loop = loops.StateLoop(sc.robot, sc.scene(10), qs)
    cases.append(loops.Case("f", "taskqp", "State.update + critical_points", "-", 10, state_loop.step, "state10",
                            "influence 0.4 m", extra={"ratio": "state_critical_points_lwr10_over_floor"}))
    planar_scene = tq.Scene([tq.Sphere(scen.SPHERE_RADIUS, planar_sphere, name="ball")])
    planar_loop = loops.StateLoop(planar, planar_scene, planar_qs)
    cases.append(loops.Case("f", "taskqp", "State.update + critical_points (planar5)", "-", 1, planar_loop.step,
                            "planar5", "influence 0.4 m", extra={"ratio": "state_critical_points_planar5_over_floor"}))
    cases.append(taskqp_case("f", "ex", 10, "ex", stack="ex-pose", floor="b10", note="[ee, avoidance]",
                             ratio="ex_pose_avoid10_over_floor_b10"))
    cases.append(taskqp_case("f", "ex", 10, EXACT["ex"], stack="ex-pose", floor="b10",
                             note="[ee, avoidance], exact inverses", robust=False))

    # (p) the Franka Panda with its meshes, against the lwr and mink
    panda, panda_notes = panda_cases(sc, qs, peers, recorded_configurations)
    cases.extend(panda)
    notes.extend(panda_notes)

    # peers
    if peers and _available("pink"):
        for backend in ("daqp", "proxqp"):
            loop = loops.PinkLoop(sc, backend)
            cases.append(loops.Case("a", "pink", "solve_ik", backend, 0, loop.step, failures=_failures(loop)))
        for n in scen.SPHERE_COUNTS:
            for backend in ("daqp", "proxqp"):
                loop = loops.PinkLoop(sc, backend, n)
                cases.append(loops.Case("b", "pink", "solve_ik + SelfCollisionBarrier", backend, n, loop.step,
                                        note="barrier on every (link, sphere) pair", failures=_failures(loop)))
    elif peers:
        notes.append("pink (pin-pink) is not installed: its cases are skipped")
    if peers and _available("mink") and _available("mujoco"):
        for backend in ("daqp", "proxqp"):
            loop = loops.MinkLoop(sc, backend)
            cases.append(loops.Case("a", "mink", "solve_ik", backend, 0, loop.step, failures=_failures(loop)))
        for n in scen.SPHERE_COUNTS:
            for backend in ("daqp", "proxqp"):
                loop = loops.MinkLoop(sc, backend, n)
                cases.append(loops.Case("b", "mink", "solve_ik + CollisionAvoidanceLimit", backend, n, loop.step,
                                        failures=_failures(loop)))
    elif peers:
        notes.append("mink or mujoco is not installed: the mink cases are skipped")
    if peers:  # placo: its own environment (`make bench`); a note says how to get it when it is missing
        cases.extend(placo_peer.cases(sc, qs))
        if placo_peer.missing():
            notes.append(f"{placo_peer.missing()}: the placo cases are skipped")
    cases.extend(floors.values())
    keys = [c.key for c in cases]
    assert len(set(keys)) == len(keys), "benchmark case keys must be unique"
    return cases, notes


def _failures(loop: loops.PinkLoop | loops.MinkLoop) -> Callable[[], int]:
    return lambda: loop.failures


def _planar_obstacle(robot: Any) -> np.ndarray:
    """One sphere 12 cm beside the middle of planar5's third link at home (in its plane)."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.q_home)
    s = robot.links[2]
    M = data.oMi[s.joint]
    a, b = M.act(s.a_local), M.act(s.b_local)
    axis = (b - a) / np.linalg.norm(b - a)
    side = np.cross([0.0, 0.0, 1.0], axis)
    return 0.5 * (a + b) + (s.radius + scen.SPHERE_RADIUS + 0.12) * side


def _planar_configurations(robot: Any, n: int = 200) -> np.ndarray:
    """planar5 configurations swinging around home (the state benchmarks need a q that changes)."""
    t = np.arange(n) / n * 2 * np.pi
    return robot.q_home[None] + 0.2 * np.sin(t)[:, None] * np.linspace(1.0, 0.5, robot.nq)[None]


def recorded_configurations(sc: scen.Scenario, steps: int = 200) -> np.ndarray:
    """The configurations of taskqp's "wqp" loop over one revolution (the floors and State cases replay them)."""
    loop = loops.TaskqpLoop(sc, "wqp", 0, constraints=loops._limits())
    out = []
    for _ in range(steps):
        loop.step()
        out.append(loop.q.copy())
    return np.array(out)


# -- timing --------------------------------------------------------------------------------------------------
def _time_slice(step: Callable[[], None], n: int, out: np.ndarray, start: int) -> None:
    clock = time.perf_counter_ns
    for i in range(start, start + n):
        t0 = clock()
        step()
        out[i] = clock() - t0


def measure(cases: list[loops.Case], steps: int, rounds: int, warmup: int, log: TextIO | None = None
            ) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Per-step times (ns) of every case: ``warmup`` steps each, then ``rounds`` interleaved rounds of
    ``ceil(steps / rounds)`` steps per case (the case order rotates each round). Failing cases are dropped."""
    rounds = max(1, min(rounds, steps))
    per = math.ceil(steps / rounds)
    failed: dict[str, str] = {}
    alive = []
    for c in cases:
        try:
            for _ in range(warmup):
                c.step()
            alive.append(c)
        except Exception as exc:  # a peer failing must not stop the others; reported in the output
            failed[c.key] = f"{type(exc).__name__}: {exc}"
    times = {c.key: np.empty(per * rounds) for c in alive}
    for r in range(rounds):
        shift = r % max(1, len(alive))
        for c in alive[shift:] + alive[:shift]:
            if c.key in failed:
                continue
            gc.collect()
            gc.disable()
            try:
                _time_slice(c.step, per, times[c.key], r * per)
            except Exception as exc:
                failed[c.key] = f"{type(exc).__name__}: {exc}"
            finally:
                gc.enable()
        if log is not None:
            print(f"  round {r + 1}/{rounds} done", file=log, flush=True)
    return {k: v for k, v in times.items() if k not in failed}, failed


# -- results -------------------------------------------------------------------------------------------------
def summarize(cases: list[loops.Case], times: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """One row per timed case: the JSON fields plus the keys used for the ratios."""
    rows = []
    for c in cases:
        t = times.get(c.key)
        if t is None:
            continue
        rows.append({"case": c.case, "library": c.library, "method": c.method, "backend": c.backend,
                     "obstacles": c.obstacles, "median_us": float(np.median(t)) / 1e3,
                     "p90_us": float(np.percentile(t, 90)) / 1e3, "_floor": c.floor,
                     "_floor_key": c.extra.get("floor_key"), "_note": c.note, "_ratio": c.extra.get("ratio")})
    return rows


def _median(rows: list[dict[str, Any]], **match: Any) -> float | None:
    values = [r["median_us"] for r in rows if all(r.get(k) == v for k, v in match.items())]
    return min(values) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b <= 0 else a / b


def ratios(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """The goal ratios (the faster backend of each peer) and the other comparisons of this run."""
    tq_a = _median(rows, case="a", library="taskqp", method="wqp", backend="daqp")
    floor = {r["_floor_key"]: r["median_us"] for r in rows if r["library"] == "native"}
    out: dict[str, float | None] = {
        "pink_over_taskqp_a": _ratio(_median(rows, case="a", library="pink"), tq_a),
        "mink_over_taskqp_a": _ratio(_median(rows, case="a", library="mink"), tq_a),
        "mink_over_taskqp_b20": _ratio(_median(rows, case="b", library="mink", obstacles=20),
                                       _median(rows, case="b", library="taskqp", method="wqp", obstacles=20)),
        "taskqp_over_floor_a": _ratio(tq_a, floor.get("a")),
    }
    for n in scen.SPHERE_COUNTS:
        tq_b = _median(rows, case="b", library="taskqp", method="wqp", obstacles=n)
        out[f"pink_over_taskqp_b{n}"] = _ratio(_median(rows, case="b", library="pink", obstacles=n), tq_b)
        if n != 20:
            out[f"mink_over_taskqp_b{n}"] = _ratio(_median(rows, case="b", library="mink", obstacles=n), tq_b)
        out[f"taskqp_over_floor_b{n}"] = _ratio(tq_b, floor.get(f"b{n}"))
    fused_a = _median(rows, case="a", library="taskqp", method="wqp Controller")
    out["wqp_over_fused_a"] = _ratio(tq_a, fused_a)
    # placo against the faster taskqp path on the same problem: the fused Controller when it ran, else tq.solve
    fastest_a = min((t for t in (tq_a, fused_a) if t is not None), default=None)
    out["placo_over_taskqp_a"] = _ratio(_median(rows, case="a", library="placo", method=placo_peer.MATCHED_A),
                                        fastest_a)
    out["placo_own_over_taskqp_a"] = _ratio(_median(rows, case="a", library="placo", method=placo_peer.OWN_A),
                                            fastest_a)
    out["placo_over_taskqp_hqp2"] = _ratio(_median(rows, case="c", library="placo", method=placo_peer.TWO_LEVEL),
                                           _median(rows, case="c", library="taskqp", method="hqp 2 levels"))
    peers = [x for x in (out["pink_over_taskqp_a"], out["mink_over_taskqp_a"]) if x is not None]
    out["faster_peer_over_taskqp_a"] = min(peers) if peers else None
    for r in rows:
        if r["_ratio"]:
            out[r["_ratio"]] = _ratio(r["median_us"], floor.get(r["_floor"]))
    out.update(panda_ratios(rows))
    for case, method, obstacles, key in ROBUST_COST:
        out[key] = _ratio(_median(rows, case=case, library="taskqp", method=method, obstacles=obstacles),
                          _median(rows, case=case, library="taskqp", method=EXACT[method], obstacles=obstacles))
    return out


def _fmt(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def markdown(rows: list[dict[str, Any]], ratio: dict[str, float | None], info: dict[str, Any]) -> str:
    """The report: versions, CPU, the table, the goals, the velocity agreement, notes."""
    v = info["versions"]
    lines = ["# taskqp benchmark", "",
             f"CPU: {v.get('cpu')}; Python {v.get('python')}; {info['steps']} timed steps per case after "
             f"{info['warmup']} warm-up steps, interleaved in {info['rounds']} rounds; wall time {info['wall']:.0f} s.",
             "", "Versions: " + ", ".join(f"{k} {v[k]}" for k in _DISTRIBUTIONS if v.get(k) is not None), "",
             "| case | library | method | backend | obstacles | median µs | p90 µs | peer / taskqp | × floor |",
             "|---|---|---|---|---|---:|---:|---:|---:|"]
    floor = {r["_floor_key"]: r["median_us"] for r in rows if r["library"] == "native"}
    for r in rows:
        peer = "—"
        if r["library"] in ("pink", "mink", "placo"):
            ref = _median(rows, case=r["case"], library="taskqp", backend="daqp", obstacles=r["obstacles"],
                          method="hqp 2 levels" if r["case"] == "c" else "wqp")
            peer = _fmt(_ratio(r["median_us"], ref))
        over = _fmt(_ratio(r["median_us"], floor.get(r["_floor"]))) + f" ({r['_floor']})" if r["_floor"] else "—"
        method = r["method"] + (f" — {r['_note']}" if r["_note"] else "")
        if r["library"] == "native":
            method += f" [floor {r['_floor_key']}]"
        lines.append(f"| {r['case']} | {r['library']} | {method} | {r['backend']} | {r['obstacles']} | "
                     f"{r['median_us']:.1f} | {r['p90_us']:.1f} | {peer} | {over} |")
    lines += ["", "Foundation/tasks speed items (same run):", "", "| item | median µs | floor | floor µs | × floor |",
              "|---|---:|---|---:|---:|"]
    items = [("State.update + critical_points, lwr, 10 spheres", dict(case="f", obstacles=10,
                                                                      method="State.update + critical_points")),
             ("State.update + critical_points, planar5, 1 sphere",
              dict(case="f", method="State.update + critical_points (planar5)")),
             ("full \"ex\" step, lwr: update, pose task, avoidance against 10 spheres", dict(case="f", method="ex")),
             ("\"dls\" pose + posture step", dict(case="a", method="dls")),
             ("\"wqp\" + CollisionConstraint, 10 spheres (70 candidate rows)",
              dict(case="b", library="taskqp", obstacles=10)),
             ("\"hqp\" with 3 levels (position > orientation > posture)", dict(case="c", method="hqp 3 levels",
                                                                               obstacles=0))]
    for text, match in items:
        found = [r for r in rows if r["library"] == "taskqp" and all(r.get(k) == v for k, v in match.items())]
        if found:
            r = found[0]
            f_us = floor.get(r["_floor"])
            lines.append(f"| {text} | {r['median_us']:.1f} | {r['_floor']} | {_fmt(f_us, 1)} | "
                         f"{_fmt(_ratio(r['median_us'], f_us))} |")
    lines += ["", "Goals (median ratios, faster backend of each peer; floors of the same run):", ""]
    planar = _median(rows, case="f", library="taskqp", method="State.update + critical_points (planar5)")
    goals = [  # (text, value, threshold, True when the value must be at least the threshold)
        ("faster of pink/mink ≥ 2× taskqp wqp on (a)", ratio.get("faster_peer_over_taskqp_a"), 2.0, True),
        ("mink ≥ 4× taskqp wqp on (b) with 20 spheres", ratio.get("mink_over_taskqp_b20"), 4.0, True),
        ("State.update + critical_points, lwr, 10 spheres, ≤ 4× its floor",
         ratio.get("state_critical_points_lwr10_over_floor"), 4.0, False),
        ("State.update + critical_points, planar5, 1 sphere, < 10 µs (µs)", planar, 10.0, False),
        ("taskqp wqp within 5× of the native floor on (a)", ratio.get("taskqp_over_floor_a"), 5.0, False),
        ("\"hqp\" with 3 levels within 5× of its floor", ratio.get("hqp3_over_floor"), 5.0, False),
        ("\"wqp\" + CollisionConstraint, 10 spheres, within 5× of its floor", ratio.get("taskqp_over_floor_b10"),
         5.0, False), *panda_goals(ratio),
        *((f"robust inverses cost ≤ 10 % on \"{m}\" ({c}{f', {n} spheres' if n else ''}): robust / exact",
           ratio.get(key), 1.1, False) for c, m, n, key in ROBUST_COST)]
    for text, value, goal, at_least in goals:
        met = None if value is None else (value >= goal if at_least else value <= goal)
        status = "n/a" if met is None else ("met" if met else "NOT met")
        lines.append(f"- {text}: {_fmt(value)} → {status}")
    lines.append(f"- pink/taskqp (a) {_fmt(ratio['pink_over_taskqp_a'])}, mink/taskqp (a) "
                 f"{_fmt(ratio['mink_over_taskqp_a'])}")
    lines.append(f"- placo/taskqp (a) {_fmt(ratio.get('placo_over_taskqp_a'))} (own conventions "
                 f"{_fmt(ratio.get('placo_own_over_taskqp_a'))}), placo 2 levels / taskqp hqp 2 levels "
                 f"{_fmt(ratio.get('placo_over_taskqp_hqp2'))}")
    if info.get("agreement"):
        lines += ["", "Velocity agreement (same q and target, no feed-forward, daqp):", "", *info["agreement"]]
    lines += ["", "Notes:", "",
              "- One step = state/configuration update from the new q + target update + solve + integration. "
              "taskqp's frame task gets the target's velocity as feed-forward; mink and pink have none.",
              "- Matched problem: α = K·dt (K = 10/s pose, 1/s posture), cost = √weight (posture weight 1e-2), "
              "peer damping = λ² (λ = 1e-3), joint-limit gain 0.5 and velocity limits in all three; collision "
              "d_s = 0.05 m, d_i = 0.3 m, ξ = 0.5 m/s (mink gain ξ·dt²/(d_i − d_s), pink barrier gain "
              "ξ/(d_i − d_s) on every pair, safe-displacement gain 0).",
              f"- {placo_peer.mapping().describe()} (benchmarks/placo_peer.py).",
              "- Floors time native calls only: pinocchio computeJointJacobians + updateFramePlacement + "
              "getFrameJacobian, updateGeometryPlacements + computeDistances on the same (link, sphere) pairs, "
              "and daqp.solve (cold) on taskqp's QP at home built beforehand; hqp floors call daqp once per level.",
              *[f"- {n}" for n in info.get("notes", [])]]
    if info.get("failed"):
        lines += ["", "Failed cases:", "", *[f"- {k}: {m}" for k, m in info["failed"].items()]]
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help=f"{QUICK_STEPS} steps in {QUICK_ROUNDS} rounds (< 1 min)")
    p.add_argument("--json", action="store_true", help="print JSON (versions, cases, ratios) instead of markdown")
    p.add_argument("--steps", type=int, default=None, help=f"timed steps per case (default {FULL_STEPS})")
    p.add_argument("--rounds", type=int, default=None, help="interleaved rounds")
    p.add_argument("--warmup", type=int, default=None, help="warm-up steps per case")
    p.add_argument("--no-peers", action="store_true", help="skip pink, mink and placo")
    p.add_argument("--no-check", action="store_true", help="skip the velocity agreement check")
    args = p.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        p.error("--steps must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print markdown (or JSON with ``--json``); return the exit status."""
    args = parse_args(argv)
    steps = args.steps or (QUICK_STEPS if args.quick else FULL_STEPS)
    rounds = args.rounds or (QUICK_ROUNDS if args.quick else FULL_ROUNDS)
    warmup = args.warmup if args.warmup is not None else min(QUICK_WARMUP if args.quick else FULL_WARMUP, steps)
    log = sys.stderr
    start = time.perf_counter()
    print("building the scenario and the cases ...", file=log, flush=True)
    sc = scen.build_scenario()
    qs = recorded_configurations(sc)
    cases, notes = build_cases(sc, qs, peers=not args.no_peers)
    agreement: list[str] = []
    if not args.no_check and not args.no_peers and _available("pink") and _available("mink"):
        from . import check

        check_steps = 200 if steps >= 200 else 40
        for n, small in ((0, False), (0, True), (10, False), (20, False)):
            agreement.append(check.agreement(sc, n, small_error=small, steps=check_steps).line())
    if not args.no_check and not args.no_peers and not placo_peer.missing():
        agreement += placo_peer.agreement(sc, steps=200 if steps >= 200 else 40)
    print(f"timing {len(cases)} cases: {steps} steps each in {rounds} rounds after {warmup} warm-up steps ...",
          file=log, flush=True)
    times, failed = measure(cases, steps, rounds, warmup, log)
    rows = summarize(cases, times)
    for c in cases:
        if c.failures is not None and c.failures() and c.key in times:
            failure = c.extra.get("failure", "solve_ik raised NoSolutionFound")
            notes.append(f"{c.library} {c.method} {c.backend}, {c.obstacles} spheres: {failure} "
                         f"on {c.failures()} of {warmup + len(times[c.key])} steps (those steps are timed too; the "
                         f"loop holds still)")
    ratio = ratios(rows)
    v = versions()
    if args.json:
        public = [{k: round(r[k], 2) if k.endswith("_us") else r[k]
                   for k in ("case", "library", "method", "backend", "obstacles", "median_us", "p90_us")} for r in rows]
        ratio = {k: None if x is None else round(x, 3) for k, x in ratio.items()}
        for line in agreement:
            print(line, file=log)
        for key, msg in failed.items():
            print(f"failed: {key}: {msg}", file=log)
        for note in notes:
            print(f"note: {note}", file=log)
        skipped = {} if args.no_peers or not placo_peer.missing() else {"placo": placo_peer.missing()}
        print(json.dumps({"versions": v, "cases": public, "ratios": ratio, "skipped": skipped}, indent=1))
    else:
        info = {"versions": v, "steps": len(next(iter(times.values()))) if times else 0, "warmup": warmup,
                "rounds": rounds, "wall": time.perf_counter() - start, "agreement": agreement, "notes": notes,
                "failed": failed}
        print(markdown(rows, ratio, info))
    taskqp_failed = [k for k in failed if "|taskqp|" in k]
    return 1 if taskqp_failed else 0
