"""Tasks: each gives a Jacobian, a desired task velocity ẋ = ẋ_d + K e and an error at a State."""

from .avoidance import AvoidanceTask, AvoidanceTerms
from .base import Task, TaskTerms
from .frame import FrameTask
from .gradient import GradientTask, joint_limit_criterion, manipulability, manipulability_criterion
from .joint import JointTask
from .orientation import OrientationTask
from .position import PositionTask
from .posture import PostureTask
from .relative import RelativeFrameTask

__all__ = [
    "AvoidanceTask",
    "AvoidanceTerms",
    "FrameTask",
    "GradientTask",
    "JointTask",
    "OrientationTask",
    "PositionTask",
    "PostureTask",
    "RelativeFrameTask",
    "Task",
    "TaskTerms",
    "joint_limit_criterion",
    "manipulability",
    "manipulability_criterion",
]
