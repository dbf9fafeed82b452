"""The home configuration of a robot loaded from a URDF: checked, or chosen, not to be singular for its tool."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidInputError

if TYPE_CHECKING:
    from .model import Robot


def _singularity(robot: Robot, q: np.ndarray) -> float:
    """Smallest of the min(6, nv) singular values of the first tool frame's Jacobian at q (m/rad and 1)."""
    data = robot.model.createData()
    frame = robot.frame_id(robot.end_effectors[0])
    J = pin.computeFrameJacobian(robot.model, data, q, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return float(np.linalg.svd(np.reshape(J, (6, robot.nv)), compute_uv=False)[min(6, robot.nv) - 1])


#: Smallest singular value of the tool Jacobian below which a home configuration counts as singular.
SINGULAR_HOME = 1e-3


def _home_candidates(robot: Robot) -> list[np.ndarray]:
    neutral = robot.clip(pin.neutral(robot.model))
    middle = np.where(np.isfinite(robot.q_min) & np.isfinite(robot.q_max), 0.5 * (robot.q_min + robot.q_max),
                      neutral)
    return [neutral, middle, 0.5 * (neutral + middle)]


def least_singular_home(robot: Robot) -> np.ndarray:
    """The default q_home: the least singular candidate (``_home_candidates``) for the first tool frame; when all
    are singular, the least singular of 16 seeded random configurations in the middle half of the limits
    (limits wider than ±π taken as ±π)."""
    best = max(_home_candidates(robot), key=lambda q: _singularity(robot, q))
    if _singularity(robot, best) >= SINGULAR_HOME:
        return best
    lo, hi = np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi)
    centre, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    rng = np.random.default_rng(0)
    samples = [robot.clip(centre + half * rng.uniform(-1.0, 1.0, robot.nq)) for _ in range(16)]
    return max(samples, key=lambda q: _singularity(robot, q))


def checked_home(robot: Robot, q_home: object) -> np.ndarray:
    q = robot.check_q(q_home, "q_home")
    sigma = _singularity(robot, q)
    if sigma < SINGULAR_HOME:
        raise InvalidInputError(f"q_home is singular for tool frame {robot.end_effectors[0]!r}: smallest singular "
                                f"value of its Jacobian {sigma:.2e} < {SINGULAR_HOME}; bend a joint (e.g. the elbow), "
                                "or pass q_home=None for taskqp's choice")
    return q
