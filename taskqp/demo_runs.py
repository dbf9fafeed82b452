"""The demo's runs in parallel: each method's simulation and its two figures in this process or a worker.

``taskqp demo`` simulates every method of a scenario (planar5-line: 8 runs of 3301 steps, 1–2 s of CPU each) and
draws two figures per method (three-panel and arm motion, about 0.5 s each). The runs are independent and
deterministic, so :class:`DemoRuns` shares them, each with its figures, between the calling process and spawned
workers (one process per core, the QP methods first: they take longest); the calling process starts at once,
the workers as soon as they have imported taskqp, and each takes the next run when its last one ends. The
calling process then prints the table of the logs in the methods' order, and a worker draws the figures that
need every run (the comparison, the scenario's extras) while the calling process writes the animation. The
logs, the files and their order are those of the sequential :func:`taskqp.cli.run_methods` and
:func:`taskqp.cli.write_outputs`; on one core everything runs in the calling process, one method after the other.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from .sim import SimLog
from .solve import QP

_SETUPS: dict[str, Any] = {}  # per process: scenario name -> (robot, scene), built once


class ProgressLines:
    """``on_step`` callback printing "label: 40% (1200/3001 steps), 2.1 s, ETA 3.2 s" lines to ``stream`` at
    every ``every`` percent and at least every ``interval`` s (for logs and CI, where a bar does not show)."""

    def __init__(self, label: str, total: int, stream: Any = None, every: int = 25, interval: float = 15.0) -> None:
        self.label, self.total, self.every, self.interval = label, max(1, total), every, interval
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.started = self.last = time.perf_counter()
        self.next_percent = every

    def __call__(self, *_: Any) -> None:
        self.done += 1
        percent = 100 * self.done // self.total
        now = time.perf_counter()
        if percent >= self.next_percent or now - self.last >= self.interval:
            elapsed = now - self.started
            eta = elapsed * (self.total - self.done) / self.done
            print(f"{self.label}: {percent}% ({self.done}/{self.total} steps), {elapsed:.1f} s, ETA {eta:.1f} s",
                  file=self.stream, flush=True)
            self.last = now
            while self.next_percent <= percent:
                self.next_percent += self.every


def run_one(scenario: Any, method: str, duration: float | None, progress: bool | None = None,
            bar: bool = True) -> SimLog:
    """One run of ``method``: a progress bar on a terminal (stderr) when ``bar``, progress lines otherwise;
    ``progress=False`` shows neither."""
    if progress is False:
        return scenario.run(method, progress=False, duration=duration)
    if bar and sys.stderr.isatty():
        return scenario.run(method, progress=True, duration=duration)
    total = round((duration if duration is not None else scenario.duration) / scenario.dt) + 1
    return scenario.run(method, progress=False, on_step=ProgressLines(f"{scenario.name} {method}", total),
                        duration=duration)


def method_figures(scenario: Any, method: str, log: SimLog, out: Path) -> list[Path]:
    """The three-panel figure and the arm-motion figure of one method's run; returns their paths."""
    from .viz import plots

    if scenario.name not in _SETUPS:
        _SETUPS[scenario.name] = scenario.setup()
    robot, scene = _SETUPS[scenario.name]
    line = (scenario.p1, scenario.p2) if hasattr(scenario, "p1") else None
    return [plots.plot_three_panel(log, out / f"{scenario.name}_{method}_three_panel.png", d_m=scenario.d_m,
                                   d_s=getattr(scenario, "d_s", None)),
            plots.plot_arm_motion(robot, log, list(scene), out / f"{scenario.name}_{method}_arm.png", line=line,
                                  plane=scenario.plane)]


def scenario_figures(scenario: Any, logs: dict[str, SimLog], out: Path) -> list[Path]:
    """The figures that need every run: the method comparison, the scenario's extra figures, the priority
    ellipses (planar4-priorities)."""
    from .viz import plots

    written = [plots.plot_method_comparison(logs, out / f"{scenario.name}_comparison.png", d_m=scenario.d_m)]
    if hasattr(scenario, "extra_figures"):
        written.extend(scenario.extra_figures(logs, out))
    if hasattr(scenario, "priorities"):
        robot, _ = scenario.setup()
        sets = [scenario.priorities(m) for m in scenario.methods]
        q0 = scenario.start_configuration(robot)
        written.append(plots.plot_priority_ellipses(robot, q0, list(scenario.frames), sets,
                                                    out / f"{scenario.name}_ellipses.png", a=scenario.a,
                                                    damping=scenario.damping))
    return written


def _run_and_draw(scenario: Any, method: str, duration: float | None, out: Path, plots: bool
                  ) -> tuple[SimLog, list[Path]]:
    """One run (progress lines, not a bar: several processes share the terminal) and its figures."""
    log = run_one(scenario, method, duration, bar=False)
    return log, method_figures(scenario, method, log, out) if plots else []


def _start_worker(plots: bool) -> None:
    """Each worker leaves Ctrl-C to the calling process (which cancels what has not started) and, when it will
    draw, imports matplotlib while the first run's kernels load."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if plots:
        from .viz import plots as _  # noqa: F401


class DemoRuns:
    """The runs of ``taskqp demo`` and their figures in this process and a pool of workers (``processes`` in all,
    default one per core, at most one per method; 1: this process alone). Use as a context manager; the workers
    exit with it."""

    def __init__(self, scenario: Any, out: Path, plots: bool = True, processes: int | None = None) -> None:
        self.scenario, self.out, self.plots = scenario, out, plots
        self._processes = max(1, processes or os.cpu_count() or 1)
        self._pool: ProcessPoolExecutor | None = None
        self._method_paths: list[Path] = []
        self._last: Future[list[Path]] | list[Path] = []
        self._queue: deque[str] = deque()  # the runs not started yet, taken by this process and the workers
        self._lock = threading.Lock()

    def __enter__(self) -> DemoRuns:
        return self

    def __exit__(self, *_: object) -> None:
        with self._lock:  # nothing new starts (after Ctrl-C or an error in a run)
            self._queue.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, methods: Sequence[str], duration: float | None = None) -> dict[str, SimLog]:
        """Every method's log, in ``methods``' order (the figures of each are drawn as its run ends). This process
        takes runs from the queue too, so that it works while the workers start (import taskqp, load kernels)."""
        self._queue.extend(sorted(methods, key=lambda m: m not in QP))  # the QP methods first: they take longest
        futures: dict[str, Future[tuple[SimLog, list[Path]]]] = {}

        def feed(_: object = None) -> None:  # a worker's next run, as its previous one ends
            with self._lock:
                if not self._queue or self._pool is None:
                    return
                method = self._queue.popleft()
                future = futures[method] = self._pool.submit(_run_and_draw, self.scenario, method, duration,
                                                             self.out, self.plots)
            future.add_done_callback(feed)

        workers = min(self._processes, len(methods)) - 1
        if workers > 0:
            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                             initializer=_start_worker, initargs=(self.plots,))
            for _ in range(workers):
                feed()
        results: dict[str, tuple[SimLog, list[Path]]] = {}
        while True:
            with self._lock:
                method = self._queue.popleft() if self._queue else None
            if method is None:
                break
            results[method] = _run_and_draw(self.scenario, method, duration, self.out, self.plots)
        with self._lock:  # the queue is empty: every other method has its future
            pending = dict(futures)
        results.update({m: future.result() for m, future in pending.items()})
        ordered = {m: results[m] for m in methods}
        self._method_paths = [path for _, paths in ordered.values() for path in paths]
        return {m: log for m, (log, _) in ordered.items()}

    def draw_scenario_figures(self, logs: dict[str, SimLog]) -> None:
        """Start the figures that need every run (in a worker when there is a pool); ``written`` collects them."""
        if not self.plots:
            return
        if self._pool is None:
            self._last = scenario_figures(self.scenario, logs, self.out)
        else:
            self._last = self._pool.submit(scenario_figures, self.scenario, logs, self.out)

    def written(self) -> list[Path]:
        """Every figure's path, in ``write_outputs``' order (waits for the scenario-wide figures)."""
        last = self._last.result() if isinstance(self._last, Future) else self._last
        return self._method_paths + last
