"""The decorator of taskqp's compiled kernels, one line on stderr when they first compile, and the second process
that compiles the largest kernel meanwhile.

``@kernel`` is ``numba.njit(cache=True)``: each kernel compiles on its first call and is written to numba's
on-disk cache, so it compiles once per install. Where the cache goes is numba's own order of locators, kept
on purpose: ``NUMBA_CACHE_DIR`` when set; else the ``__pycache__`` folder beside the source when it is
writable; else the user-wide cache folder (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba`` on Linux), which is
where a read-only install (a system site-packages, a container image) compiles to (tests/test_first_run.py).

A numba compile is single-threaded, and ``hqp_run`` (taskqp/solvers/_kernels.py) alone is about half of what
the README's quick start compiles. So the first compile of a process whose cache lacks ``hqp_run`` starts a
second process (``python -m taskqp.compile --helper``) that compiles it, with the argument types the library
passes (``hqp_run_argument_types``), while this process compiles the State's, the tasks' and the limits'
kernels; when this process reaches ``hqp_run`` it waits for that compile and loads the result from the cache.
The helper holds a lock file beside ``hqp_run``'s cache entry while it compiles, so any other process that needs
``hqp_run`` then (``taskqp compile``'s groups, test or Dask workers) waits too instead of compiling it twice.
It is skipped on one core, without ``fcntl`` (Windows) and with ``TASKQP_COMPILE_HELPER=0``.

The first compile of a taskqp kernel in a process prints one line; at exit a second line says how long the
compiles took. ``compile_seconds()`` is that total so far, the waits for the helper included, so a caller
timing its first call can tell compilation from solving. ``taskqp compile`` (taskqp/compile.py) compiles
everything ahead of time.
"""

from __future__ import annotations

import atexit
import contextlib
import glob
import importlib
import inspect
import os
import select
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numba
from numba.core import event, sigutils
from numba.core.registry import CPUDispatcher

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no helper process, every kernel compiles where it is used
    fcntl = None  # type: ignore[assignment]

ANNOUNCEMENT = ("taskqp: compiling taskqp's kernels, once per install: about 15 s on 2 idle cores, then cached"
                " (run `taskqp compile` to do it ahead)")

#: The kernel the helper process compiles: (module, kernel, function returning its argument types).
HELPER_KERNEL = ("taskqp.solvers._kernels", "hqp_run", "hqp_run_argument_types")
#: The longest wait (s) for another process's compile of a kernel; after it, this process compiles it itself.
WAIT_LIMIT = 600.0
#: Environment variable that turns the helper process off when "0".
HELPER_SWITCH = "TASKQP_COMPILE_HELPER"
#: The helper's program: the kernel's modules only (numba, numpy), without the package's imports (pinocchio,
#: coal, the QP solvers: about 0.7 s of CPU), from the same taskqp folder (argv[1]) as this process.
_HELPER_PROGRAM = """
import sys, types
package = types.ModuleType("taskqp")
package.__path__ = [sys.argv[1]]
sys.modules["taskqp"] = package
from taskqp._jit import compile_helper_kernel
compile_helper_kernel(lambda line: print(line, flush=True))
"""


class _Kernel(CPUDispatcher):
    """A numba dispatcher that, before compiling a signature, waits for another process compiling this kernel
    (the helper or a ``taskqp compile`` group holding its lock), so that the compile becomes a cache load."""

    def compile(self, sig: Any) -> Any:
        args, _ = sigutils.normalize_signature(sig)
        if tuple(args) not in self.overloads:
            _HELPER.wait_for(self)
        return super().compile(sig)


def _qualified(function: Callable[..., Any]) -> tuple[str, str]:
    return function.__module__, function.__qualname__


def kernel(function: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit`` with the on-disk cache on: ``@kernel`` or ``@kernel(inline="always")``."""
    options.setdefault("cache", True)
    decorate = numba.njit(**options)

    def make(py_func: Callable[..., Any]) -> Any:
        dispatcher = decorate(py_func)
        if _qualified(py_func) == HELPER_KERNEL[:2] and type(dispatcher) is CPUDispatcher:
            dispatcher.__class__ = _Kernel  # same layout: only ``compile`` differs
        return dispatcher

    return make if function is None else make(function)


class _CompileReporter(event.Listener):
    """Times the outermost compiles of taskqp's kernels (callees compile inside their caller's compile)."""

    def __init__(self) -> None:
        self.depth = 0
        self.started = 0.0
        self.seconds = 0.0
        self.kernels = 0
        self.elsewhere = 0  # of ``kernels``: compiled by the helper process while this one waited
        self.cache_path: str | None = None
        self.announce = True
        self.announced = False

    @staticmethod
    def _ours(ev: event.Event) -> bool:
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        return module == "taskqp" or module.startswith("taskqp.")

    def say_compiling(self) -> None:
        if self.announce and not self.announced:
            self.announced = True
            print(ANNOUNCEMENT, file=sys.stderr, flush=True)

    def on_start(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        if self.depth == 0:
            self.started = time.perf_counter()
            self.say_compiling()
            _HELPER.start(ev.data["dispatcher"])
        self.depth += 1

    def on_end(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        self.depth -= 1
        self.kernels += 1
        if self.cache_path is None:
            self.cache_path = ev.data["dispatcher"].stats.cache_path
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.started

    def waited(self, seconds: float, kernels: int, cache_path: str) -> None:
        """This process waited ``seconds`` for ``kernels`` specialisations compiled by another process."""
        if self.depth == 0:  # inside a compile, the outer compile's time already counts the wait
            self.seconds += seconds
        self.kernels += kernels
        self.elsewhere += kernels
        if self.cache_path is None:
            self.cache_path = cache_path

    def summary(self) -> str:
        helper = f" ({self.elsewhere} of them by a second process at the same time)" if self.elsewhere else ""
        return (f"taskqp: compiled {self.kernels} kernel specialisations in {self.seconds:.1f} s, cached in "
                f"{self.cache_path}{helper}; later runs load them in about a second")


def _cores() -> int:
    """The cores this process may run on (its affinity, where the system tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _lock_path(dispatcher: Any) -> str:
    """The lock file beside a kernel's cache entry (numba's cache folder for it is writable)."""
    return os.path.join(dispatcher.stats.cache_path, f"{dispatcher.py_func.__qualname__}.taskqp-compile.lock")


class _Helper:
    """The second process that compiles ``HELPER_KERNEL`` on a cold cache, and the waits for it."""

    def __init__(self) -> None:
        self.enabled = os.environ.get(HELPER_SWITCH, "1") != "0"
        self.process: subprocess.Popen[str] | None = None
        self.spawner = 0  # the pid that started ``process``
        self.tried = False
        self.holding = False  # this process holds the lock (it is the helper or a ``taskqp compile`` group)
        self.waited_for = False

    def _target(self) -> Any:
        module, name, _ = HELPER_KERNEL
        return getattr(importlib.import_module(module), name)

    def start(self, compiling: Any) -> None:
        """At this process's first compile: start the helper when the target kernel is not cached yet."""
        if self.tried:
            return
        self.tried = True
        if not (self.enabled and fcntl is not None and _cores() >= 2 and sys.executable):
            return
        if _qualified(compiling.py_func) == HELPER_KERNEL[:2]:
            return  # the first compile is the target itself: nothing left to overlap with
        target = self._target()
        source = Path(inspect.getfile(target.py_func)).stem
        if glob.glob(os.path.join(target.stats.cache_path, f"{source}.{target.py_func.__qualname__}-*.nbi")):
            return  # cached (or stale: then it compiles where it is used, as any other kernel)
        env = dict(os.environ, **{HELPER_SWITCH: "0"})
        package = str(Path(__file__).resolve().parent)  # this taskqp, whatever sys.path found it through
        try:
            self.process = subprocess.Popen([sys.executable, "-c", _HELPER_PROGRAM, package], env=env,
                                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                            stderr=subprocess.DEVNULL, text=True)
        except OSError:
            self.process = None
            return
        self.spawner = os.getpid()
        atexit.register(self.stop)

    def stop(self) -> None:
        """At exit: end a helper still compiling (numba writes its cache files atomically) and close its pipe."""
        process = self._own_process()
        if process is None:
            return
        if process.poll() is None:
            process.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=5)
        if process.stdout is not None:
            process.stdout.close()

    def _own_process(self) -> subprocess.Popen[str] | None:
        """The helper this process started (not one inherited through ``fork``)."""
        return self.process if self.process is not None and self.spawner == os.getpid() else None

    def wait_for(self, dispatcher: Any) -> None:
        """Block until no other process holds ``dispatcher``'s compile lock (at most ``WAIT_LIMIT`` s, then this
        process compiles it itself); the wait counts as compile time."""
        if self.holding or self.waited_for or fcntl is None:
            return
        self.waited_for = True
        started = time.perf_counter()
        deadline = started + WAIT_LIMIT
        process = self._own_process()
        if process is not None and process.stdout is not None:
            # its first line, "locked" or "busy", says that the lock is taken (by the helper or by another process)
            if select.select([process.stdout], [], [], WAIT_LIMIT)[0]:
                process.stdout.readline()
            else:
                process = None
        try:
            fd = os.open(_lock_path(dispatcher), os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            return
        free = False
        try:
            while not free and time.perf_counter() < deadline:
                try:
                    fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                    fcntl.flock(fd, fcntl.LOCK_UN)
                    free = True
                except BlockingIOError:
                    _REPORTER.say_compiling()
                    time.sleep(0.02)
        finally:
            os.close(fd)
        kernels = 0
        if free and process is not None and process.stdout is not None:
            with contextlib.suppress(subprocess.TimeoutExpired, ValueError, OSError):
                for line in process.stdout:  # the lock is free: the helper says "done" and exits
                    if line.startswith("done "):
                        kernels = int(line.split()[1])
                process.wait(timeout=30)
        waited = time.perf_counter() - started
        if kernels or waited > 0.05:
            _REPORTER.waited(waited, kernels, dispatcher.stats.cache_path)

    @contextlib.contextmanager
    def exclusive(self, dispatcher: Any) -> Iterator[bool]:
        """Hold ``dispatcher``'s compile lock (True) unless another process holds it (False)."""
        if fcntl is None:
            yield True
            return
        fd = os.open(_lock_path(dispatcher), os.O_RDWR | os.O_CREAT, 0o666)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                yield False
                return
            self.holding = True
            try:
                yield True
            finally:
                self.holding = False
                fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


_REPORTER = _CompileReporter()
_HELPER = _Helper()
event.register("numba:compile", _REPORTER)


def compile_seconds() -> float:
    """Wall time (s) this process has spent compiling taskqp's kernels so far, or waiting for the helper process
    to compile one it needs (0.0 once they are cached)."""
    return _REPORTER.seconds


def compiled_kernels() -> int:
    """How many kernel specialisations this process compiled or waited for (0 when all came from the cache)."""
    return _REPORTER.kernels


def set_announce(on: bool) -> None:
    """Turn the stderr lines of this process on or off (``taskqp compile`` prints its own summary)."""
    _REPORTER.announce = on


def set_helper(on: bool) -> None:
    """Allow or forbid this process to start the helper process (``taskqp compile`` runs its own groups)."""
    _HELPER.enabled = on


def compile_helper_kernel(report: Callable[[str], None]) -> None:
    """The helper's work: compile ``HELPER_KERNEL`` for its argument types (a cache load when it is cached),
    holding its lock; ``report`` gets "locked" or "busy" first, then "done <kernels> <seconds>"."""
    set_helper(False)
    set_announce(False)
    module, _, types = HELPER_KERNEL
    target = _HELPER._target()
    with _HELPER.exclusive(target) as mine:
        report("locked" if mine else "busy")
        if mine:
            target.compile(getattr(importlib.import_module(module), types)())
    report(f"done {compiled_kernels()} {compile_seconds():.3f}")


@atexit.register
def _report_at_exit() -> None:
    if _REPORTER.announce and _REPORTER.kernels:
        print(_REPORTER.summary(), file=sys.stderr, flush=True)
