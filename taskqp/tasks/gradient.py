"""GradientTask: joint velocities along the gradient of a criterion, φ̇ = K_p ∇p (eq. 8).

Built-in criteria: ``"joint_limits"`` (distance to the joint limits, largest at mid-range) and
``"manipulability"`` (Yoshikawa's sqrt(det(J J^T)) of a frame, gradient by central differences).
A callable ``criterion(state) -> (value, gradient)`` may be given instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidInputError
from .base import Task

if TYPE_CHECKING:
    from ..state import State

Criterion = Callable[["State"], tuple[float, np.ndarray]]


def joint_limit_criterion(state: State) -> tuple[float, np.ndarray]:
    """p(q) = −1/(2n) Σ ((q_i − q̄_i)/(q_max,i − q_min,i))², maximal at mid-range (the p of eq. (8) for limits)."""
    robot = state.robot
    span = np.where(np.isfinite(robot.q_max - robot.q_min), robot.q_max - robot.q_min, np.inf)
    mid = np.where(np.isfinite(span), 0.5 * (robot.q_max + robot.q_min), state.q)
    scaled = (state.q - mid) / span
    n = robot.nv
    return float(-0.5 / n * np.sum(scaled**2)), -scaled / span / n


def manipulability(state: State, frame: str, q: np.ndarray | None = None,
                   data: pin.Data | None = None) -> float:
    """sqrt(det(J J^T)) of the world-aligned Jacobian of ``frame`` at ``q`` (default: the state's q)."""
    if q is None:
        J = state.frame_jacobian(frame)
    else:
        data = data or state.model.createData()
        J = pin.computeFrameJacobian(state.model, data, q, state.robot.frame_id(frame),
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def manipulability_criterion(frame: str, step: float = 1e-6) -> Criterion:
    """Criterion: manipulability of ``frame`` and its gradient by central differences (step in rad)."""
    scratch: list[tuple[pin.Model, pin.Data]] = []  # (model, its scratch data): the model itself, never its id()

    def criterion(state: State) -> tuple[float, np.ndarray]:
        if not scratch or scratch[0][0] is not state.model:
            scratch[:] = [(state.model, state.model.createData())]
        data = scratch[0][1]
        grad = np.empty(state.robot.nv)
        for i in range(state.robot.nv):
            dq = np.zeros(state.robot.nv)
            dq[i] = step
            plus = manipulability(state, frame, pin.integrate(state.model, state.q, dq), data)
            minus = manipulability(state, frame, pin.integrate(state.model, state.q, -dq), data)
            grad[i] = (plus - minus) / (2 * step)
        return manipulability(state, frame), grad

    return criterion


class GradientTask(Task):
    """Joint-space task q̇ = K_p ∇p(q) (eq. (8)): climbs the criterion p. ``gain`` is K_p."""

    unit = "grad"

    def __init__(self, criterion: str | Criterion = "joint_limits", gain: float = 1.0, weight: float = 1.0,
                 frame: str = "ee", name: str | None = None) -> None:
        if criterion == "joint_limits":
            fn: Criterion = joint_limit_criterion
        elif criterion == "manipulability":
            fn = manipulability_criterion(frame)
        elif callable(criterion):
            fn = criterion
        else:
            raise InvalidInputError(f"GradientTask: unknown criterion {criterion!r}; valid: 'joint_limits', "
                                    "'manipulability' or a callable state -> (value, gradient)")
        super().__init__(name or f"gradient:{criterion if isinstance(criterion, str) else 'custom'}", gain, weight)
        self.criterion = fn
        self.last_value = np.nan

    def compute_error(self, state: State) -> np.ndarray:
        """The gradient ∇p: the task asks q̇ = K_p ∇p, so ∇p plays the error's role."""
        value, grad = self.criterion(state)
        self.last_value = value
        return np.asarray(grad, dtype=float)

    def compute_jacobian(self, state: State) -> np.ndarray:
        return np.eye(state.robot.nv)

    def row_count(self, state: State) -> int:
        """One row per joint velocity."""
        return state.robot.nv
