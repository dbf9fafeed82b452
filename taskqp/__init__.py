"""taskqp: velocity-level task control of redundant arms with obstacle avoidance (closed forms and QPs)."""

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
from .state import CriticalPoint, CriticalSet, State

__version__ = "0.1.0"

__all__ = [
    "BackendNotInstalledError",
    "Box",
    "Capsule",
    "CriticalPoint",
    "CriticalSet",
    "InfeasibleError",
    "InvalidInputError",
    "Obstacle",
    "PointCloud",
    "Robot",
    "Scene",
    "ShapeError",
    "Sphere",
    "State",
    "TaskqpError",
    "URDFError",
    "UnknownNameError",
    "UnsupportedStackError",
    "load_robot",
]
