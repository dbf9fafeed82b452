"""Drive Debian's chromium headless with Playwright: screenshots of meshcat pages and object poses read from them.

Never downloads a browser: the system chromium is used (``TASKQP_CHROMIUM``, ``/usr/bin/chromium`` or the
``chromium`` on PATH). Poses are read from the page's ``viewer.scene_tree`` in the taskqp world frame (m),
i.e. relative to meshcat's z-up scene root.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import TaskqpError

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader")  # not --use-gl=swiftshader: it breaks WebGL

_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser")


def find_chromium() -> str:
    """Path of the system chromium; TaskqpError (saying how to install it) when there is none."""
    env = os.environ.get("TASKQP_CHROMIUM")
    for candidate in ((env,) if env else ()) + _CANDIDATES:
        found = candidate if os.path.isabs(candidate) and os.access(candidate, os.X_OK) else shutil.which(candidate)
        if found:
            return found
    raise TaskqpError("chromium not found (looked at $TASKQP_CHROMIUM, /usr/bin/chromium and PATH): "
                      "install it with `apt-get install chromium`; taskqp never downloads a browser")


@contextlib.contextmanager
def launch_chromium(executable: str | None = None, timeout: float = 30.0) -> Iterator[Any]:
    """Headless chromium with a fresh profile (temporary ``--user-data-dir``): yields a Playwright
    ``BrowserContext``; open pages with ``context.new_page()`` or ``open_page``."""
    path = executable or find_chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise TaskqpError("the browser helpers need Playwright for Python: pip install playwright "
                          "(no `playwright install`: the system chromium is used)") from None
    with tempfile.TemporaryDirectory(prefix="taskqp-chromium-") as profile, sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=path, headless=True, args=list(CHROMIUM_FLAGS), timeout=timeout * 1000,
            viewport={"width": 960, "height": 720}, device_scale_factor=1)
        try:
            yield context
        finally:
            context.close()


def as_url(url_or_path: str | Path) -> str:
    """``url_or_path`` as a URL: http(s)/file/data URLs unchanged, file paths as file:// URLs."""
    text = str(url_or_path)
    if text.split(":", 1)[0] in ("http", "https", "file", "data", "about"):
        return text
    return Path(text).resolve().as_uri()


_READY_JS = """() => {
  if (typeof viewer === 'undefined' || !viewer.renderer || !viewer.scene_tree) return false;
  if (location.protocol.startsWith('http')) {
    return !!viewer.connection && viewer.connection.readyState === 1 && viewer.num_messages_received > 0;
  }
  return window.taskqp_ready === true || document.readyState === 'complete';
}"""

_NODE_JS = """(parts) => {
  let node = viewer.scene_tree;
  for (const name of parts) {
    node = node.children[name];
    if (node === undefined) return null;
  }
  return node;
}"""

_MATRIX_JS = """(parts) => {
  const find = FIND;
  const node = find(parts);
  if (node === null) return null;
  viewer.scene.updateMatrixWorld(true);
  return {scene: Array.from(viewer.scene.matrixWorld.elements), object: Array.from(node.object.matrixWorld.elements)};
}""".replace("FIND", _NODE_JS)

_HAS_OBJECT_JS = """(parts) => {
  const find = FIND;
  const node = find(parts);
  return node !== null && node.children['<object>'] !== undefined;
}""".replace("FIND", _NODE_JS)

_FRAMES_JS = """(n) => new Promise((resolve) => {
  let left = n;
  const step = () => {
    if (--left <= 0 && (!viewer.needs_render || viewer.animator.playing)) resolve(true);
    else requestAnimationFrame(step);
  };
  requestAnimationFrame(step);
})"""


def _parts(path: str) -> list[str]:
    return [p for p in path.split("/") if p]


def wait_ready(page: Any, timeout: float = 15.0) -> None:
    """Wait until the meshcat viewer exists and holds its scene (live page: websocket open, and no new message
    for 0.2 s)."""
    page.wait_for_function(_READY_JS, timeout=timeout * 1000)
    if not page.url.startswith("http"):
        return
    deadline = time.monotonic() + timeout
    count, stable_since = -1, time.monotonic()
    while time.monotonic() < deadline:
        now = page.evaluate("() => viewer.num_messages_received")
        if now != count:
            count, stable_since = now, time.monotonic()
        elif time.monotonic() - stable_since >= 0.2:
            return
        page.wait_for_timeout(50)


def wait_rendered(page: Any, frames: int = 3, timeout: float = 10.0) -> None:
    """Wait ``frames`` animation frames and until the viewer has nothing left to render."""
    page.wait_for_function("() => typeof viewer !== 'undefined'", timeout=timeout * 1000)
    page.evaluate(_FRAMES_JS, frames)


def wait_for_object(page: Any, path: str, timeout: float = 10.0) -> None:
    """Wait until the scene-tree node ``path`` (e.g. ``/taskqp/robot/ee``) holds an object."""
    page.wait_for_function(_HAS_OBJECT_JS, arg=_parts(path), timeout=timeout * 1000)


def open_page(context: Any, url_or_path: str | Path, size: Sequence[int] = (960, 720), wait_for: str | None = None,
              timeout: float = 15.0) -> Any:
    """A new page showing ``url_or_path`` (live URL or HTML file), with the viewer ready (and ``wait_for``)."""
    page = context.new_page()
    page.set_viewport_size({"width": int(size[0]), "height": int(size[1])})
    page.goto(as_url(url_or_path), wait_until="load", timeout=timeout * 1000)
    wait_ready(page, timeout)
    if wait_for is not None:
        wait_for_object(page, wait_for, timeout)
    return page


def object_matrix(page: Any, path: str) -> np.ndarray | None:
    """World pose (4 x 4, taskqp world frame, m) of the scene-tree node ``path``; None if it does not exist."""
    result = page.evaluate(_MATRIX_JS, _parts(path))
    if result is None:
        return None
    scene = np.array(result["scene"], dtype=float).reshape(4, 4).T   # three.js stores column-major
    obj = np.array(result["object"], dtype=float).reshape(4, 4).T
    return np.linalg.solve(scene, obj)


def object_position(page: Any, path: str) -> np.ndarray | None:
    """World position (m) of the scene-tree node ``path``; None if it does not exist."""
    matrix = object_matrix(page, path)
    return None if matrix is None else matrix[:3, 3]


def wait_for_position(page: Any, path: str, expected: ArrayLike, tol: float = 1e-3,
                      timeout: float = 5.0) -> np.ndarray:
    """Poll until node ``path`` is within ``tol`` (m) of ``expected``; returns the last position read."""
    target = np.asarray(expected, dtype=float)
    deadline = time.monotonic() + timeout
    while True:
        position = object_position(page, path)
        if position is not None and np.linalg.norm(position - target) <= tol:
            return position
        if time.monotonic() > deadline:
            raise TaskqpError(f"{path} did not reach {target} within {timeout} s (last: {position})")
        page.wait_for_timeout(20)


def seek(page: Any, t: float) -> None:
    """Pause the page's meshcat animation and show it at time ``t`` (s from its start)."""
    page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); }", float(t))
    wait_rendered(page)


def screenshot(url_or_path: str | Path, png_path: str | Path, seek_time: float | None = None,
               size: Sequence[int] = (960, 720), context: Any = None, hide_controls: bool = True,
               wait_for: str | None = None) -> Path:
    """Render ``url_or_path`` (live URL or HTML file) headless and save a PNG of ``size`` pixels.

    ``seek_time`` (s) pauses the animation there first; ``context`` reuses a browser from ``launch_chromium``;
    ``wait_for`` waits for a scene-tree path (e.g. ``/taskqp/robot/ee``). Returns the PNG path.
    """
    png = Path(png_path)
    png.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        ctx = context if context is not None else stack.enter_context(launch_chromium())
        page = open_page(ctx, url_or_path, size, wait_for)
        try:
            screenshot_page(page, png, seek_time, hide_controls)
        finally:
            page.close()
    return png


def screenshot_page(page: Any, png_path: str | Path, seek_time: float | None = None,
                    hide_controls: bool = True) -> Path:
    """Save a PNG of an open meshcat page (optionally seeking its animation to ``seek_time`` s first)."""
    if hide_controls:
        page.add_style_tag(content=".dg.main, .dg.ac { display: none !important; }")
    if seek_time is not None:
        seek(page, seek_time)
    wait_rendered(page)
    png = Path(png_path)
    page.screenshot(path=str(png))
    return png
