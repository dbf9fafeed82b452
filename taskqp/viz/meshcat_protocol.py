"""The meshcat wire protocol: msgpack commands packed fast for the per-step messages, and the two windows a
view writes to (a zmq connection to a server, or a recording that becomes a standalone HTML page)."""

from __future__ import annotations

import base64
import contextlib
import json
import subprocess
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import meshcat
import numpy as np
import umsgpack
import zmq

from ..exceptions import TaskqpError
from .meshcat_scene import TRACE_COLOR, line_object

# -- message encoding ---------------------------------------------------------------------------------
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
        data = lower_object(line_object(dummy, color, None if colors is None else dummy, segments), path)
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


def lower_object(obj: Any, path: str) -> dict:
    return {"type": "set_object", "object": obj.lower(), "path": path}


def lower_property(path: str, key: str, value: Any) -> dict:
    return {"type": "set_property", "path": path, "property": key, "value": value}


# -- windows -------------------------------------------------------------------------------------------------
class Window(Protocol):
    @property
    def server_proc(self) -> subprocess.Popen | None: ...
    @property
    def web_url(self) -> str | None: ...
    @property
    def zmq_url(self) -> str | None: ...

    def send(self, command: Any) -> None: ...
    def push(self, kind: str, path: str, payload: bytes, key: str = "") -> None: ...
    def batch(self) -> contextlib.AbstractContextManager[None]: ...
    def get_scene(self) -> str: ...
    def flush(self) -> None: ...
    def close(self, flush: bool = True) -> None: ...


class LiveWindow:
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
        self._socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.DEALER)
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


class RecordingWindow:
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
