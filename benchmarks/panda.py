"""Case "p": the Franka Panda of example-robot-data (collision meshes), against the bundled lwr and mink.

The Panda runs the lwr's problem (``scenario.build_scenario``: a 0.1 m circle around its home tool position,
spheres 6–16 cm from its links) with its tool frame ``panda_hand_tcp`` and its finger joints locked. mink loads
the same URDF into MuJoCo (finger joints fixed, visuals discarded; MuJoCo collides the convex hulls of meshes,
as taskqp does). The cases are skipped when example-robot-data (a test extra) is not installed.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from . import cases as loops
from . import scenario as scen

N_SPHERES = 10
STATE = "State.update + critical_points"


def available() -> bool:
    try:
        from taskqp.scenarios.real import example_robot_data_dir

        example_robot_data_dir()
    except Exception:  # any failure to find the data means: skip the Panda cases
        return False
    return True


def panda_cases(lwr: scen.Scenario, lwr_qs: np.ndarray, peers: bool, record: Any
                ) -> tuple[list[loops.Case], list[str]]:
    """The Panda cases (and the lwr self-collision case they are compared with); ``record`` replays a
    scenario's wqp loop (``run.recorded_configurations``)."""
    import taskqp as tq
    from taskqp.scenarios.real import load_example_robot

    if not available():
        return [], ["example-robot-data is not installed: the Panda cases (p) are skipped"]
    folder = Path(tempfile.mkdtemp(prefix="taskqp-bench-"))
    sc = scen.build_panda_scenario(folder)
    qs = record(sc)
    capsules = load_example_robot("panda", mesh="capsules")
    out = []

    def state_case(method: str, robot: tq.Robot, scene: tq.Scene, states: np.ndarray, self_collision: bool,
                   note: str) -> loops.Case:
        loop = loops.StateLoop(robot, scene, states, self_collision=self_collision)
        return loops.Case("p", "taskqp", method, "-", N_SPHERES, loop.step, note=note)

    out.append(state_case(f"{STATE} (panda, hulls)", sc.robot, sc.scene(N_SPHERES), qs, False,
                          "exact convex meshes (GJK), influence 0.4 m"))
    out.append(state_case(f"{STATE} (panda, capsules)", capsules, sc.scene(N_SPHERES), qs, False,
                          "fitted capsules containing the meshes"))
    out.append(state_case(f"{STATE} + self (panda, hulls)", sc.robot, sc.scene(N_SPHERES), qs, True,
                          f"{len(sc.robot.self_collision_pairs())} self pairs (SRDF)"))
    out.append(state_case(f"{STATE} + self (lwr)", lwr.robot, lwr.scene(N_SPHERES), lwr_qs, True,
                          f"{len(lwr.robot.self_collision_pairs())} self pairs"))
    collision = [*loops._limits(), tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)]
    loop = loops.TaskqpLoop(sc, "wqp", N_SPHERES, constraints=collision)
    out.append(loops.Case("p", "taskqp", "wqp", "daqp", N_SPHERES, loop.step, note="panda, + CollisionConstraint",
                          qdot=loop.last_qdot))
    notes = []
    if peers and loops_have_mink():
        for backend in ("daqp", "proxqp"):
            mink_loop = loops.MinkLoop(sc, backend, N_SPHERES)
            out.append(loops.Case("p", "mink", "solve_ik + CollisionAvoidanceLimit", backend, N_SPHERES,
                                  mink_loop.step, note="panda", failures=lambda m=mink_loop: m.failures))
    elif peers:
        notes.append("mink or mujoco is not installed: the Panda mink cases are skipped")
    return out, notes


def loops_have_mink() -> bool:
    try:
        import mink  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def _median(rows: list[dict[str, Any]], **match: Any) -> float | None:
    values = [r["median_us"] for r in rows if all(r.get(k) == v for k, v in match.items())]
    return min(values) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b <= 0 else a / b


def panda_ratios(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """Panda / lwr State ratios and mink / taskqp on the Panda."""
    lwr = _median(rows, case="f", library="taskqp", method=STATE, obstacles=N_SPHERES)
    p = {"case": "p", "library": "taskqp"}
    return {
        "panda_hull_state10_over_lwr": _ratio(_median(rows, **p, method=f"{STATE} (panda, hulls)"), lwr),
        "panda_capsule_state10_over_lwr": _ratio(_median(rows, **p, method=f"{STATE} (panda, capsules)"), lwr),
        "panda_self_state10_over_lwr_self": _ratio(_median(rows, **p, method=f"{STATE} + self (panda, hulls)"),
                                                   _median(rows, **p, method=f"{STATE} + self (lwr)")),
        "mink_over_taskqp_panda_b10": _ratio(_median(rows, case="p", library="mink"),
                                             _median(rows, **p, method="wqp")),
    }


def panda_goals(ratio: dict[str, float | None]) -> list[tuple[str, float | None, float, bool]]:
    """The issue's speed goals on the Panda: (text, value, threshold, at least?)."""
    return [
        ("Panda State.update + critical_points, 10 spheres, hulls, within 2× of lwr",
         ratio.get("panda_hull_state10_over_lwr"), 2.0, False),
        ("Panda State.update + critical_points, 10 spheres, capsules, within 1.3× of lwr",
         ratio.get("panda_capsule_state10_over_lwr"), 1.3, False),
        ("Panda with self-collision pairs within 3× of lwr with its self pairs",
         ratio.get("panda_self_state10_over_lwr_self"), 3.0, False),
        ("mink ≥ 4× taskqp wqp on the Panda (b) with 10 spheres", ratio.get("mink_over_taskqp_panda_b10"), 4.0, True),
    ]
