"""Smoke test of the benchmark entry point: it runs and prints valid JSON with the documented keys.

No timing is asserted (the numbers depend on the machine and its load).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("daqp")
ROOT = str(Path(__file__).resolve().parents[1])  # benchmarks/ lives beside taskqp/ in the source tree
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.run import main  # noqa: E402

CASE_KEYS = {"case", "library", "method", "backend", "obstacles", "median_us", "p90_us"}
RATIO_KEYS = {"pink_over_taskqp_a", "mink_over_taskqp_a", "mink_over_taskqp_b20", "taskqp_over_floor_a"}
PLACO_RATIOS = ("placo_over_taskqp_a", "placo_own_over_taskqp_a", "placo_over_taskqp_hqp2")


@pytest.fixture(scope="module")
def report() -> tuple[int, dict]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["--quick", "--json", "--steps", "20", "--warmup", "3", "--rounds", "2"])
    return code, json.loads(out.getvalue())


def test_runs_and_prints_json(report: tuple[int, dict]) -> None:
    code, data = report
    assert code == 0
    assert set(data) == {"versions", "cases", "ratios", "skipped"}


def test_case_entries_have_the_documented_fields(report: tuple[int, dict]) -> None:
    _, data = report
    assert data["cases"]
    for case in data["cases"]:
        assert set(case) == CASE_KEYS
        assert case["median_us"] > 0 and case["p90_us"] >= case["median_us"]
        assert isinstance(case["obstacles"], int)
    libraries = {c["library"] for c in data["cases"]}
    assert {"taskqp", "native"} <= libraries
    assert {c["case"] for c in data["cases"] if c["library"] == "taskqp"} >= {"a", "b", "c", "f"}


def test_ratios_and_versions(report: tuple[int, dict]) -> None:
    _, data = report
    assert set(data["ratios"]) >= RATIO_KEYS
    assert data["ratios"]["taskqp_over_floor_a"] is not None and math.isfinite(data["ratios"]["taskqp_over_floor_a"])
    peers = {c["library"] for c in data["cases"]}
    for key, lib in (("pink_over_taskqp_a", "pink"), ("mink_over_taskqp_a", "mink"), ("mink_over_taskqp_b20", "mink")):
        value = data["ratios"][key]
        assert (value is not None and value > 0) if lib in peers else value is None
    for name in ("taskqp", "pinocchio", "coal", "daqp", "proxsuite", "mink", "pink", "mujoco", "numpy", "cpu"):
        assert name in data["versions"]


def test_placo_ratios_are_numbers_or_null_with_a_reason(report: tuple[int, dict]) -> None:
    """With placo (the bench environment) its three ratios are positive; without it (the test environment)
    they are null and ``skipped`` says how to get placo."""
    _, data = report
    has_placo = any(c["library"] == "placo" for c in data["cases"])
    for key in PLACO_RATIOS:
        value = data["ratios"][key]
        assert (value is not None and value > 0) if has_placo else value is None
    if has_placo:
        assert "placo" not in data["skipped"] and data["versions"]["placo"]
    else:
        assert "make bench" in data["skipped"]["placo"]


def test_placo_mapping_gives_taskqp_velocity() -> None:
    """The mapping in benchmarks/placo_peer.py is an identity between two strictly convex QPs: placo's
    problem as its KinematicsSolver builds it (cost Σ w‖A x − b‖² + r‖x‖² on the displacement x with the whole
    task errors as b, limits q_min ≤ q + x ≤ q_max and |x| ≤ solver.dt·v_max), solved by daqp, moves the arm
    at α·x/dt = taskqp's "wqp" velocity, here at home for the first target, where a velocity limit binds."""
    import numpy as np
    from qpsolvers import solve_qp

    import taskqp as tq
    from benchmarks import placo_peer, scenario

    sc = scenario.build_scenario()
    m = placo_peer.mapping()
    q = sc.q_home
    state = tq.State(sc.robot, q)
    ee = tq.FrameTask("ee", gain=scenario.GAIN_EE)
    ee.set_target(sc.poses[0])
    posture = tq.PostureTask(sc.q_home, gain=scenario.GAIN_POSTURE, weight=scenario.WEIGHT_POSTURE)
    sol = tq.solve(state, [[ee, posture]], "wqp", damping=scenario.DAMPING, dt=scenario.DT,
                   constraints=[tq.JointLimits(m.joint_limit_gain, a_max=math.inf), tq.VelocityLimits()])
    assert sol.status == "ok" and sol.active  # a limit binds: the limits' mapping is exercised too
    task = ee.evaluate(state)
    J, e = task.jacobian, task.velocity / scenario.GAIN_EE  # the whole pose error (no feed-forward)
    e_q = sc.q_home - q
    nv = sc.robot.nv
    P = m.frame_weight * J.T @ J + (m.joints_weight + m.regularization) * np.eye(nv)
    c = -(m.frame_weight * J.T @ e + m.joints_weight * e_q)
    v_max = m.solver_dt * sc.robot.v_max
    x = solve_qp(P, c, lb=np.maximum(sc.robot.q_min - q, -v_max), ub=np.minimum(sc.robot.q_max - q, v_max),
                 solver="daqp")
    qdot_placo = m.alpha * x / scenario.DT
    assert np.max(np.abs(qdot_placo - sol.qdot)) < 1e-9 * max(1.0, float(np.max(np.abs(sol.qdot))))


def test_placo_missing_says_how_to_get_it() -> None:
    from benchmarks import placo_peer

    try:
        import placo  # noqa: F401
    except ImportError:
        reason = placo_peer.missing()
        assert reason is not None and "make bench" in reason
    else:
        assert placo_peer.missing() is None


def test_real_robot_cases_run_alone_with_either_clock() -> None:
    """``python -m benchmarks.real_robots`` times the lwr State case and the Panda cases and prints the four
    Panda ratios (numbers, since every case ran); skipped without example-robot-data."""
    from benchmarks import real_robots

    if not real_robots.available():
        pytest.skip("example-robot-data is not installed")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = real_robots.main(["--steps", "4", "--rounds", "2", "--warmup", "1", "--clock", "thread", "--no-peers"])
    text = out.getvalue()
    assert code == 0 and text.startswith("thread clock")
    assert "(panda, hulls)" in text and "+ self (lwr)" in text
    ratio_lines = [line for line in text.splitlines() if "within" in line and "of lwr" in line]
    assert len(ratio_lines) == 3 and all("—" not in line for line in ratio_lines)
