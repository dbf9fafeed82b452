"""JointLimits brakes within the acceleration limit: a joint driven at full speed towards its limit slows down
at no more than a_max (rad/s²) and stops on the limit, where the gain bound alone stops it in a few steps."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq


def approach(a_max: float | None, method: str, dt: float = 0.005, steps: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Joint 2 of lwr commanded 0.5 rad past its upper limit from 0.6 rad below it: (q̇_2 per step, q_2)."""
    r = tq.load_robot("lwr")
    q = r.q_home.copy()
    q[1] = r.q_max[1] - 0.6
    state = tq.State(r, q)
    task = tq.JointTask([r.joint_names[1]], np.array([r.q_max[1] + 0.5]), gain=50.0)
    constraints = [tq.JointLimits(0.5, a_max=a_max), tq.VelocityLimits()]
    velocities, positions = [], []
    for _ in range(steps):
        state.update(q)
        sol = tq.solve(state, [[task]] if method == "wqp" else [task], method, constraints=constraints, dt=dt)
        q = r.integrate(q, sol.qdot, dt)
        velocities.append(sol.qdot[1])
        positions.append(q[1])
    return np.array(velocities), np.array(positions)


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_approach_to_a_joint_limit_brakes_within_a_max(method: str) -> None:
    r = tq.load_robot("lwr")
    a_max, dt = 20.0, 0.005
    v, q = approach(a_max, method, dt)
    assert v.max() == pytest.approx(r.v_max[1], rel=1e-6)  # it did travel at full speed
    decel = -np.diff(v) / dt
    assert decel.max() <= a_max * (1 + 1e-6)
    assert np.all(q <= r.q_max[1] + 1e-9) and q[-1] == pytest.approx(r.q_max[1], abs=1e-3)
    v_gain, _ = approach(np.inf, method, dt)  # no braking term: the gain bound stops it with a jump
    assert (-np.diff(v_gain) / dt).max() > 5 * a_max
