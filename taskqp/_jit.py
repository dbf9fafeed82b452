"""The decorator of taskqp's compiled kernels, and one line on stderr when they first compile.

``@kernel`` is ``numba.njit(cache=True)``: each kernel compiles on its first call and is written to numba's
on-disk cache, so it compiles once per install. Where the cache goes is numba's own order of locators, kept
on purpose: ``NUMBA_CACHE_DIR`` when set; else the ``__pycache__`` folder beside the source when it is
writable; else the user-wide cache folder (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba`` on Linux), which is
where a read-only install (a system site-packages, a container image) compiles to (tests/test_first_run.py).

The first compile of a taskqp kernel in a process prints one line; at exit a second line says how long the
compiles took. ``compile_seconds()`` is that total so far, so a caller timing its first call can tell
compilation from solving. ``taskqp compile`` (taskqp/compile.py) compiles everything ahead of time.
"""

from __future__ import annotations

import atexit
import sys
import time
from collections.abc import Callable
from typing import Any

import numba
from numba.core import event

ANNOUNCEMENT = ("taskqp: compiling taskqp's kernels, once per install: about 30 s on 2 cores, then cached"
                " (run `taskqp compile` to do it ahead)")


def kernel(function: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit`` with the on-disk cache on: ``@kernel`` or ``@kernel(inline="always")``."""
    options.setdefault("cache", True)
    decorate = numba.njit(**options)
    return decorate if function is None else decorate(function)


class _CompileReporter(event.Listener):
    """Times the outermost compiles of taskqp's kernels (callees compile inside their caller's compile)."""

    def __init__(self) -> None:
        self.depth = 0
        self.started = 0.0
        self.seconds = 0.0
        self.kernels = 0
        self.cache_path: str | None = None
        self.announce = True

    @staticmethod
    def _ours(ev: event.Event) -> bool:
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        return module == "taskqp" or module.startswith("taskqp.")

    def on_start(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        if self.depth == 0:
            self.started = time.perf_counter()
            if self.announce and self.kernels == 0:
                print(ANNOUNCEMENT, file=sys.stderr, flush=True)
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

    def summary(self) -> str:
        return (f"taskqp: compiled {self.kernels} kernel specialisations in {self.seconds:.1f} s, cached in "
                f"{self.cache_path}; later runs load them in about a second")


_REPORTER = _CompileReporter()
event.register("numba:compile", _REPORTER)


def compile_seconds() -> float:
    """Wall time (s) this process has spent compiling taskqp's kernels so far (0.0 once they are cached)."""
    return _REPORTER.seconds


def compiled_kernels() -> int:
    """How many kernel specialisations this process compiled (0 when every kernel came from the cache)."""
    return _REPORTER.kernels


def set_announce(on: bool) -> None:
    """Turn the stderr lines of this process on or off (``taskqp compile`` prints its own summary)."""
    _REPORTER.announce = on


@atexit.register
def _report_at_exit() -> None:
    if _REPORTER.announce and _REPORTER.kernels:
        print(_REPORTER.summary(), file=sys.stderr, flush=True)
