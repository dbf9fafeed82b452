"""Infeasible never means frozen: when the collision rows cannot all hold, "wqp" and "hqp" move the arm away.

Closed loops on lwr with joint and velocity limits and a CollisionConstraint (d_s = 5 cm): a sphere placed 2 cm
inside the elbow link, and a sphere driven into the elbow faster than the velocity limits let the arm retreat.
While a pair is below d_s, every step's status is "relaxed" or "unprotected" (never "ok"), q̇ is never zero and
the closest point moves away from the sphere; the distance grows within 50 ms once the sphere stops.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import taskqp as tq
from taskqp.constraints import Constraint, ConstraintRows, StepContext

D_S, D_I, DT = 0.05, 0.3, 0.005
LINK = "lwr_link_4"


@functools.cache
def lwr() -> tq.Robot:
    return tq.load_robot("lwr")


def pair(state: tq.State, link: str = LINK) -> tq.state.CriticalPoint:
    return next(cp for cp in state.critical_points(1.0) if cp.link == link)


def sphere_at_depth(depth: float, direction: np.ndarray, radius: float = 0.05) -> tuple[tq.Scene, tq.State]:
    """A sphere on ``direction`` from the elbow link whose signed distance to it is ``depth`` (m)."""
    r = lwr()
    start = tq.State(r, r.q_home).frame_position(LINK)
    t = 0.3
    for _ in range(4):  # the distance is linear in t along the normal
        scene = tq.Scene([tq.Sphere(radius, start + t * direction, name="ball")])
        state = tq.State(r, r.q_home, scene)
        t -= pair(state).distance - depth
    scene = tq.Scene([tq.Sphere(radius, start + t * direction, name="ball")])
    return scene, tq.State(r, r.q_home, scene)


def controller(state: tq.State, method: str) -> tuple[list, list]:
    ee = tq.FrameTask("ee", gain=5.0)
    ee.set_target(state.frame_pose("ee"))  # hold the tool: the avoidance must come from the constraint
    posture = tq.PostureTask(lwr().q_home, weight=1e-2)
    stack = [[ee, posture]] if method == "wqp" else [ee, posture]
    constraints = [tq.JointLimits(), tq.VelocityLimits(scale=0.3), tq.CollisionConstraint(D_S, D_I, 0.5)]
    return stack, constraints


def step_checks(state: tq.State, sol: tq.Solution) -> None:
    """While some pair is below d_s: not "ok", not frozen, and the deepest point moves away from the sphere."""
    d, link, _ = state.min_distance()
    if d >= D_S:
        return
    assert sol.status in ("relaxed", "unprotected"), (sol.status, d, link)
    assert np.abs(sol.qdot).max() > 1e-4, "the arm stands still inside the safety distance"
    cp = pair(state, link)
    assert float((cp.jacobian_1d @ sol.qdot)[0]) > 0.0, (link, d)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_sphere_inside_the_elbow_pushes_the_arm_away(method: str) -> None:
    """Sphere 2 cm inside the elbow link: the distance grows within 50 ms and keeps growing while below d_s."""
    _, state = sphere_at_depth(-0.02, np.array([0.0, 1.0, 0.0]))
    stack, constraints = controller(state, method)
    r = lwr()
    q = r.q_home.copy()
    distances = []
    for _ in range(40):  # 200 ms
        state.update(q)
        distances.append(pair(state).distance)
        sol = tq.solve(state, stack, method, constraints=constraints, dt=DT)
        step_checks(state, sol)
        q = r.integrate(q, sol.qdot, DT)
    assert distances[0] == pytest.approx(-0.02, abs=1e-6)
    assert distances[10] > distances[0] + 1e-3  # within 50 ms
    assert distances[-1] > distances[10]


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_sphere_driven_into_the_elbow_faster_than_the_arm_retreats(method: str) -> None:
    """A sphere at 1 m/s into the elbow (the limited arm retreats more slowly) for 80 ms, then at rest: every
    step below d_s moves away, and the distance grows within 50 ms of the sphere stopping."""
    direction = np.array([0.0, 1.0, 0.0])
    scene, state = sphere_at_depth(D_S + 0.03, direction)
    stack, constraints = controller(state, method)
    r = lwr()
    q = r.q_home.copy()
    ball = scene["ball"]
    speed = 1.0
    distances = []
    for k in range(60):  # 300 ms
        moving = k < 16
        ball.velocity = -speed * direction if moving else np.zeros(3)
        if moving:
            ball.position = ball.position - speed * DT * direction
        state.update(q)
        distances.append(pair(state).distance)
        sol = tq.solve(state, stack, method, constraints=constraints, dt=DT)
        step_checks(state, sol)
        q = r.integrate(q, sol.qdot, DT)
    stop = 16
    assert min(distances[:stop + 1]) < D_S  # the sphere did get inside the safety distance
    assert distances[stop + 10] > distances[stop] + 1e-3  # away within 50 ms of the sphere stopping


class Blind(Constraint):
    """A constraint whose rows cannot protect one point (as a CollisionConstraint on a fixed base link)."""

    name = "blind"

    def rows(self, state: tq.State, context: StepContext) -> ConstraintRows:
        point = {"link": "lwr_link_0", "obstacle": "ball", "distance": 0.01}
        return ConstraintRows(np.zeros((0, state.robot.nv)), np.zeros(0), np.zeros(0), [], unprotected=[point])


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_unprotected_points_give_status_unprotected(method: str) -> None:
    """A constraint's ``unprotected`` points turn an optimal solve into "unprotected", named in ``info`` and in
    the report, on the kept and the fresh problem alike."""
    r = lwr()
    state = tq.State(r, r.q_home)
    stack, _ = controller(state, method)
    for reuse in (True, False):
        sol = tq.solve(state, stack, method, constraints=[tq.VelocityLimits(), Blind()], reuse=reuse)
        assert sol.status == "unprotected" and not sol.ok
        assert sol.info["unprotected"][0]["link"] == "lwr_link_0"
        assert "UNPROTECTED lwr_link_0-ball" in sol.report()


@pytest.mark.parametrize("method", ["wqp", "hqp"])
@pytest.mark.parametrize("excess", [1e-13, 0.5])
def test_position_bounds_are_relaxed_joint_by_joint_by_the_least_amount(method: str, excess: float) -> None:
    """Joint 4 moves towards its upper limit ``excess`` rad/s faster than its braking curve allows, so its
    position bound lies below its acceleration bound (an empty box). The joint brakes as hard as it may
    (q̇ = q̇_prev − a_max dt), the other joints keep their position bounds, and only a real excess is reported."""
    r = lwr()
    q = r.q_home.copy()
    q[3] = r.q_max[3] - 0.05
    limits = tq.JointLimits()
    dt = 0.002
    braking = limits.rows(tq.State(r, q), StepContext(dt, np.zeros(r.nv))).ub[3]  # speed of the braking curve
    previous = np.zeros(r.nv)
    previous[3] = braking + r.a_max[3] * dt + excess
    target = q.copy()
    target[3] += 1.0  # the posture pulls joint 4 on, past its limit
    posture = tq.PostureTask(target, gain=50.0)
    sol = tq.solve(tq.State(r, q), [[posture]] if method == "wqp" else [posture], method=method, dt=dt,
                   constraints=[limits, tq.VelocityLimits(), tq.AccelerationLimits()], qdot_previous=previous)
    assert sol.qdot[3] == pytest.approx(previous[3] - r.a_max[3] * dt, abs=1e-9)
    others = np.arange(r.nv) != 3
    assert np.all(np.abs(sol.qdot[others] - previous[others]) <= r.a_max[others] * dt * (1 + 1e-9))
    if excess > 1e-9:
        assert sol.status == "relaxed" and "joint_limits" in sol.info["relaxed"]
        assert list(sol.info["relaxed_joints"]) == [r.joint_names[3]]
        assert sol.info["relaxed_joints"][r.joint_names[3]] == pytest.approx(excess, rel=1e-6)
    else:  # a rounding-level overlap is no relaxation
        assert "joint_limits" not in sol.info.get("relaxed", [])


def test_the_least_violation_gives_up_rate_on_the_pairs_with_room_to_spare() -> None:
    """When the collision rows cannot all hold, their slacks weigh max(1, URGENCY_SCALE / (d − d_s +
    URGENCY_FLOOR)): a pair about to reach d_s keeps more of its rate than one with room to spare. Two rows asking
    opposite rates of one joint limited to ±0.5 rad/s: equal weights split the violation (q̇ = 0); weights 5 and 1
    give the first row all the joint can do."""
    from taskqp.solvers.backends import WorkspaceCache
    from taskqp.solvers.problem import _least_violation

    cache = WorkspaceCache()  # the default backend
    G, lower, upper = np.array([[1.0], [-1.0]]), np.array([1.0, 1.0]), np.full(2, np.inf)
    lb, ub = np.array([-0.5]), np.array([0.5])
    even, hit = _least_violation(G, lower, upper, lb, ub, True, cache)
    assert abs(even[0]) < 1e-6 and hit.all()
    urgent, _ = _least_violation(G, lower, upper, lb, ub, True, cache, np.array([5.0, 1.0]))
    assert urgent[0] == pytest.approx(0.5, abs=1e-6)


def test_collision_rows_weigh_their_slack_by_how_close_the_pair_is_to_d_s() -> None:
    """``CollisionConstraint.rows(...).relax_weights``: 1 for a pair with URGENCY_SCALE − URGENCY_FLOOR or more
    to spare above d_s, then growing as 1/(d − d_s + URGENCY_FLOOR) to URGENCY_SCALE / URGENCY_FLOOR at d_s and
    inside it."""
    from taskqp.constraints.collision import URGENCY_FLOOR, URGENCY_SCALE

    direction = np.array([0.0, 1.0, 0.0])
    constraint = tq.CollisionConstraint(D_S, D_I, 0.5)
    distances = (-0.01, D_S, D_S + 0.02, D_S + 0.1, D_I - 0.01)
    weights = []
    for depth in distances:
        _, state = sphere_at_depth(depth, direction)
        rows = constraint.rows(state, StepContext(DT, None))
        k = rows.names.index(f"collision:{LINK}-ball")
        weights.append(float(rows.relax_weights[k]))
    expected = [max(1.0, URGENCY_SCALE / (max(d - D_S, 0.0) + URGENCY_FLOOR)) for d in distances]
    np.testing.assert_allclose(weights, expected, rtol=1e-6)
    assert weights[0] == weights[1] > weights[2] > weights[3] >= weights[4] >= 1.0


class Opposed(Constraint):
    """Two rows asking opposite rates of joint 1 beyond its velocity limit, with the given slack weights."""

    name = "opposed"

    def __init__(self, weights: np.ndarray | None) -> None:
        self.weights = weights

    def rows(self, state: tq.State, context: StepContext) -> ConstraintRows:
        G = np.zeros((2, state.robot.nv))
        G[0, 0], G[1, 0] = 1.0, -1.0
        return ConstraintRows(G, np.full(2, 10.0), np.full(2, np.inf), ["push", "pull"],
                              relax_weights=self.weights)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_a_constraint_sets_how_its_rows_share_the_violation(method: str) -> None:
    """``ConstraintRows.relax_weights`` reach the least violation of "wqp" and "hqp": with weights (9, 1) the first
    of two contradictory rows gets joint 1 to its velocity limit, with none the two cancel; weights of the wrong
    size or not positive are a clear error."""
    robot = lwr()
    state = tq.State(robot, robot.q_home)
    stack = [tq.PostureTask(robot.q_home, weight=1e-3)]
    stack = [stack] if method == "wqp" else stack
    limits = tq.VelocityLimits()
    favoured = tq.solve(state, stack, method=method, constraints=[limits, Opposed(np.array([9.0, 1.0]))])
    even = tq.solve(state, stack, method=method, constraints=[limits, Opposed(None)])
    assert favoured.status == even.status == "relaxed"
    assert favoured.qdot[0] == pytest.approx(robot.v_max[0], rel=1e-6) and abs(even.qdot[0]) < 1e-6
    for bad in (np.array([1.0]), np.array([1.0, 0.0]), np.array([1.0, np.nan])):
        with pytest.raises(tq.InvalidInputError, match="relax_weights"):
            tq.solve(state, stack, method=method, constraints=[limits, Opposed(bad)])
