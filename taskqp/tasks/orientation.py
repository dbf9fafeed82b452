"""OrientationTask: the orientation of a robot frame follows a target rotation (SO(3) log error, eq. 13)."""

from __future__ import annotations

from .frame import FrameTask


class OrientationTask(FrameTask):
    """Track a target rotation of ``frame``: e = log3(R_d R^T) (rad, world axes); ``axes`` among rx ry rz."""

    _allowed = ("rx", "ry", "rz")
    unit = "rad"
