"""The robots that ship with taskqp (URDFs in ``taskqp/robots/``, written by its ``generate.py``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..exceptions import UnknownNameError
from ..robots.generate import acceleration_limits
from .model import Robot


def _bundled_dir() -> Path:
    """The folder of the bundled URDFs (inside the installed package)."""
    return Path(str(resources.files("taskqp.robots")))


# Home configurations (rad): planar arms slightly bent so that the first step is not singular; the LWR with
# a bent elbow and the tool pointing forward and down.
_LWR_HOME = [0.0, -0.5, 0.0, 1.6, 0.0, -1.0, 0.0]
BUNDLED: dict[str, dict] = {
    "planar3": {"file": "planar3.urdf", "q_home": [0.4, -0.6, -0.6]},
    "planar4": {"file": "planar4.urdf", "q_home": [0.3, -0.4, -0.5, -0.5]},
    "planar5": {"file": "planar5.urdf", "q_home": [0.3, -0.3, -0.4, -0.4, -0.3]},
    "lwr": {"file": "lwr.urdf", "q_home": _LWR_HOME},
    "dual_lwr": {"file": "dual_lwr.urdf", "q_home": _LWR_HOME + _LWR_HOME},
}


def load_robot(name: str) -> Robot:
    """Load a bundled robot: ``"planar3"``, ``"planar4"``, ``"planar5"``, ``"lwr"`` or ``"dual_lwr"``."""
    if name not in BUNDLED:
        raise UnknownNameError("robot", name, list(BUNDLED))
    spec = BUNDLED[name]
    robot = Robot.from_urdf(_bundled_dir() / spec["file"], name=name)
    robot.ignored_pairs = None
    robot.q_home = robot.clip(np.array(spec["q_home"], dtype=float))
    robot.a_max = np.array(acceleration_limits(name))  # stated in taskqp/robots/generate.py (URDF has no such field)
    return robot

