"""Never silently unsafe (closed forms and paper controllers): robust inverses at singularities, statuses that
say what was damped, unprotected or too fast, and the uniform scaling into the velocity limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.safety import OVER_LIMITS_FACTOR
from taskqp.solve import CLOSED_FORM, PAPER
from taskqp.solvers.closed_form import ROBUST

EXPLICIT = CLOSED_FORM + PAPER
D_S, D_M, D_I = 0.03, 0.1, 0.3  # m: the distances the random obstacles are placed around


def _stack(method: str, main: list[tq.Task], avoid: tq.AvoidanceTask) -> list:
    return [main, avoid] if method in ("ex", "ap") else [avoid, main]


def _base_column_state() -> tuple[tq.State, tq.FrameTask, tq.AvoidanceTask]:
    """lwr with one sphere inside d_m of lwr_link_1 (the base column: joint 1 turns it about its own axis, so
    no joint moves its closest point along the normal) and a tool moving at 0.1 m/s."""
    robot = tq.load_robot("lwr")
    state = tq.State(robot, robot.q_home, tq.Scene([tq.Sphere(0.05, [0.137, 0.091, 0.15], name="ball")]))
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(state.frame_pose("ee"), velocity=np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))
    return state, ee, tq.AvoidanceTask(d_m=D_M, d_i=D_I)


def test_base_column_point_is_damped_and_reported_unprotected():
    """ex with ‖J_do N‖ at round-off: the exact (17) divides by it (|q̇| ~ 1e17 rad/s, flagged "over_limits");
    the robust default keeps q̇ at the tool's own J# ẋ and says the point is unprotected and the term damped."""
    state, ee, avoid = _base_column_state()
    v_max = state.robot.v_max
    for method in EXPLICIT:
        sol = tq.solve(state, _stack(method, ee, avoid), method=method)
        assert np.all(np.abs(sol.qdot) <= v_max), (method, sol.qdot)
        assert sol.status == "unprotected", (method, sol.status)
        links = {p["link"] for p in sol.info["unprotected"]}
        assert links == {"lwr_link_1"}, (method, sol.info["unprotected"])
        assert sol.info["singular"], method
        assert "UNPROTECTED lwr_link_1-ball" in sol.report()
    exact = tq.solve(state, [ee, avoid], method="ex", robust=False)
    assert np.abs(exact.qdot).max() > 1e6 * v_max.max()  # the reproducer of the exact form
    assert exact.status == "over_limits" and "lwr_joint_1" in exact.info["over_limits"]


def _link_point(state: tq.State, shape: object, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A random point on a robot capsule's axis (world frame, m) and the capsule's radius (m)."""
    placement = state.data.oMi[shape.joint]
    t = rng.uniform()
    local = (1 - t) * shape.a_local + t * shape.b_local
    return placement.act(local), shape.radius


def _random_obstacles(state: tq.State, rng: np.random.Generator, count: int) -> list[tq.Obstacle]:
    """Spheres, capsules and boxes whose surface lies inside, at or beyond d_s, d_m and d_i of a random link."""
    obstacles: list[tq.Obstacle] = []
    links = [s for s in state.robot.links if s.primitive]
    for i in range(count):
        centre, radius = _link_point(state, links[rng.integers(len(links))], rng)
        gap = rng.choice([-0.02, 0.0, D_S, rng.uniform(D_S, D_M), D_M, rng.uniform(D_M, D_I), D_I + 0.05])
        direction = rng.normal(size=3)
        if state.robot.name.startswith("planar"):
            direction[2] = 0.0
        direction /= np.linalg.norm(direction)
        kind = i % 3
        size = rng.uniform(0.03, 0.12)
        if kind == 0:
            obstacles.append(tq.Sphere(size, centre + (radius + size + gap) * direction, name=f"o{i}"))
        elif kind == 1:  # a capsule across the direction to the link
            axis = np.cross(direction, rng.normal(size=3))
            rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis / np.linalg.norm(axis))
            obstacles.append(tq.Capsule(size, rng.uniform(0.05, 0.3), centre + (radius + size + gap) * direction,
                                        rotation=rotation.matrix(), name=f"o{i}"))
        else:  # an axis-aligned cube: its centre at half an edge beyond the gap
            obstacles.append(tq.Box([2 * size] * 3, centre + (radius + size + gap) * direction, name=f"o{i}"))
    return obstacles


def _tasks(robot: tq.Robot, state: tq.State, rng: np.random.Generator) -> list[tq.Task]:
    tasks: list[tq.Task] = []
    for frame in robot.end_effectors:
        axes = "xy" if robot.name.startswith("planar") else "xyz"
        task = tq.PositionTask(frame, axes=axes, gain=5.0, name=f"position:{frame}")
        offset = rng.uniform(-0.15, 0.15, 3)
        task.set_target(state.frame_position(frame) + offset)
        tasks.append(task)
    return tasks


@pytest.mark.parametrize("robot_name", ["planar3", "planar4", "planar5", "lwr", "dual_lwr"])
def test_no_unflagged_extreme_velocity_over_random_states(robot_name):
    """Random states and 0-10 obstacles (spheres, capsules, boxes; inside, at and beyond d_s, d_m, d_i; base
    links included): every closed form and paper controller returns a finite q̇; status "ok" never above 10x
    the velocity limits, and every joint above 1x is listed in info["over_limits"]; the one-level robust
    inverses keep |q̇| <= |ẋ|/ε (gain at most 1/ε as λ_max >= ε); with ``scale_to_limits`` every joint within
    its limit, same direction, status "scaled"."""
    robot = tq.load_robot(robot_name)
    rng = np.random.default_rng(sum(map(ord, robot_name)))
    avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I)
    v_max = robot.v_max
    eps = ROBUST.sigma_threshold
    for _ in range(12):
        q = robot.random_configuration(rng, margin=0.1)
        state = tq.State(robot, q)
        scene = tq.Scene(_random_obstacles(state, rng, int(rng.integers(0, 11))))
        state = tq.State(robot, q, scene)
        main = _tasks(robot, state, rng)
        x = np.concatenate([t.evaluate(state).velocity for t in [*main, avoid]])  # row weights <= 1: |x_w| <= |x|
        for method in EXPLICIT:
            stack = _stack(method, main, avoid)
            sol = tq.solve(state, stack, method=method)
            assert np.all(np.isfinite(sol.qdot)), (method, sol.status)
            ratio = float(np.max(np.abs(sol.qdot) / v_max))
            if method in ("pinv", "dls", "extended", "pwdls"):
                assert np.linalg.norm(sol.qdot) <= np.linalg.norm(x) / eps * (1 + 1e-9), method
            if sol.status == "ok":
                assert ratio <= OVER_LIMITS_FACTOR, (method, ratio, sol.info)
            assert (ratio > 1.0) == ("over_limits" in sol.info), method
            scaled = tq.solve(state, stack, method=method, scale_to_limits=True)
            assert np.all(np.abs(scaled.qdot) <= v_max * (1 + 1e-12)), method
            if ratio > 1.0:
                assert scaled.status != "ok" and scaled.info["scaled"] == pytest.approx(ratio)
                np.testing.assert_allclose(scaled.qdot * ratio, sol.qdot, rtol=1e-9, atol=1e-12)
            exact = tq.solve(state, stack, method=method, robust=False)
            assert np.all(np.isfinite(exact.qdot)) or exact.status == "failed", method
            if exact.status == "ok":
                assert np.all(np.abs(exact.qdot) <= OVER_LIMITS_FACTOR * v_max), (method, exact.info)


def test_scale_to_limits_keeps_the_direction():
    state = _base_column_state()[0]
    fast = tq.FrameTask("ee", gain=10.0)
    fast.set_target(state.frame_pose("ee"), velocity=np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0]))  # 3 m/s
    raw = tq.solve(state, [fast], method="pinv")
    assert raw.status == "ok" and raw.info["over_limits"]  # above 1x, below 10x v_max: listed only
    scaled = tq.solve(state, [fast], method="pinv", scale_to_limits=True)
    ratio = np.max(np.abs(raw.qdot) / state.robot.v_max)
    assert scaled.status == "scaled" and scaled.info["scaled"] == pytest.approx(ratio)
    np.testing.assert_allclose(scaled.qdot * ratio, raw.qdot, rtol=1e-12)
    assert np.max(np.abs(scaled.qdot) / state.robot.v_max) == pytest.approx(1.0)
    assert "scaled into the velocity limits" in scaled.report()


@pytest.mark.parametrize("robot_name", ["planar5", "lwr"])
def test_scale_to_limits_with_the_previous_command_stays_within_the_acceleration_limits(robot_name):
    """Given the previous command, ``scale_to_limits`` moves from it toward the velocity-scaled q̇ along the
    change, by the largest fraction the acceleration limits allow over dt: |q̇| <= v_max, |q̇ − q̇_prev| <=
    a_max dt, q̇ − q̇_prev parallel to (scaled q̇) − q̇_prev, status never "ok" when limited, and the unprotected
    test applied to the command returned."""
    robot = tq.load_robot(robot_name)
    rng = np.random.default_rng(16 + len(robot_name))
    avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I)
    dt = 0.002
    step = robot.a_max * dt
    limited = 0
    for _ in range(6):
        q = robot.random_configuration(rng, margin=0.1)
        state = tq.State(robot, q)
        state = tq.State(robot, q, tq.Scene(_random_obstacles(state, rng, int(rng.integers(1, 6)))))
        main = _tasks(robot, state, rng)
        previous = rng.uniform(-1.0, 1.0, robot.nv) * robot.v_max
        for method in EXPLICIT:
            stack = _stack(method, main, avoid)
            target = tq.solve(state, stack, method=method, scale_to_limits=True).qdot
            sol = tq.solve(state, stack, method=method, scale_to_limits=True, qdot_previous=previous, dt=dt)
            assert np.all(np.abs(sol.qdot) <= robot.v_max * (1 + 1e-12)), method
            assert np.all(np.abs(sol.qdot - previous) <= step * (1 + 1e-9)), method
            if "rate_limited" in sol.info:
                limited += 1
                s = sol.info["rate_limited"]
                assert 0.0 < s < 1.0 and sol.status != "ok", (method, sol.status)
                np.testing.assert_allclose(sol.qdot - previous, s * (target - previous), rtol=1e-9, atol=1e-12)
                assert "limited in acceleration" in sol.report()
            else:
                np.testing.assert_allclose(sol.qdot, target, rtol=1e-12, atol=1e-15)
            if "unprotected" in sol.info:
                assert sol.status == "unprotected"
                flagged = tq.safety.unprotected_points(state, sol.qdot, *_levels_terms(state, stack))
                assert len(flagged) == len(sol.info["unprotected"])
    assert limited > 0  # the random previous commands are far from the answers: the limit must have acted


def _levels_terms(state: tq.State, stack: list) -> tuple[list, list]:
    from taskqp.solvers.problem import normalize_stack

    levels = normalize_stack(stack)
    return levels, [[task.evaluate(state) for task in level] for level in levels]


def test_qdot_previous_of_a_wrong_shape_is_refused_by_the_closed_forms():
    state = _base_column_state()[0]
    with pytest.raises(tq.TaskqpError, match="qdot_previous"):
        tq.solve(state, [tq.FrameTask("ee")], method="dls", scale_to_limits=True, qdot_previous=np.zeros(3))


def test_avoiding_speed_has_a_ceiling():
    """α_v (16) grows without bound as d → 0; the task asks at most max_speed (m/s)."""
    state, _, _ = _base_column_state()
    state.scene["ball"].position = [0.1, 0.07, 0.15]  # the ball touching / inside the column
    state.update(state.q)
    for ceiling in (0.5, 1.0):
        avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I, max_speed=ceiling)
        speeds = avoid.evaluate(state).velocity
        assert speeds.max() == pytest.approx(ceiling)
    with pytest.raises(tq.InvalidInputError, match="max_speed"):
        tq.AvoidanceTask(max_speed=0.0)


def test_robust_option_is_validated():
    state, ee, _ = _base_column_state()
    with pytest.raises(tq.InvalidInputError, match="robust"):
        tq.solve(state, [ee], method="dls", robust="yes")
    with pytest.raises(tq.InvalidInputError, match="sigma_threshold"):
        tq.VariableDamping(sigma_threshold=0.0)


PROBE = (0.1, 0.35, 0.48)  # m, a point beside lwr's upper arm at home


def _elbow_sphere(distance: float, velocity: np.ndarray) -> tuple[tq.State, tq.PositionTask]:
    """lwr at home with a sphere beside the upper arm, ``distance`` (m) from its closest link along the normal,
    moving at ``velocity`` (m/s, or a function of the normal)."""
    robot = tq.load_robot("lwr")
    probe = tq.State(robot, robot.q_home, tq.Scene([tq.Sphere(0.05, PROBE, name="ball")]))
    cp = min(probe.critical_points(), key=lambda p: p.distance)
    centre = cp.point_robot - (distance + 0.05) * cp.normal
    ball = tq.Sphere(0.05, centre, name="ball")
    ball.velocity = velocity(cp.normal) if callable(velocity) else velocity
    state = tq.State(robot, robot.q_home, tq.Scene([ball]))
    tool = tq.PositionTask("ee", gain=10.0)
    tool.set_target(state.frame_position("ee"))
    return state, tool


@pytest.mark.parametrize("method", ["ap", "ex", "primary", "smooth"])
def test_a_point_inside_d_m_losing_ground_to_the_obstacle_is_unprotected(method: str) -> None:
    """A sphere 6 cm from the upper arm (inside d_m = 10 cm) approaching at 5 m/s: the avoiding speed (15) with
    v_o = 0.3 m/s and no approach term moves the point away slower than the sphere comes, so the distance
    shrinks: "unprotected", with the rate and the approach speed. The same sphere at rest: not unprotected."""
    avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I, v_o=0.3, obstacle_velocity=False)
    state, tool = _elbow_sphere(0.06, lambda n: 5.0 * n)
    sol = tq.solve(state, _stack(method, [tool], avoid), method=method)
    assert sol.status == "unprotected"
    point = min(sol.info["unprotected"], key=lambda p: p["distance"])
    assert point["approach"] == pytest.approx(5.0) and point["rate"] < point["approach"]
    still, tool = _elbow_sphere(0.06, np.zeros(3))
    assert "unprotected" not in tq.solve(still, _stack(method, [tool], avoid), method=method).info


@pytest.mark.parametrize("method", ["ap", "ex"])
def test_a_point_inside_the_stop_distance_or_in_contact_is_unprotected(method: str) -> None:
    """The avoidance moves the point away, but it is already inside the stop distance d_b (or, without d_b, in
    contact): the status says so."""
    for distance, d_b in ((0.03, 0.05), (-0.01, None)):
        state, tool = _elbow_sphere(distance, np.zeros(3))
        avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I, v_o=0.3, d_b=d_b)
        sol = tq.solve(state, _stack(method, [tool], avoid), method=method)
        assert sol.status == "unprotected", (distance, sol.info)
        point = min(sol.info["unprotected"], key=lambda p: p["distance"])
        assert point["distance"] == pytest.approx(distance) and point["rate"] > 0.0  # it does retreat
    state, tool = _elbow_sphere(0.03, np.zeros(3))
    avoid = tq.AvoidanceTask(d_m=D_M, d_i=D_I, v_o=0.3)
    assert "unprotected" not in tq.solve(state, _stack(method, [tool], avoid), method=method).info


def test_a_scenario_with_closed_form_limits_never_steps_above_the_acceleration_limit():
    """``Scenario.with_closed_form_limits()`` (``--closed-form-limits``): planar5-line's ``primary``, which jumps
    above planar5's 10 rad/s² as its critical points switch, stays within it and within the velocity limits,
    and never chatters; the scenario's parameters say so."""
    from taskqp.scenarios import get_scenario

    scenario = get_scenario("planar5-line")
    free, limited = scenario.run("primary", progress=False), \
        scenario.with_closed_form_limits().run("primary", progress=False)
    robot = tq.load_robot("planar5")
    for log, bounded in ((free, False), (limited, True)):
        qdot = np.asarray(log.qdot)
        jump = np.abs(np.diff(qdot, axis=0)) / (scenario.dt * robot.a_max)
        assert (jump.max() <= 1 + 1e-9) == bounded, jump.max()
        if bounded:
            assert np.all(np.abs(qdot) <= robot.v_max * (1 + 1e-12))
    assert scenario.with_closed_form_limits().params()["closed_form_limits"] is True
    assert "closed_form_limits" not in scenario.params()


def test_compare_takes_closed_form_limits_and_prints_it_with_the_parameters(capsys):
    import json

    from taskqp.cli import main

    assert main(["compare", "planar5-line", "--methods", "primary", "--duration", "0.05", "--closed-form-limits",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["params"]["closed_form_limits"] is True and list(out["methods"]) == ["primary"]
