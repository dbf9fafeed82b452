"""Live meshcat view of a robot among its obstacles: collision shapes, tool frames, targets, tool traces and
the critical points (closest robot–obstacle pairs) coloured by distance.

The meshcat server is started here, bound to 127.0.0.1 only (meshcat 0.3.2's own ``Visualizer()`` serves
its web page on every interface), and stopped by ``close()``, at interpreter exit, on SIGTERM/SIGINT, and by
the server itself when its parent process disappears (even after SIGKILL).

Object paths (meshcat scene tree, world frame = taskqp world frame, m):

- ``/taskqp/robot/links/<joint name>``: one node per joint carrying collision shapes, transform = joint pose;
  the shapes are its children ``<geometry name>``,
- ``/taskqp/robot/<tool frame>`` (e.g. ``/taskqp/robot/ee``): transform = tool pose (small triad),
- ``/taskqp/obstacles/<obstacle name>``: transform = obstacle pose,
- ``/taskqp/target/<tool frame>``: the tool's target, ``/taskqp/trace/<tool frame>``: its recent path,
- ``/taskqp/critical``: one segment per critical point, green beyond d_i, red at or below d_m.

``MeshcatView(..., open_server=False)`` records the commands instead of sending them (no server, no port):
``static_html()`` then gives a standalone page; ``record_animation`` builds its animations this way.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import warnings
import weakref
from collections import OrderedDict, deque
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import coal
import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
import zmq

from ..exceptions import InvalidInputError, TaskqpError
from ..robot import Robot
from ..scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere, rotation_z_to
from ..state import State

ROOT = "/taskqp"
ROBOT_PATH = "/taskqp/robot"
LINKS_PATH = "/taskqp/robot/links"
OBSTACLES_PATH = "/taskqp/obstacles"
TARGET_PATH = "/taskqp/target"
TRACE_PATH = "/taskqp/trace"
CRITICAL_PATH = "/taskqp/critical"
GRID_PATH = "/taskqp/grid"

# Link colours (a qualitative palette without pure red and green, which encode distances).
LINK_COLORS = (0x4E79A7, 0xF28E2B, 0x76B7B2, 0xB07AA1, 0xEDC948, 0x86BCB6, 0x9C755F, 0xA0CBE8, 0xFF9DA7,
               0xBAB0AC)
OBSTACLE_COLOR = 0xD9534F
TARGET_COLOR = 0x2CA02C
TOOL_COLOR = 0x2F3B4C
TRACE_COLOR = 0x34495E
GRID_COLOR = 0xB4BAC2
_INFLATE = 1e-3  # m: shapes of consecutive links drawn 0, 1 or 2 mm larger (no z-fighting where they overlap)


def tool_path(frame: str) -> str:
    """Scene-tree path of a tool frame object, e.g. ``/taskqp/robot/ee``."""
    return f"{ROBOT_PATH}/{_clean(frame)}"


def obstacle_path(name: str) -> str:
    """Scene-tree path of an obstacle, ``/taskqp/obstacles/<name>``."""
    return f"{OBSTACLES_PATH}/{_clean(name)}"


def joint_path(robot: Robot, joint: int) -> str:
    """Scene-tree path of the node that carries the collision shapes of ``joint`` (pinocchio joint id)."""
    return f"{LINKS_PATH}/{_clean(robot.model.names[joint])}"


def target_path(frame: str) -> str:
    """Scene-tree path of the target of tool ``frame``."""
    return f"{TARGET_PATH}/{_clean(frame)}"


def trace_path(frame: str) -> str:
    """Scene-tree path of the trace (recent positions) of tool ``frame``."""
    return f"{TRACE_PATH}/{_clean(frame)}"


def _clean(name: str) -> str:
    return str(name).replace("/", "_") or "_"


def distance_color(distance: np.ndarray, d_m: float, d_i: float) -> np.ndarray:
    """RGB in [0, 1] per distance (m): red at or below ``d_m``, green at or beyond ``d_i``, through yellow."""
    d = np.atleast_1d(np.asarray(distance, dtype=float))
    s = np.clip((d - d_m) / max(d_i - d_m, 1e-12), 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - s)), np.minimum(1.0, 2.0 * s), np.zeros_like(s)], axis=-1)
    return rgb * np.array([0.9, 0.75, 0.0])


# -- meshcat message encoding ---------------------------------------------------------------------------------
_F8 = np.dtype([("marker", "u1"), ("value", ">f8")])
_TRANSFORM_HEADS: dict[str, bytes] = {}


def pack_transform(path: str, matrix: np.ndarray) -> bytes:
    """msgpack bytes of meshcat's ``set_transform`` command (same as ``umsgpack.packb(SetTransform.lower())``)."""
    head = _TRANSFORM_HEADS.get(path)
    if head is None:
        head = (b"\x83" + umsgpack.packb("type") + umsgpack.packb("set_transform") + umsgpack.packb("path")
                + umsgpack.packb(path) + umsgpack.packb("matrix") + b"\xdc\x00\x10")
        _TRANSFORM_HEADS[path] = head
    values = np.empty(16, _F8)
    values["marker"] = 0xCB
    values["value"] = np.asarray(matrix, dtype=float).T.reshape(16)  # column-major, as three.js reads it
    return head + values.tobytes()


_MARKS = (b"taskqp:array:0:#", b"taskqp:array:1:#")  # 16 bytes each: msgpack fixext16 placeholders
_LINE_TEMPLATES: dict[tuple, list[bytes]] = {}


def pack_line(path: str, points: np.ndarray, colors: np.ndarray | None = None, segments: bool = False,
              color: int = TRACE_COLOR) -> bytes:
    """msgpack bytes of ``set_object`` for a polyline (or pairs of points with ``segments``) through ``points``
    (N, 3) in m, one colour or per-vertex ``colors`` (N, 3) in [0, 1]; the non-array part is packed once."""
    key = (path, colors is not None, segments, color)
    parts = _LINE_TEMPLATES.get(key)
    if parts is None:
        dummy = np.zeros((2, 3))
        data = _lower_object(_line(dummy, color, None if colors is None else dummy, segments), path)
        attributes = data["object"]["geometries"][0]["data"]["attributes"]
        names = ["position"] + (["color"] if colors is not None else [])
        for mark, name in zip(_MARKS, names, strict=False):
            attributes[name]["array"] = umsgpack.Ext(0x17, mark)
        rest = umsgpack.packb(data)
        parts = []
        for mark in _MARKS[:len(names)]:
            head, rest = rest.split(b"\xd8\x17" + mark, 1)
            parts.append(head)
        parts.append(rest)
        _LINE_TEMPLATES[key] = parts
    arrays = [points] if colors is None else [points, colors]
    out = [parts[0]]
    for part, array in zip(parts[1:], arrays, strict=True):
        raw = np.ascontiguousarray(array, dtype=np.float32).tobytes()   # (N, 3) row-major = x0 y0 z0 x1 ...
        out += [b"\xc9", len(raw).to_bytes(4, "big"), b"\x17", raw, part]  # ext32, Float32Array
    return b"".join(out)


def _lower_object(obj: Any, path: str) -> dict:
    return {"type": "set_object", "object": obj.lower(), "path": path}


def _lower_property(path: str, key: str, value: Any) -> dict:
    return {"type": "set_property", "path": path, "property": key, "value": value}


def _f32(points: np.ndarray) -> np.ndarray:
    """(N, 3) points as the (3, N) float32 array meshcat packs."""
    return np.ascontiguousarray(np.asarray(points, dtype=np.float32).T)


class _Window(Protocol):
    server_proc: subprocess.Popen | None
    web_url: str | None
    zmq_url: str | None

    def send(self, command: Any) -> None: ...
    def push(self, kind: str, path: str, payload: bytes, key: str = "") -> None: ...
    def batch(self) -> contextlib.AbstractContextManager[None]: ...
    def get_scene(self) -> str: ...
    def flush(self) -> None: ...
    def close(self, flush: bool = True) -> None: ...


class _LiveWindow:
    """A meshcat window talking to a zmq server.

    Commands inside ``batch()`` go out pipelined and the batch returns without waiting: its replies are
    collected before the next message is sent (or by ``flush()``), so the server works while the caller
    computes the next step. Commands outside a batch wait for their reply, as meshcat's own window does.
    """

    def __init__(self, zmq_url: str, web_url: str | None = None, server_proc: subprocess.Popen | None = None,
                 timeout: float = 10.0) -> None:
        self.zmq_url = zmq_url
        self.server_proc = server_proc
        self._timeout_ms = int(timeout * 1000)
        self._socket = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(zmq_url)
        self._pending: list[list[bytes]] | None = None
        self._outstanding = 0
        self.web_url = web_url if web_url is not None else self._roundtrip([[b"url"]])[0].decode()

    def send(self, command: Any) -> None:
        data = command.lower()
        self.push(data["type"], data.get("path", ""), umsgpack.packb(data))

    def push(self, kind: str, path: str, payload: bytes, key: str = "") -> None:
        frames = [kind.encode(), path.encode(), payload]
        if self._pending is not None:
            self._pending.append(frames)
        else:
            self._roundtrip([frames])

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        if self._pending is not None:  # nested: the outer batch sends
            yield
            return
        self._pending = []
        try:
            yield
        finally:
            messages, self._pending = self._pending, None
            if messages:
                self._send(messages)

    def _send(self, messages: list[list[bytes]]) -> None:
        self.flush()
        for frames in messages:
            self._socket.send_multipart([b"", *frames])
        self._outstanding = len(messages)

    def _receive(self) -> bytes:
        if not self._socket.poll(self._timeout_ms):
            self._socket.close(linger=0)
            raise TaskqpError(f"meshcat server at {self.zmq_url} did not answer within "
                              f"{self._timeout_ms / 1000:.1f} s (is it still running?)")
        return self._socket.recv_multipart()[-1]

    def flush(self) -> None:
        """Wait until the server has taken every command sent so far."""
        if self._socket.closed:
            raise TaskqpError("meshcat view is closed")
        while self._outstanding:
            self._receive()
            self._outstanding -= 1

    def _roundtrip(self, messages: list[list[bytes]]) -> list[bytes]:
        self._send(messages)
        replies = [self._receive() for _ in messages]
        self._outstanding = 0
        return replies

    def get_scene(self) -> str:
        return self._roundtrip([[b"get_scene"]])[0].decode("utf-8")

    def close(self, flush: bool = True) -> None:
        """Close the connection; ``flush`` first waits (at most 1 s) for the server to take what was sent."""
        if not self._socket.closed:
            if flush:
                with contextlib.suppress(TaskqpError, zmq.ZMQError):
                    self._timeout_ms = min(self._timeout_ms, 1000)
                    self.flush()
            if not self._socket.closed:
                self._socket.close(linger=0)


class _RecordingWindow:
    """A meshcat window without a server: keeps the latest command per (type, path, property) in order.

    ``get_scene()`` returns a standalone HTML page (meshcat's viewer inlined, commands decoded synchronously).
    """

    server_proc = None
    web_url = None
    zmq_url = None

    def __init__(self) -> None:
        self._log: OrderedDict[tuple[str, str, str], bytes] = OrderedDict()

    def send(self, command: Any) -> None:
        data = command.lower()
        self.push(data["type"], data.get("path", ""), umsgpack.packb(data), str(data.get("property", "")))

    def push(self, kind: str, path: str, payload: bytes, key: str = "") -> None:
        if kind == "delete":
            prefix = path.rstrip("/") + "/"
            for k in [k for k in self._log if k[1] == path or k[1].startswith(prefix)]:
                del self._log[k]
        entry = (kind, path, key)
        self._log.pop(entry, None)
        self._log[entry] = payload

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        yield

    def flush(self) -> None:
        pass

    def close(self, flush: bool = True) -> None:
        pass

    def commands(self) -> list[bytes]:
        """The recorded msgpack commands in replay order (animations last)."""
        items = list(self._log.items())
        return ([p for k, p in items if k[0] != "set_animation"]
                + [p for k, p in items if k[0] == "set_animation"])

    def get_scene(self) -> str:
        return standalone_html(self.commands())


def _viewer_js() -> str:
    path = Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js"
    return path.read_text(encoding="utf-8")


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) {{
    var text = atob(commands[i]);
    var bytes = new Uint8Array(text.length);
    for (var j = 0; j < text.length; j++) {{ bytes[j] = text.charCodeAt(j); }}
    viewer.handle_command_bytearray(bytes);
  }}
  window.taskqp_ready = true;
}})();
</script>
</body>
</html>
"""


def standalone_html(commands: Sequence[bytes], title: str = "taskqp") -> str:
    """One HTML page that renders meshcat ``commands`` (msgpack bytes) from file://, with no server or network."""
    encoded = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    return _HTML.format(title=title, viewer_js=_viewer_js().replace("</script", "<\\/script"), commands=encoded)


# -- the server -------------------------------------------------------------------------------------------------
_SERVER_SCRIPT = r"""
import json, os, sys
import tornado.ioloop, tornado.web
_listen = tornado.web.Application.listen
def _listen_local(self, port, address=None, **kwargs):
    return _listen(self, port, "127.0.0.1", **kwargs)
tornado.web.Application.listen = _listen_local
from meshcat.servers.zmqserver import ZMQWebSocketBridge
parent = int(sys.argv[1])
bridge = ZMQWebSocketBridge(host="127.0.0.1")
sys.stdout.write(json.dumps({"zmq_url": bridge.zmq_url, "web_url": bridge.web_url}) + "\n")
sys.stdout.flush()
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)
os.dup2(null, 2)
def _watch():
    if os.getppid() != parent:
        os._exit(0)
tornado.ioloop.PeriodicCallback(_watch, 200).start()
bridge.run()
"""


@dataclass
class MeshcatServer:
    """A meshcat server subprocess listening on 127.0.0.1 (zmq and web ports)."""

    process: subprocess.Popen
    zmq_url: str
    web_url: str

    @property
    def pid(self) -> int:
        return self.process.pid

    def stop(self, timeout: float = 3.0) -> None:
        """Terminate the process (kill after ``timeout`` s) and wait for it."""
        _stop_process(self.process, timeout)


def start_server(timeout: float = 15.0) -> MeshcatServer:
    """Start a meshcat server bound to 127.0.0.1 (zmq from port 6000, web from 7000: the first free ones).

    The server exits by itself when this process dies, whatever the signal.
    """
    env = dict(os.environ)
    meshcat_root = str(Path(meshcat.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (meshcat_root, env.get("PYTHONPATH", "")) if p)
    proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER_SCRIPT, str(os.getpid())],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while True:
        remaining = deadline - time.monotonic()
        ready, _, _ = select.select([proc.stdout], [], [], max(remaining, 0.0))
        if not ready:
            _stop_process(proc)
            raise TaskqpError(f"the meshcat server did not start within {timeout:.0f} s")
        line = proc.stdout.readline()
        if not line:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            _stop_process(proc)
            raise TaskqpError(f"the meshcat server exited at start (code {proc.returncode}): {err.strip()}")
        try:
            urls = json.loads(line)
        except ValueError:
            continue
        proc.stdout.close()
        if proc.stderr:
            proc.stderr.close()
        return MeshcatServer(proc, urls["zmq_url"], urls["web_url"])


def _stop_process(proc: subprocess.Popen, timeout: float = 3.0) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            proc.wait()
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None and not pipe.closed:
            pipe.close()


# every open live view's shutdown; run at exit and on SIGTERM/SIGINT
_SHUTDOWNS: set[weakref.finalize] = set()
_PREVIOUS_HANDLERS: dict[int, Any] = {}
_HANDLERS_LOCK = threading.Lock()
_IN_SIGNAL = [False]


def _shutdown(window: _Window, server: MeshcatServer | None) -> None:
    # waiting for the server only matters when it outlives us, and never inside a signal handler
    window.close(flush=server is None and not _IN_SIGNAL[0])
    if server is not None:
        server.stop()


def close_all() -> None:
    """Close every open MeshcatView (stops the servers they started)."""
    for finalizer in list(_SHUTDOWNS):
        finalizer()
    _SHUTDOWNS.clear()


def _on_signal(signum: int, frame: Any) -> None:
    _IN_SIGNAL[0] = True
    try:
        close_all()
    finally:
        _IN_SIGNAL[0] = False
    previous = _PREVIOUS_HANDLERS.get(signum, signal.SIG_DFL)
    if callable(previous):
        previous(signum, frame)  # SIGINT: raises KeyboardInterrupt
    else:  # default action: die of the same signal
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)


def _install_signal_handlers() -> None:
    with _HANDLERS_LOCK:
        if _PREVIOUS_HANDLERS or threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGTERM, signal.SIGINT):
            previous = signal.getsignal(signum)
            if previous in (signal.SIG_IGN, None):  # ignored, or owned by C code: leave it alone
                continue
            _PREVIOUS_HANDLERS[signum] = previous
            signal.signal(signum, _on_signal)
        atexit.register(close_all)


# -- geometry ------------------------------------------------------------------------------------------------
def capsule_mesh(radius: float, length: float, segments: int = 32, rings: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of a capsule along z, centred at 0: vertices (V, 3) in m and faces (F, 3)."""
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    phi = np.linspace(0.0, 0.5 * np.pi, rings + 1)[1:]           # from the pole (excluded) to the equator
    half = 0.5 * length
    ring_z = np.concatenate([half + radius * np.cos(phi), -half - radius * np.cos(phi[::-1])])
    ring_r = np.concatenate([radius * np.sin(phi), radius * np.sin(phi[::-1])])
    n_rings = len(ring_z)
    ring_pts = np.stack([ring_r[:, None] * np.cos(theta)[None], ring_r[:, None] * np.sin(theta)[None],
                         np.repeat(ring_z[:, None], segments, axis=1)], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0.0, 0.0, half + radius], ring_pts, [0.0, 0.0, -half - radius]])
    top, bottom = 0, len(vertices) - 1
    j = np.arange(segments)
    jn = (j + 1) % segments
    faces = [np.stack([np.full(segments, top), 1 + j, 1 + jn], axis=1)]
    for i in range(n_rings - 1):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        faces.append(np.stack([a + j, b + j, b + jn], axis=1))
        faces.append(np.stack([a + j, b + jn, a + jn], axis=1))
    last = 1 + (n_rings - 1) * segments
    faces.append(np.stack([last + j, np.full(segments, bottom), last + jn], axis=1))
    return vertices, np.vstack(faces).astype(np.uint32)


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = rotation
    M[:3, 3] = translation
    return M


def _material(color: int, opacity: float = 1.0) -> mg.MeshPhongMaterial:
    return mg.MeshPhongMaterial(color=color, opacity=opacity, shininess=40)


def _capsule_object(radius: float, length: float, color: int, opacity: float = 1.0) -> mg.Mesh:
    vertices, faces = capsule_mesh(radius, length)
    return mg.Mesh(mg.TriangularMeshGeometry(vertices, faces), _material(color, opacity))


def _line(points: np.ndarray, color: int | None = None, colors: np.ndarray | None = None,
          segments: bool = False) -> mg.Object:
    geometry = mg.PointsGeometry(_f32(points), None if colors is None else _f32(colors))
    material = (mg.LineBasicMaterial(vertexColors=True) if colors is not None
                else mg.LineBasicMaterial(color=color if color is not None else TRACE_COLOR))
    return mg.LineSegments(geometry, material) if segments else mg.Line(geometry, material)


def _tool_object(scale: float = 0.08) -> mg.Object:
    return mg.triad(scale)


def _obstacle_object(obstacle: Obstacle) -> tuple[mg.Object, np.ndarray | None]:
    """The meshcat object of an obstacle (in its own frame) and, for point clouds, the local points."""
    if isinstance(obstacle, Sphere):
        return mg.Mesh(mg.Sphere(obstacle.radius), _material(OBSTACLE_COLOR, 0.6)), None
    if isinstance(obstacle, Capsule):
        return _capsule_object(obstacle.radius, obstacle.length, OBSTACLE_COLOR, 0.6), None
    if isinstance(obstacle, Box):
        return mg.Mesh(mg.Box(list(obstacle.size)), _material(OBSTACLE_COLOR, 0.6)), None
    if isinstance(obstacle, PointCloud):
        local = np.asarray(obstacle.points, dtype=float) - obstacle.position
        colors = np.tile([0.85, 0.33, 0.31], (len(local), 1))
        size = max(2.0 * obstacle.radius, 0.01)
        return mg.Points(mg.PointsGeometry(_f32(local), _f32(colors)), mg.PointsMaterial(size=size)), local
    raise InvalidInputError(f"obstacle {obstacle.name!r}: cannot draw a {type(obstacle).__name__}")


def _obstacle_signature(obstacle: Obstacle) -> tuple:
    return (type(obstacle).__name__, float(getattr(obstacle, "radius", 0.0)), float(getattr(obstacle, "length", 0.0)),
            tuple(np.asarray(getattr(obstacle, "size", ()), dtype=float).tolist()))


def obstacle_matrix(obstacle: Obstacle) -> np.ndarray:
    """World pose (4 x 4) of an obstacle's drawing: rotation and position (centroid for point clouds)."""
    rotation = np.eye(3) if isinstance(obstacle, PointCloud) else obstacle.rotation
    return _homogeneous(rotation, obstacle.position)


# -- the scene tree shared by the live view and the animations ------------------------------------------------
@dataclass
class SceneLayout:
    """What ``build_scene_tree`` drew: the moving nodes to update per step."""

    joints: list[tuple[int, str]]                   # (pinocchio joint id, node path), joints carrying shapes
    tools: dict[str, tuple[int, str]]               # tool frame -> (frame id, node path)
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))   # camera target, m
    reach: float = 1.0                              # robot size scale, m


def _robot_extent(robot: Robot) -> tuple[np.ndarray, float, bool]:
    """(centre of the robot at q_home for planar robots, else its base; reach in m; planar?)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_home)
    joints = np.array([data.oMi[j].translation for j in range(robot.model.njoints)])
    tools = np.array([data.oMf[robot.frame_id(f)].translation for f in robot.end_effectors])
    points = np.vstack([joints, tools])
    chain = [float(np.linalg.norm(data.oMi[j].translation - data.oMi[robot.model.parents[j]].translation))
             for j in range(1, robot.model.njoints)]
    tool_offsets = [float(np.linalg.norm(robot.model.frames[robot.frame_id(f)].placement.translation))
                    for f in robot.end_effectors]
    n_chains = max(len(robot.end_effectors), 1)
    reach = max(sum(chain) / n_chains + max(tool_offsets, default=0.0), 0.3)
    planar = bool(np.ptp(points[:, 2]) < 1e-6 and all(
        robot.model.joints[j].shortname() in ("JointModelRZ", "JointModelPX", "JointModelPY")
        for j in range(1, robot.model.njoints)))
    return points.mean(axis=0) if planar else points[0], reach, planar


# three.js is y-up, meshcat's scene root turns it z-up: world (x, y, z) -> three.js (x, z, -y)
_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def set_camera(vis: meshcat.Visualizer, eye: Sequence[float], target: Sequence[float], fov: float = 40.0) -> None:
    """Put meshcat's default camera at ``eye`` looking at ``target`` (world frame, m); ``fov`` in degrees.

    meshcat 0.3.2's orbit controls always look at (and orbit around) the three.js origin, so the scene root
    is shifted to put ``target`` there; poses relative to the scene root (the taskqp world) are unchanged.
    """
    eye_v, target_v = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    offset = eye_v - target_v
    vis["/"].set_transform(_Z_UP @ _homogeneous(np.eye(3), -target_v))
    vis["/Cameras/default"].set_transform(_homogeneous(np.eye(3), target_v))
    vis["/Cameras/default/rotated"].set_object(mg.PerspectiveCamera(fov=fov, near=0.05, far=100.0))
    # the camera's parent is rotated back to y-up: offset (x, y, z) is (x, z, -y) there
    vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])


def _default_camera(vis: meshcat.Visualizer, base: np.ndarray, reach: float, planar: bool) -> np.ndarray:
    if planar:  # look down on the plane of motion, slightly from the front
        center = base
        eye = center + reach * np.array([0.2, -0.75, 1.9])
    else:        # from the front-side, slightly above
        center = base + np.array([0.15 * reach, 0.0, 0.35 * reach])
        eye = center + reach * np.array([1.25, 0.8, 0.65])
    set_camera(vis, eye, center)
    return center


def grid_segments(half_size: float, cell: float) -> np.ndarray:
    """End points (2 S, 3) of a square ground grid in z = 0 (m), every line cut into one-cell segments
    (long lines crossing the camera plane vanish in software-rendered WebGL)."""
    n = round(half_size / cell)
    ticks = np.arange(-n, n + 1) * cell
    starts, ends = ticks[:-1], ticks[1:]
    a = np.array([[x, y0, 0.0] for x in ticks for y0 in starts])
    b = np.array([[x, y1, 0.0] for x in ticks for y1 in ends])
    along_y = np.stack([a, b], axis=1)
    along_x = along_y[:, :, [1, 0, 2]]
    return np.concatenate([along_y, along_x]).reshape(-1, 3)


def _style(vis: meshcat.Visualizer, center: np.ndarray, reach: float) -> None:
    vis["/Background"].set_property("top_color", [0.97, 0.97, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.83, 0.87])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    cell = 0.25 if reach > 1.0 else 0.1
    half = cell * np.ceil(1.6 * reach / cell)
    grid = vis[GRID_PATH]
    grid.set_object(_line(grid_segments(half, cell), GRID_COLOR, segments=True))
    grid.set_transform(_homogeneous(np.eye(3), [center[0] - center[0] % cell, center[1] - center[1] % cell, 0.0]))


def build_scene_tree(vis: meshcat.Visualizer, robot: Robot, scene: Scene | None = None,
                     tools: Sequence[str] | None = None, camera: bool = True) -> SceneLayout:
    """Draw ``robot``'s collision shapes, its tool frames and ``scene``'s obstacles under ``/taskqp``.

    Returns the layout: the joint and tool nodes whose transforms ``MeshcatView.update`` sets each step.
    """
    base, reach, planar = _robot_extent(robot)
    _style(vis, base, reach)
    center = _default_camera(vis, base, reach, planar) if camera else base
    geometry = robot.collision_model
    colors: dict[str, int] = {}
    joints: dict[int, str] = {}
    for k, shape in enumerate(robot.links):
        color = colors.setdefault(shape.name, LINK_COLORS[len(colors) % len(LINK_COLORS)])
        radius = shape.radius + _INFLATE * (k % 3)
        node = joint_path(robot, shape.joint)
        joints[shape.joint] = node
        geom_obj = geometry.geometryObjects[shape.geometry_index]
        child = vis[f"{node}/{_clean(geom_obj.name)}"]
        if shape.primitive:
            axis = shape.b_local - shape.a_local
            length = float(np.linalg.norm(axis))
            if length < 1e-9:
                child.set_object(mg.Mesh(mg.Sphere(radius), _material(color)))
            else:
                child.set_object(_capsule_object(radius, length, color))
            child.set_transform(_homogeneous(rotation_z_to(axis), 0.5 * (shape.a_local + shape.b_local)))
            continue
        primitive = geom_obj.geometry
        if isinstance(primitive, coal.Box):
            child.set_object(mg.Mesh(mg.Box(list(2.0 * np.asarray(primitive.halfSide))), _material(color)))
        elif isinstance(primitive, coal.Cylinder):
            child.set_object(_capsule_object(primitive.radius, 2.0 * primitive.halfLength, color))
        elif isinstance(primitive, coal.BVHModelBase):  # a mesh link: its triangles, in the geometry's frame
            vertices = np.array(primitive.vertices(), dtype=float).reshape(-1, 3)
            faces = np.array([[t[0], t[1], t[2]] for t in (primitive.tri_indices(i)
                                                           for i in range(primitive.num_tris))], dtype=np.int64)
            child.set_object(mg.Mesh(mg.TriangularMeshGeometry(vertices, faces), _material(color)))
        else:
            warnings.warn(f"MeshcatView: collision shape {geom_obj.name!r} ({type(primitive).__name__}) "
                          "is not drawn", stacklevel=3)
            continue
        child.set_transform(geom_obj.placement.homogeneous)
    for joint, node in joints.items():
        if joint == 0:
            vis[node].set_transform(np.eye(4))
    tool_frames = list(robot.end_effectors if tools is None else tools)
    tool_nodes = {}
    for frame in tool_frames:
        node = tool_path(frame)
        vis[node].set_object(_tool_object())
        vis[f"{node}/tip"].set_object(mg.Mesh(mg.Sphere(0.012), _material(TOOL_COLOR)))
        tool_nodes[frame] = (robot.frame_id(frame), node)
    if scene is not None:
        for obstacle in scene:
            vis[obstacle_path(obstacle.name)].set_object(_obstacle_object(obstacle)[0])
            vis[obstacle_path(obstacle.name)].set_transform(obstacle_matrix(obstacle))
    return SceneLayout(sorted((j, p) for j, p in joints.items() if j > 0), tool_nodes, center, reach)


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
        window: _Window
        if zmq_url is not None:
            window = _LiveWindow(zmq_url)
        elif open_server:
            self.server = start_server()
            try:
                window = _LiveWindow(self.server.zmq_url, self.server.web_url, self.server.process)
            except BaseException:
                self.server.stop()
                raise
        else:
            window = _RecordingWindow()
        self._window = window
        self._finalizer = weakref.finalize(self, _shutdown, window, self.server)
        if not isinstance(window, _RecordingWindow):
            _SHUTDOWNS.add(self._finalizer)
            _install_signal_handlers()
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
            self._drawn = {o.name: _DrawnObstacle(o, _obstacle_signature(o), obstacle_matrix(o),
                                                  _obstacle_object(o)[1]) for o in scene}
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
            signature = _obstacle_signature(obstacle)
            local = None
            if isinstance(obstacle, PointCloud):
                local = np.asarray(obstacle.points) - obstacle.position
            redraw = (drawn is None or drawn.obstacle is not obstacle or drawn.signature != signature
                      or (local is not None and (drawn.local_points is None or drawn.local_points.shape != local.shape
                                                 or not np.allclose(drawn.local_points, local, atol=1e-9))))
            if redraw:
                obj, local = _obstacle_object(obstacle)
                window.push("set_object", node, umsgpack.packb(_lower_object(obj, node)))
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
                self.vis[node].set_object(mg.Mesh(mg.Sphere(0.025), _material(TARGET_COLOR, 0.7)))
                if oriented:
                    self.vis[f"{node}/axes"].set_object(_tool_object(0.06))
                self._targets[frame] = oriented or self._targets.get(frame, False)
            self._window.push("set_transform", node, pack_transform(node, matrix))

    def _draw_critical(self, state: State) -> None:
        critical = state.critical_set(self.influence)
        node = CRITICAL_PATH
        if len(critical) == 0:
            if self._critical_visible:
                self._window.push("set_property", node, umsgpack.packb(_lower_property(node, "visible", False)),
                                  "visible")
                self._critical_visible = False
            return
        points = np.empty((2 * len(critical), 3))
        points[0::2] = critical.point_robot
        points[1::2] = critical.point_obstacle
        colors = np.repeat(distance_color(critical.distance, self.d_m, self.d_i), 2, axis=0)
        self._window.push("set_object", node, pack_line(node, points, colors, segments=True))
        if not self._critical_visible:
            self._window.push("set_property", node, umsgpack.packb(_lower_property(node, "visible", True)),
                              "visible")
            self._critical_visible = True

    # -- camera, export, shutdown ------------------------------------------------------------------------------
    def set_camera(self, eye: Sequence[float], target: Sequence[float], fov: float = 40.0) -> None:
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
        self._finalizer()
        _SHUTDOWNS.discard(self._finalizer)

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
        return _homogeneous(np.eye(3), arr), False
    if arr.shape == (4, 4):
        return arr, True
    raise InvalidInputError(f"MeshcatView: a target is a position (3,), a pinocchio.SE3 or a 4 x 4 pose, "
                            f"received shape {arr.shape}")

