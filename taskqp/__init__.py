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

__version__ = "0.1.0"

__all__ = [
    "BackendNotInstalledError",
    "InfeasibleError",
    "InvalidInputError",
    "ShapeError",
    "TaskqpError",
    "URDFError",
    "UnknownNameError",
    "UnsupportedStackError",
]
