"""PositionTask: the position of a robot frame follows a target point (eq. 4, 12)."""

from __future__ import annotations

from .frame import FrameTask


class PositionTask(FrameTask):
    """Track a target position (m) of ``frame``; ``axes`` among ``x y z`` (``"xy"`` for planar arms)."""

    _allowed = ("x", "y", "z")
    unit = "m"
