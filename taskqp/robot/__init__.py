"""The robot: its model and limits (``model.py``), collision shapes (``shapes.py``), URDF reduction
(``loading.py``), home configuration (``home.py``) and the bundled robots (``bundled.py``)."""

from .bundled import BUNDLED, _bundled_dir, load_robot
from .home import SINGULAR_HOME
from .model import DEFAULT_ACCELERATION, DEFAULT_ACCELERATION_TIME, Robot
from .shapes import MESH_MODES, LinkShape

__all__ = ["BUNDLED", "DEFAULT_ACCELERATION", "DEFAULT_ACCELERATION_TIME", "MESH_MODES", "SINGULAR_HOME",
           "LinkShape", "Robot", "_bundled_dir", "load_robot"]
