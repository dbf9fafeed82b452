"""Hard constraints on q̇: joint position, velocity and acceleration limits, and collision velocity dampers."""

from .acceleration_limits import AccelerationLimits
from .base import Constraint, ConstraintRows, StepContext
from .collision import CollisionConstraint
from .joint_limits import JointLimits
from .velocity_limits import VelocityLimits

__all__ = [
    "AccelerationLimits",
    "CollisionConstraint",
    "Constraint",
    "ConstraintRows",
    "JointLimits",
    "StepContext",
    "VelocityLimits",
]
