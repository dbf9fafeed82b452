"""Perception: human skeleton and point-cloud streams (``streams``), their tracker (``tracker``), a synthetic
arm for tests and scenarios (``synthetic``), and camera-to-robot calibration (``calibration``)."""

from .calibration import MIN_PAIRS, as_rotation_translation, fit_rigid_transform, transform_points
from .streams import (
    ARM_EDGES,
    ARM_JOINTS,
    KINDS,
    NPZ_FORMAT,
    DroppedFrameWarning,
    HumanFrame,
    HumanStream,
    HumanStreamWarning,
    InvalidPointWarning,
    StampOrderWarning,
)
from .synthetic import arm_skeleton, look_at, synthetic_human_arm
from .tracker import HumanTracker, StreamPlayer

__all__ = [
    "ARM_EDGES",
    "ARM_JOINTS",
    "KINDS",
    "MIN_PAIRS",
    "NPZ_FORMAT",
    "DroppedFrameWarning",
    "HumanFrame",
    "HumanStream",
    "HumanStreamWarning",
    "HumanTracker",
    "InvalidPointWarning",
    "StampOrderWarning",
    "StreamPlayer",
    "arm_skeleton",
    "as_rotation_translation",
    "fit_rigid_transform",
    "look_at",
    "synthetic_human_arm",
    "transform_points",
]
