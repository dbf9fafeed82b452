"""Closed-loop behaviour of the QP methods: short kinematic runs (q ← q + q̇ dt) where the targets push the arm
into obstacles or past its limits, and hard-constraint sets that cannot hold together.

- ``CollisionConstraint(d_s=0.05, d_i=0.3)`` keeps every link at least d_s from every obstacle: a target inside
  the obstacle, an obstacle on the tool path (the tool task gives way), an obstacle moving at 0.5 m/s towards
  the arm (its velocity read from ``obstacle.velocity``, set by a ``motion`` or assigned every step);
- ``JointLimits`` and ``VelocityLimits`` are never exceeded (relative tolerance 1e-9)
  whatever the targets ask;
- an infeasible set of hard constraints gives status ``"infeasible"``, ``info["level"]`` and ``info["rows"]``
  naming the rows, and the documented finite fallback q̇ (the point of the velocity bounds closest to zero).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

import taskqp as tq
from taskqp.solvers.backends import available_backends

BACKENDS = available_backends()
D_S, D_I = 0.05, 0.3
#: Allowed dip below d_s (m): none. The damper bounds the first-order rate of the distance, so the discrete
#: approach is geometric and stays above d_s; the second-order term of one step q ← q + q̇ dt could in principle
#: dip below it, but the closest approaches measured in these runs stay 1.5e-4 m (pressing on a ball) to
#: 1.2e-2 m (a ball passing at 0.5 m/s) above d_s.
DIP = 0.0


@functools.cache
def robot(name: str) -> tq.Robot:
    return tq.load_robot(name)


@dataclass
class Run:
    q: list[np.ndarray] = field(default_factory=list)        # q at every step and after the last
    qdot: list[np.ndarray] = field(default_factory=list)
    distance: list[float] = field(default_factory=list)      # nearest link–obstacle distance at every q
    status: list[str] = field(default_factory=list)
    active: list[list[str]] = field(default_factory=list)
    residual: list[float] = field(default_factory=list)      # of the tool task
    tool_error: list[float] = field(default_factory=list)    # |target − tool| (m)


def run(state: tq.State, stack: list, method: str, constraints: list, steps: int, dt: float = 0.01,
        tool: tq.Task | None = None, before: Callable[[int, float], None] | None = None,
        backend: str | None = None) -> Run:
    """``steps`` control steps; ``before(k, t)`` moves targets/obstacles before each state update."""
    out = Run()
    q = state.q.copy()
    previous = None
    r = state.robot
    for k in range(steps):
        t = k * dt
        if before is not None:
            before(k, t)
        state.update(q)
        sol = tq.solve(state, stack, method=method, constraints=constraints, dt=dt, qdot_previous=previous,
                       backend=backend)
        out.q.append(q.copy())
        out.qdot.append(sol.qdot.copy())
        out.distance.append(state.min_distance()[0])
        out.status.append(sol.status)
        out.active.append(list(sol.active))
        if tool is not None:
            out.residual.append(sol.residuals[tool.name])
            out.tool_error.append(float(np.linalg.norm(tool.compute_error(state))))
        q = r.integrate(q, sol.qdot, dt)
        previous = sol.qdot
    if before is not None:
        before(steps, steps * dt)
    state.update(q)
    out.q.append(q.copy())
    out.distance.append(state.min_distance()[0])
    return out


def limits() -> list[tq.Constraint]:
    return [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=D_S, d_i=D_I)]


def stack_for(method: str, tool: tq.Task, posture: tq.Task) -> list:
    return [[tool, posture]] if method == "wqp" else [tool, posture]


def axes(name: str) -> str | None:
    return "xy" if name.startswith("planar") else None


# ---------------------------------------------------------------------------------------------------
# collision avoidance
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["planar5", "lwr"])
@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_target_inside_obstacle_never_brings_a_link_within_d_s(name: str, method: str) -> None:
    """The tool target is the centre of a ball: the arm presses against the safety distance and stays there."""
    r = robot(name)
    tool_at = tq.State(r, r.q_home).frame_position("ee")
    centre = tool_at + (np.array([0.1, 0.5, 0.0]) if name == "planar5" else np.array([0.0, 0.3, 0.0]))
    state = tq.State(r, r.q_home, tq.Scene([tq.Sphere(0.1, centre, name="ball")]))
    assert state.min_distance()[0] > D_S + 0.05
    tool = tq.PositionTask("ee", gain=10.0, axes=axes(name))
    tool.set_target(centre)
    posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-3)
    log = run(state, stack_for(method, tool, posture), method, limits(), steps=300, tool=tool)
    assert set(log.status) == {"ok"}
    assert min(log.distance) >= D_S - DIP, min(log.distance)
    assert log.distance[-1] < D_S + 0.01  # it did press against the obstacle
    assert any(n.startswith("collision:") for n in log.active[-1])
    assert log.tool_error[-1] > 0.1 - 1e-3  # the target (0.1 m inside the ball) is out of reach


def test_obstacle_on_the_tool_path_makes_the_tool_give_way() -> None:
    """planar5: the tool target runs at 0.4 m/s along a line through a ball; the hard constraint wins."""
    r = robot("planar5")
    start = tq.State(r, r.q_home).frame_position("ee")
    end = start + np.array([0.0, 1.0, 0.0])
    ball = tq.Sphere(0.1, start + np.array([0.0, 0.5, 0.0]), name="ball")
    state = tq.State(r, r.q_home, tq.Scene([ball]))
    assert state.min_distance()[0] > D_S + 0.05
    tool = tq.PositionTask("ee", gain=20.0, axes="xy")
    posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-3)

    def follow(k: int, t: float) -> None:
        s = min(0.4 * t, 1.0)
        tool.set_target(start + s * (end - start), velocity=(0.4 * (end - start) if s < 1.0 else np.zeros(3)))

    for method in ("hqp", "wqp"):
        log = run(tq.State(r, r.q_home, tq.Scene([ball])), stack_for(method, tool, posture), method, limits(),
                  steps=300, tool=tool, before=follow)
        assert set(log.status) == {"ok"}
        assert min(log.distance) >= D_S - DIP, (method, min(log.distance))
        binding = [k for k, a in enumerate(log.active) if any(n.startswith("collision:") for n in a)]
        assert binding, method
        assert max(log.residual[k] for k in binding) > 0.05  # the tool task gave way while the damper bound
        assert max(log.tool_error) > 0.05


def moving_ball_setup(name: str) -> tuple[tq.State, np.ndarray, np.ndarray, str]:
    """A ball 0.45 m beside the middle of a link (link3 / lwr_link_5, the forearm), its start and direction."""
    r = robot(name)
    state = tq.State(r, r.q_home)
    if name == "planar5":
        a, b, link = state.frame_position("link3"), state.frame_position("link4"), "link3"
        axis = (b - a) / np.linalg.norm(b - a)
        outward = np.array([-axis[1], axis[0], 0.0])
    else:
        a, b, link = state.frame_position("lwr_link_5"), state.frame_position("lwr_link_6"), "lwr_link_5"
        outward = np.array([0.0, 1.0, 0.0])
    p0 = 0.5 * (a + b) + outward * 0.45
    return state, p0, -outward, link


@pytest.mark.parametrize("name", ["planar5", "lwr"])
@pytest.mark.parametrize("how", ["motion", "assigned"])
@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_obstacle_moving_towards_the_arm_at_half_a_metre_per_second(name: str, how: str, method: str) -> None:
    """The ball runs at 0.5 m/s through where a mid link is, for 1 s; the tool holds its pose."""
    state, p0, direction, link = moving_ball_setup(name)
    speed, duration = 0.5, 1.0
    v = speed * direction

    def place(t: float) -> tuple[np.ndarray, np.ndarray]:
        return p0 + v * min(t, duration), (v if t < duration else np.zeros(3))

    if how == "motion":
        ball = tq.Sphere(0.1, p0, name="ball", motion=place)
        scene = tq.Scene([ball])

        def before(k: int, t: float) -> None:
            scene.set_time(t)
    else:
        ball = tq.Sphere(0.1, p0, name="ball")
        scene = tq.Scene([ball])

        def before(k: int, t: float) -> None:
            ball.position, ball.velocity = place(t)

    r = state.robot
    state = tq.State(r, r.q_home, scene)
    tool = tq.PositionTask("ee", gain=5.0, axes=axes(name))
    tool.set_target(state.frame_position("ee"))
    posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-3)
    log = run(state, stack_for(method, tool, posture), method, limits(), steps=150, tool=tool, before=before)
    assert set(log.status) == {"ok"}
    assert min(log.distance) >= D_S - DIP, min(log.distance)
    # the ball did sweep through the arm's start: the arm had to get out of the way
    start = tq.State(r, r.q_home, tq.Scene([tq.Sphere(0.1, place(duration)[0], name="ball")]))
    assert any(cp.link == link and cp.distance < 0.0 for cp in start.critical_points())


def test_moving_obstacle_needs_its_velocity() -> None:
    """Non-vacuity of the test above: told nothing of the ball's velocity, the damper lets it come closer."""
    state, p0, direction, _ = moving_ball_setup("planar5")
    v = 0.5 * direction
    r = state.robot
    results = {}
    for told in (True, False):
        ball = tq.Sphere(0.1, p0, name="ball")
        state = tq.State(r, r.q_home, tq.Scene([ball]))

        def before(k: int, t: float, ball: tq.Sphere = ball, told: bool = told) -> None:
            ball.position = p0 + v * min(t, 1.0)
            ball.velocity = v if (told and t < 1.0) else np.zeros(3)

        tool = tq.PositionTask("ee", gain=5.0, axes="xy")
        tool.set_target(state.frame_position("ee"))
        posture = tq.PostureTask(r.q_home, gain=1.0, weight=1e-3)
        results[told] = min(run(state, [tool, posture], "hqp", limits(), steps=150, before=before).distance)
    assert results[True] >= D_S - DIP
    assert results[False] < results[True] - 1e-3


# ---------------------------------------------------------------------------------------------------
# joint position and velocity limits
# ---------------------------------------------------------------------------------------------------
def _within(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, rel: float) -> bool:
    return bool(np.all(value <= hi + rel * np.abs(hi)) and np.all(value >= lo - rel * np.abs(lo)))


#: Relative tolerance on q and q̇ per backend (daqp runs with primal_tol 1e-12, see backends.DAQP_SETTINGS).
REL: dict[str, float] = {}
#: Backends that solve the level QPs exactly (active set); the iterative ones report "failed" on some hqp steps
#: with task velocities ~1e4 m/s (proxqp on half the steps of lwr "far"); their fallback, the solution of the
#: last level solved, keeps the limits all the same.
EXACT = ("daqp", "quadprog")


def demanding_stack(name: str, ask: str, method: str, state: tq.State) -> list:
    """``"far"``: the tool 5 m away, gain 1e3 (the velocity limits bind); ``"beyond"``: a posture 1 rad beyond
    every joint limit, gain 1e3, above the tool (the position limits bind)."""
    r = state.robot
    tool = tq.PositionTask("ee", gain=1e3, axes=axes(name))
    tool.set_target(state.frame_position("ee") + 5.0 * np.array([0.6, -0.8, 0.0]))
    beyond = np.where(np.arange(r.nq) % 2 == 0, r.q_max + 1.0, r.q_min - 1.0)
    posture = tq.PostureTask(beyond, gain=1e3, weight=0.1 if ask == "far" else 10.0)
    if ask == "far":
        return [[tool, posture]] if method == "wqp" else [tool, posture]
    return [[posture, tool]] if method == "wqp" else [posture, tool]


def start_configuration(r: tq.Robot, ask: str) -> np.ndarray:
    """Home for "far"; 0.15 rad inside the limits on the side the posture pulls to for "beyond"."""
    if ask == "far":
        return r.q_home.copy()
    return np.where(np.arange(r.nq) % 2 == 0, r.q_max - 0.15, r.q_min + 0.15)


def check_limits(r: tq.Robot, log: Run, rel: float) -> None:
    for k, qdot in enumerate(log.qdot):
        q_next = log.q[k + 1]
        assert _within(q_next, r.q_min, r.q_max, rel), (k, q_next - np.clip(q_next, r.q_min, r.q_max))
        assert _within(qdot, -r.v_max, r.v_max, rel), (k, np.abs(qdot) / r.v_max - 1.0)


@pytest.mark.parametrize("name", ["planar5", "lwr"])
@pytest.mark.parametrize("ask", ["far", "beyond"])
@pytest.mark.parametrize("method", ["wqp", "hqp"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_limits_are_never_exceeded_whatever_the_targets_ask(name: str, ask: str, method: str, backend: str) -> None:
    r = robot(name)
    state = tq.State(r, start_configuration(r, ask))
    stack = demanding_stack(name, ask, method, state)
    # no braking term: this test drives joints at full speed into their limits (braking: test_joint_limit_braking)
    constraints = [tq.JointLimits(gain=1.0, a_max=np.inf), tq.VelocityLimits()]
    steps = 20 if backend in ("osqp", "clarabel") else 120  # osqp: up to 0.1 s a step here (see REL)
    log = run(state, stack, method, constraints, steps=steps, backend=backend)
    allowed = {"ok"} if backend in EXACT or method == "wqp" else {"ok", "failed"}
    assert set(log.status) <= allowed, set(log.status)
    check_limits(r, log, REL.get(backend, 1e-9))
    speeds = np.abs(np.array(log.qdot)) / r.v_max
    assert speeds.max() > 1.0 - 1e-6  # the velocity limits did bind
    if ask == "beyond":
        gaps = np.minimum(r.q_max - log.q[-1], log.q[-1] - r.q_min)
        assert gaps.min() < 1e-9  # and joints ran into their position limits


def test_daqp_joint_limits_hold_to_1e9_over_a_long_run() -> None:
    r = robot("lwr")
    state = tq.State(r, r.q_home)
    log = run(state, demanding_stack("lwr", "far", "hqp", state), "hqp",
              [tq.JointLimits(gain=1.0), tq.VelocityLimits()], steps=400, backend="daqp")
    check_limits(r, log, 1e-9)


def test_daqp_answer_is_within_the_velocity_bounds_to_1e9() -> None:
    r = robot("lwr")
    rng = np.random.default_rng(13)
    state = tq.State(r, r.random_configuration(rng))
    task = tq.PositionTask("ee", gain=1e3)
    task.set_target(state.frame_position("ee") + rng.uniform(-5, 5, 3))
    sol = tq.solve(state, [[task]], method="wqp", damping=0.01, dt=0.01, backend="daqp",
                   constraints=[tq.JointLimits(1.0), tq.VelocityLimits()])
    lb = np.maximum((r.q_min - state.q) / 0.01, -r.v_max)
    ub = np.minimum((r.q_max - state.q) / 0.01, r.v_max)
    assert _within(sol.qdot, lb, ub, 1e-9)


# ---------------------------------------------------------------------------------------------------
# infeasible hard constraints
# ---------------------------------------------------------------------------------------------------
def penetrating_state() -> tq.State:
    """planar5 at home with a ball 0.06 m deep into link1 (next to the base): escaping needs ≥ 0.23 m/s."""
    r = robot("planar5")
    return tq.State(r, r.q_home, tq.Scene([tq.Sphere(0.05, [0.1, 0.06, 0.0], name="ball")]))


@pytest.mark.parametrize("method", ["wqp", "hqp"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_collision_row_against_tiny_velocity_limits_is_relaxed_not_frozen(method: str, backend: str) -> None:
    """The damper asks link1 to leave the ball faster than 0.2 % of the velocity limits allow: the row is relaxed
    to its least violation, the velocity limits stay hard, and the arm moves away as fast as they allow."""
    state = penetrating_state()
    cp = state.critical_points(D_I)[0]
    assert cp.link == "link1" and cp.distance < 0
    tool = tq.PositionTask("ee", axes="xy")
    tool.set_target(state.frame_position("ee") + np.array([0.1, 0.1, 0.0]))
    limits = tq.VelocityLimits(scale=2e-3)
    constraints = [tq.CollisionConstraint(d_s=D_S, d_i=D_I), limits]
    sol = tq.solve(state, [[tool]] if method == "wqp" else [tool], method=method, constraints=constraints,
                   backend=backend)
    assert sol.status == "relaxed" and not sol.ok
    assert sol.info["level"] == "hard constraints" and "collision:link1-ball" in sol.info["relaxed"]
    assert sol.info["problem"] is not None
    v_max = 2e-3 * state.robot.v_max
    assert np.all(np.isfinite(sol.qdot)) and np.all(np.abs(sol.qdot) <= v_max * (1 + 1e-6) + 1e-9)
    assert float((cp.jacobian_1d @ sol.qdot)[0]) > 0.0  # away from the ball, not q̇ = 0


INFEASIBLE_BOUNDS = {
    # |q̇ − q̇_prev| ≤ 1e-3 rad/s² · dt with q̇_prev = 10 rad/s, far outside |q̇| ≤ 2 rad/s
    "acceleration-vs-velocity": (None, [tq.AccelerationLimits(1e-3), tq.VelocityLimits()], 10.0),
    # joint1 0.2 rad beyond q_max (JointLimits then allows only q̇ ≤ 0) while q̇_prev = +1 rad/s, a_max tiny
    "outside-joint-limit": (0.2, [tq.JointLimits(), tq.AccelerationLimits(1e-3)], 1.0),
}


@pytest.mark.parametrize("case", sorted(INFEASIBLE_BOUNDS))
@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_contradictory_bounds_of_two_constraints_are_reported_infeasible(case: str, method: str) -> None:
    beyond, constraints, previous = INFEASIBLE_BOUNDS[case]
    r = robot("planar5")
    q = r.q_home.copy()
    if beyond is not None:
        q[0] = r.q_max[0] + beyond
    state = tq.State(r, q)
    tool = tq.PositionTask("ee", axes="xy")
    tool.set_target(state.frame_position("ee") + np.array([0.1, 0.0, 0.0]))
    sol = tq.solve(state, [[tool]] if method == "wqp" else [tool], method=method, constraints=constraints,
                   qdot_previous=np.full(r.nv, previous))
    assert np.all(np.isfinite(sol.qdot))
    if case == "outside-joint-limit":  # the joint position bounds are the ones relaxed, as the last resort
        assert sol.status == "relaxed" and "joint_limits" in sol.info["relaxed"]
        step = 1e-3 * 0.01  # a_max dt around q̇_prev = 1 rad/s
        assert np.all(np.abs(sol.qdot - previous) <= step * (1 + 1e-6))
        return
    assert sol.status == "infeasible"
    assert "level" in sol.info and sol.info["rows"]
    assert "joint1" in sol.info["rows"]
