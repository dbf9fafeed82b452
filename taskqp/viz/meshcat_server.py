"""The meshcat server process: started bound to 127.0.0.1 (meshcat 0.3.2's own ``Visualizer()`` serves its web
page on every interface) on the first free ports, and stopped by the view's ``close()``, at interpreter exit, on
SIGTERM/SIGINT, and by the server itself when its parent process disappears (even after SIGKILL)."""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import meshcat

from ..exceptions import TaskqpError

# -- the process -------------------------------------------------------------------------------------------------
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


class _Closable(Protocol):
    def close(self, flush: bool = True) -> None: ...


def register_shutdown(owner: object, window: _Closable, server: MeshcatServer | None,
                      live: bool = True) -> weakref.finalize:
    """The shutdown of a view: closes ``window`` and stops ``server`` when called, when ``owner`` is collected,
    and (``live``) at interpreter exit and on SIGTERM/SIGINT. ``release`` runs it once."""
    finalizer = weakref.finalize(owner, _shutdown, window, server)
    if live:
        _SHUTDOWNS.add(finalizer)
        _install_signal_handlers()
    return finalizer


def release(finalizer: weakref.finalize) -> None:
    """Run a shutdown from ``register_shutdown`` now (a no-op the second time)."""
    finalizer()
    _SHUTDOWNS.discard(finalizer)


def _shutdown(window: _Closable, server: MeshcatServer | None) -> None:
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
