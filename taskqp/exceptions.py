"""Exceptions raised by taskqp: one base class, one subclass per kind of user mistake or failure."""

from __future__ import annotations

from typing import Any


class TaskqpError(Exception):
    """Base class of every error taskqp raises on purpose."""


class InvalidInputError(TaskqpError, ValueError):
    """An argument has the wrong value (NaN, negative size, contradictory bounds, ...)."""


class ShapeError(InvalidInputError):
    """An array has the wrong shape; the message gives the expected and the received shape."""

    def __init__(self, what: str, expected: Any, received: Any) -> None:
        self.expected = expected
        self.received = received
        super().__init__(f"{what}: expected shape {expected}, received {received}")


class UnknownNameError(TaskqpError, KeyError):
    """A name (robot, frame, link, obstacle, method, backend, scenario) is not known; lists the valid ones."""

    def __init__(self, kind: str, name: object, valid: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class URDFError(TaskqpError):
    """A URDF file is missing or cannot be parsed."""


class UnsupportedStackError(TaskqpError):
    """A solver method cannot take the given task stack (it says why instead of dropping a task)."""


class BackendNotInstalledError(TaskqpError, ImportError):
    """A QP backend is known but its package is not installed; the message names the extra to install."""


class InfeasibleError(TaskqpError):
    """A QP level has no solution; carries the level, the rows and the problem for inspection."""

    def __init__(self, message: str, level: int | None = None, rows: list[str] | None = None,
                 problem: Any = None) -> None:
        self.level = level
        self.rows = rows or []
        self.problem = problem
        super().__init__(message)
