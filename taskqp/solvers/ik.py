"""Inverse kinematics by damped Newton steps: start configurations that put the tool on a scenario's path."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..robot import Robot
from ..state import State
from ..tasks import Task
from .closed_form import dls_pinv


def inverse_kinematics(robot: Robot, q_seed: ArrayLike, tasks: Sequence[Task], iterations: int = 300,
                       tolerance: float = 1e-12) -> np.ndarray:
    """A configuration (rad) meeting every task's target, by damped Newton steps (λ = 1e-4) from ``q_seed``."""
    q = np.array(q_seed, dtype=float)
    state = State(robot, q)
    for _ in range(iterations):
        error = np.concatenate([t.compute_error(state) for t in tasks])
        if np.linalg.norm(error) < tolerance:
            break
        J = np.vstack([t.compute_jacobian(state) for t in tasks])
        q = robot.integrate(q, dls_pinv(J, 1e-4) @ error, 1.0)
        state.update(q)
    return q
