"""Live meshcat view of a robot among its obstacles: collision shapes, tool frames, targets, tool traces and
the critical points (closest robot–obstacle pairs) coloured by distance.

The drawing is in ``meshcat_scene`` (paths, colours, scene tree), the messages in ``meshcat_protocol`` and the
server process in ``meshcat_server``. ``MeshcatView(..., open_server=False)`` records the commands instead of
sending them (no server, no port): ``static_html()`` then gives a standalone page; ``record_animation`` builds
its animations this way.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from numpy.typing import ArrayLike

from ..exceptions import InvalidInputError, TaskqpError
from ..robot import Robot
from ..scene import Obstacle, PointCloud, Scene
from ..state import State
from .meshcat_protocol import (
    LiveWindow,
    RecordingWindow,
    Window,
    lower_object,
    lower_property,
    pack_line,
    pack_transform,
)
from .meshcat_scene import (
    CRITICAL_PATH,
    ROOT,
    TARGET_COLOR,
    build_scene_tree,
    distance_color,
    homogeneous,
    material,
    obstacle_matrix,
    obstacle_object,
    obstacle_path,
    obstacle_signature,
    set_camera,
    target_path,
    tool_object,
    trace_path,
)
from .meshcat_server import MeshcatServer, register_shutdown, release, start_server


@dataclass
class _DrawnObstacle:
    obstacle: Obstacle
    signature: tuple
    matrix: np.ndarray
    local_points: np.ndarray | None


# -- the live view ------------------------------------------------------------------------------------------------
class MeshcatView:
    """A meshcat view of ``robot`` and ``scene``: call ``update(state, target)`` once per control step.

    ``open_server=True`` starts a meshcat server on 127.0.0.1 (``url()`` gives the page); ``zmq_url`` connects
    to a running server instead; ``open_server=False`` without ``zmq_url`` records the scene offline
    (``static_html()``). ``d_m``/``d_i`` (m) colour the critical-point segments (red at or below ``d_m``,
    green beyond ``d_i``); segments are shown up to ``influence`` (m, default 1.5 ``d_i``). ``trace_length``
    tool positions are kept in the trace. Use as a context manager or call ``close()``.
    """

    def __init__(self, robot: Robot, scene: Scene | None = None, *, open_server: bool = True,
                 zmq_url: str | None = None, d_m: float = 0.2, d_i: float = 0.4, influence: float | None = None,
                 trace_length: int = 300, tools: Sequence[str] | None = None, camera: bool = True) -> None:
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"MeshcatView: expected a taskqp Robot, received {type(robot).__name__}")
        if scene is not None and not isinstance(scene, Scene):
            raise InvalidInputError(f"MeshcatView: expected a taskqp Scene, received {type(scene).__name__}")
        if not (0 <= d_m < d_i):
            raise InvalidInputError(f"MeshcatView: need 0 <= d_m < d_i, received d_m={d_m} m, d_i={d_i} m")
        self.robot = robot
        self.scene = scene
        self.d_m, self.d_i = float(d_m), float(d_i)
        self.influence = 1.5 * self.d_i if influence is None else float(influence)
        self.server: MeshcatServer | None = None
        window: Window
        if zmq_url is not None:
            window = LiveWindow(zmq_url)
        elif open_server:
            self.server = start_server()
            try:
                window = LiveWindow(self.server.zmq_url, self.server.web_url, self.server.process)
            except BaseException:
                self.server.stop()
                raise
        else:
            window = RecordingWindow()
        self._window = window
        self._finalizer = register_shutdown(self, window, self.server, live=not isinstance(window, RecordingWindow))
        self.vis = meshcat.Visualizer(window=window)
        try:
            with window.batch():
                self.vis[ROOT].delete()
                self.layout = build_scene_tree(self.vis, robot, scene, tools, camera)
        except BaseException:
            self.close()
            raise
        self.tools = list(self.layout.tools)
        self._traces: dict[str, deque[np.ndarray]] = {f: deque(maxlen=max(int(trace_length), 0)) for f in self.tools}
        self._drawn: dict[str, _DrawnObstacle] = {}
        if scene is not None:
            self._drawn = {o.name: _DrawnObstacle(o, obstacle_signature(o), obstacle_matrix(o),
                                                  obstacle_object(o)[1]) for o in scene}
        self._targets: dict[str, bool] = {}         # tool frame -> target drawn with axes
        self._critical_visible = False
        self._state: State | None = None
        self._sent: dict[str, np.ndarray] = {}      # node -> last transform sent

    # -- information ---------------------------------------------------------------------------------------------
    def url(self) -> str | None:
        """URL of the live page (``http://127.0.0.1:<port>/static/``), None for an offline view."""
        return self._window.web_url

    @property
    def zmq_url(self) -> str | None:
        """The server's zmq address, None offline."""
        return self._window.zmq_url

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    # -- per step ------------------------------------------------------------------------------------------------
    def update(self, state: State | np.ndarray, target: Any = None) -> None:
        """Show ``state`` (a State, or a configuration q in rad): joints, tools, traces, obstacles, critical points.

        ``target``: a position (3,) in m, a pinocchio.SE3 or a 4 x 4 pose for the first tool, or a dict
        {tool frame: target}; None keeps the previous targets. One batch of meshcat messages per call.
        """
        if self.closed:
            raise TaskqpError("MeshcatView.update: the view is closed")
        if isinstance(state, State) and state.robot.model.njoints != self.robot.model.njoints:
            raise InvalidInputError(f"MeshcatView.update: the state is of robot {state.robot.name!r}, "
                                    f"the view shows {self.robot.name!r}")
        if not isinstance(state, State):
            if self._state is None:
                self._state = State(self.robot, state, self.scene)
            state = self._state.update(state)
        data = state.data
        window = self._window
        with window.batch():
            for joint, node in self.layout.joints:
                self._set_transform(node, data.oMi[joint].homogeneous)
            for frame, (fid, node) in self.layout.tools.items():
                pose = data.oMf[fid]
                self._set_transform(node, pose.homogeneous)
                self._extend_trace(frame, pose.translation)
            scene = self.scene if self.scene is not None else state.scene
            self._sync_obstacles(scene)
            if target is not None:
                self._set_targets(target)
            self._draw_critical(state)

    def _set_transform(self, node: str, matrix: np.ndarray) -> None:
        last = self._sent.get(node)
        if last is not None and np.array_equal(last, matrix):
            return
        self._sent[node] = matrix
        self._window.push("set_transform", node, pack_transform(node, matrix))

    def flush(self) -> None:
        """Wait until the server has received everything sent so far (``update`` does not wait)."""
        self._window.flush()

    def _extend_trace(self, frame: str, position: np.ndarray) -> None:
        trace = self._traces[frame]
        if trace.maxlen == 0 or (trace and np.linalg.norm(trace[-1] - position) < 1e-4):
            return
        trace.append(position.copy())
        if len(trace) >= 2:
            node = trace_path(frame)
            self._window.push("set_object", node, pack_line(node, np.array(trace)))

    def clear_traces(self) -> None:
        """Forget the tool traces."""
        for frame, trace in self._traces.items():
            trace.clear()
            self.vis[trace_path(frame)].delete()

    def _sync_obstacles(self, scene: Scene | None) -> None:
        window = self._window
        current = {} if scene is None else {o.name: o for o in scene}
        for name in [n for n in self._drawn if n not in current]:
            del self._drawn[name]
            self.vis[obstacle_path(name)].delete()
        for name, obstacle in current.items():
            node = obstacle_path(name)
            drawn = self._drawn.get(name)
            matrix = obstacle_matrix(obstacle)
            signature = obstacle_signature(obstacle)
            local = None
            if isinstance(obstacle, PointCloud):
                local = np.asarray(obstacle.points) - obstacle.position
            redraw = (drawn is None or drawn.obstacle is not obstacle or drawn.signature != signature
                      or (local is not None and (drawn.local_points is None or drawn.local_points.shape != local.shape
                                                 or not np.allclose(drawn.local_points, local, atol=1e-9))))
            if redraw:
                obj, local = obstacle_object(obstacle)
                window.push("set_object", node, umsgpack.packb(lower_object(obj, node)))
            if redraw or drawn is None or not np.array_equal(drawn.matrix, matrix):
                window.push("set_transform", node, pack_transform(node, matrix))
            self._drawn[name] = _DrawnObstacle(obstacle, signature, matrix, local)

    def _set_targets(self, target: Any) -> None:
        targets = target if isinstance(target, Mapping) else {self.tools[0]: target}
        for frame, value in targets.items():
            if frame not in self.layout.tools:
                raise InvalidInputError(f"MeshcatView: target for unknown tool {frame!r}; tools: {self.tools}")
            matrix, oriented = _target_matrix(value)
            node = target_path(frame)
            if frame not in self._targets or (oriented and not self._targets[frame]):
                self.vis[node].set_object(mg.Mesh(mg.Sphere(0.025), material(TARGET_COLOR, 0.7)))
                if oriented:
                    self.vis[f"{node}/axes"].set_object(tool_object(0.06))
                self._targets[frame] = oriented or self._targets.get(frame, False)
            self._window.push("set_transform", node, pack_transform(node, matrix))

    def _draw_critical(self, state: State) -> None:
        critical = state.critical_set(self.influence)
        node = CRITICAL_PATH
        if len(critical) == 0:
            if self._critical_visible:
                self._window.push("set_property", node, umsgpack.packb(lower_property(node, "visible", False)),
                                  "visible")
                self._critical_visible = False
            return
        points = np.empty((2 * len(critical), 3))
        points[0::2] = critical.point_robot
        points[1::2] = critical.point_obstacle
        colors = np.repeat(distance_color(critical.distance, self.d_m, self.d_i), 2, axis=0)
        self._window.push("set_object", node, pack_line(node, points, colors, segments=True))
        if not self._critical_visible:
            self._window.push("set_property", node, umsgpack.packb(lower_property(node, "visible", True)),
                              "visible")
            self._critical_visible = True

    # -- camera, export, shutdown ------------------------------------------------------------------------------
    def set_camera(self, eye: ArrayLike, target: ArrayLike, fov: float = 40.0) -> None:
        """Camera at ``eye`` looking at ``target`` (world frame, m), vertical field of view ``fov`` (deg)."""
        with self._window.batch():
            set_camera(self.vis, eye, target, fov)

    def static_html(self) -> str:
        """The current scene as one standalone HTML page (no server or network needed to render it)."""
        return self._window.get_scene()

    def save_html(self, path: str | Path) -> Path:
        """Write ``static_html()`` to ``path`` (parent folders created) and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.static_html(), encoding="utf-8")
        return path

    def close(self) -> None:
        """Stop the server this view started (waits for the process) and release the connection."""
        release(self._finalizer)

    def __enter__(self) -> MeshcatView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        where = self.url() or "offline"
        return f"MeshcatView({self.robot.name!r}, {where}{', closed' if self.closed else ''})"


def _target_matrix(value: Any) -> tuple[np.ndarray, bool]:
    """(4 x 4 pose, has orientation) of a target given as a position (3,), an SE3 or a 4 x 4 matrix."""
    if isinstance(value, pin.SE3):
        return value.homogeneous, True
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        return homogeneous(np.eye(3), arr), False
    if arr.shape == (4, 4):
        return arr, True
    raise InvalidInputError(f"MeshcatView: a target is a position (3,), a pinocchio.SE3 or a 4 x 4 pose, "
                            f"received shape {arr.shape}")
