"""Visualisation: a live meshcat view, standalone HTML animations, and headless-chromium helpers.

Needs the ``viz`` extra (meshcat, matplotlib): ``pip install 'taskqp[viz]'``.
"""

from .._extras import require

require("taskqp.viz (Meshcat views, animations and plots)", "viz", "meshcat", "matplotlib")

from .animation import record_animation, subsample_indices
from .browser import launch_chromium, screenshot
from .meshcat_scene import build_scene_tree, distance_color, obstacle_path, target_path, tool_path, trace_path
from .meshcat_server import MeshcatServer, close_all, start_server
from .meshcat_view import MeshcatView

__all__ = [
    "MeshcatServer",
    "MeshcatView",
    "build_scene_tree",
    "close_all",
    "distance_color",
    "launch_chromium",
    "obstacle_path",
    "record_animation",
    "screenshot",
    "start_server",
    "subsample_indices",
    "target_path",
    "tool_path",
    "trace_path",
]
