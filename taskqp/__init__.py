"""taskqp: velocity-level task control of redundant arms with obstacle avoidance (closed forms and QPs)."""

from .constraints import AccelerationLimits, CollisionConstraint, JointLimits, VelocityLimits
from .controller import Controller
from .exceptions import (
    BackendNotInstalledError,
    InfeasibleError,
    InvalidInputError,
    ShapeError,
    TaskqpError,
    UnknownNameError,
    UnsupportedStackError,
    URDFError,
)
from .robot import Robot, load_robot
from .scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere
from .solve import METHODS, Solution, solve
from .solvers.closed_form import VariableDamping
from .state import CriticalPoint, CriticalSet, State
from .tasks import (
    AvoidanceTask,
    FrameTask,
    GradientTask,
    JointTask,
    OrientationTask,
    PositionTask,
    PostureTask,
    RelativeFrameTask,
    Task,
)
from .trajectories import DMP, DMPRollout, ObstacleCoupling

__version__ = "0.1.0"

__all__ = [
    "DMP",
    "METHODS",
    "AccelerationLimits",
    "AvoidanceTask",
    "BackendNotInstalledError",
    "Box",
    "Capsule",
    "CollisionConstraint",
    "Controller",
    "CriticalPoint",
    "CriticalSet",
    "DMPRollout",
    "FrameTask",
    "GradientTask",
    "InfeasibleError",
    "InvalidInputError",
    "JointLimits",
    "JointTask",
    "Obstacle",
    "ObstacleCoupling",
    "OrientationTask",
    "PointCloud",
    "PositionTask",
    "PostureTask",
    "RelativeFrameTask",
    "Robot",
    "Scene",
    "ShapeError",
    "Solution",
    "Sphere",
    "State",
    "Task",
    "TaskqpError",
    "URDFError",
    "UnknownNameError",
    "UnsupportedStackError",
    "VariableDamping",
    "VelocityLimits",
    "load_robot",
    "solve",
]
