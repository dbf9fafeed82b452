"""The demo's figures drawn while its simulations run: a second process renders each method's PNGs as soon as
that method's run ends.

``taskqp demo`` simulates its methods one after the other in one process (one core). Each method's two figures
(three-panel and arm motion, about 0.7 s of CPU each, 16 for planar5-line) are independent of the later runs,
so one spawned worker renders them on the other core while the next method runs; the comparison and the
scenario's extra figures need every run and are drawn by the calling process at the end. The files, their
order and their content are those of :func:`taskqp.cli.write_outputs`.
"""

from __future__ import annotations

from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from .sim import SimLog

_SETUPS: dict[str, Any] = {}  # per worker process: scenario name -> (robot, scene), built once


def _warm_up(scenario: Any) -> None:
    from .viz import plots  # noqa: F401

    _SETUPS[scenario.name] = scenario.setup()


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


class BackgroundFigures:
    """Renders each method's figures in one spawned worker process as runs finish (``submit``), then the
    scenario-wide figures here (``finish``). Use as a context manager; the worker exits with it."""

    def __init__(self, scenario: Any, out: Path) -> None:
        self.scenario, self.out = scenario, out
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn"))
        self._pending: list[Future[list[Path]]] = []
        self._pool.submit(_warm_up, scenario)  # the worker imports matplotlib while the first method runs

    def __enter__(self) -> BackgroundFigures:
        return self

    def __exit__(self, *_: object) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def submit(self, method: str, log: SimLog) -> None:
        """Queue the figures of one finished run."""
        self._pending.append(self._pool.submit(method_figures, self.scenario, method, log, self.out))

    def finish(self, logs: dict[str, SimLog]) -> list[Path]:
        """Draw the scenario-wide figures while the worker ends its queue; every path, in
        ``write_outputs``'s order."""
        last = scenario_figures(self.scenario, logs, self.out)
        written = [path for future in self._pending for path in future.result()]
        return written + last
