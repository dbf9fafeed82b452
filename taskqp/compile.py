"""``taskqp compile`` (or ``python -m taskqp.compile``): compile the kernels ahead of time, in parallel.

The kernels compile on first use and numba caches them on disk (taskqp/_jit.py). Compiling them means calling
them with the argument types the library really passes, so this module runs small real problems through the
public API instead of listing signatures: a list that other modules' changes would silently outdate. The one
exception is the largest kernel, ``hqp_run`` (about half of the quick start's compile): one process compiles it
alone for the argument types ``taskqp.solvers.hqp`` passes (``hqp_run_argument_types``, checked by a test),
holding its compile lock, then the paper's controllers, while a second process runs the demo's other methods
and the README's quick start, whose other kernels do not need it; when that second process reaches
``hqp_run`` it waits for the lock and loads the kernel from the shared cache. A numba compile is
single-threaded, so this is one process per core (the two took 17.0 and 15.7 s of CPU): the calling process
compiles the first group itself while a spawned worker imports taskqp and takes the second.

By default it compiles what ``taskqp demo`` and the README's quick start run (``make demo`` calls it). ``--all``
adds the kernels of the other obstacle shapes (capsule, box, point cloud); any kernel left out compiles on its
first use instead, announced by one line.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

#: The demo's methods compiled after ``hqp_run``, in its process (it is done about 5 s of CPU before the other).
PAPER_CONTROLLERS = ("ex", "ap", "primary", "smooth")
#: What the announcement says the default compile takes (measured on the 2-core development machine).
COMPILE_ESTIMATE = "about 20 s on 2 idle cores"


@dataclass
class CompileReport:
    """What ``compile_kernels`` did: wall time (s), kernel specialisations compiled (0: all were cached)."""

    seconds: float
    kernels: int
    processes: int
    groups: dict[str, tuple[float, int]]

    def summary(self) -> str:
        if self.kernels == 0:
            return f"taskqp: kernels already compiled (loaded from the cache in {self.seconds:.1f} s)"
        return (f"taskqp: compiled {self.kernels} kernel specialisations in {self.seconds:.1f} s "
                f"({self.processes} processes in parallel); later runs load them from the cache")


def _hierarchy_kernel() -> None:
    """``hqp_run`` alone, holding its compile lock (another process that needs it meanwhile waits), then the
    paper's controllers on planar5-line (their State kernels are cached by then by the other group)."""
    from taskqp.scenarios import get_scenario

    from . import _jit

    _jit.compile_helper_kernel(lambda line: None)
    scenario = get_scenario("planar5-line")
    for method in PAPER_CONTROLLERS:
        scenario.run(method, progress=False, duration=0.02)


def _quick_start() -> None:
    """The README's quick start (lwr, ``hqp`` with limits and collision rows) and the demo's ``hqp`` run: the
    kernels of the state (pairs, critical points), of the tasks and limits; ``hqp_run`` is loaded from the
    cache once the other process compiled it."""
    import taskqp as tq
    from taskqp.scenarios import get_scenario

    robot = tq.load_robot("lwr")
    scene = tq.Scene([tq.Sphere(radius=0.1, position=[0.2, 0.45, 0.66], name="ball")])
    state = tq.State(robot, robot.q_home, scene)
    ee = tq.FrameTask("ee", gain=10.0)
    target = state.frame_pose("ee")
    target.translation[1] += 0.1
    ee.set_target(target)
    stack = [ee, tq.AvoidanceTask(d_m=0.2, d_i=0.4, v_o=0.3), tq.PostureTask(robot.q_home, gain=1.0)]
    limits = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=0.05, d_i=0.3)]
    tq.solve(state, stack, method="hqp", constraints=limits)
    get_scenario("planar5-line").run("hqp", progress=False, duration=0.02)


def _demo_methods() -> None:
    """The demo's other methods on planar5-line (the closed forms and ``wqp``), then the quick start: the
    kernels that do not need ``hqp_run`` first."""
    from taskqp.scenarios import get_scenario

    scenario = get_scenario("planar5-line")
    for method in scenario.methods:
        if method != "hqp" and method not in PAPER_CONTROLLERS:
            scenario.run(method, progress=False, duration=0.02)
    _quick_start()


def _obstacle_shapes() -> None:
    """Every obstacle shape on lwr (sphere, capsule, box, point cloud) with ``wqp``: the solid kernels."""
    import numpy as np

    import taskqp as tq

    robot = tq.load_robot("lwr")
    scene = tq.Scene([tq.Sphere(radius=0.1, position=[0.4, 0.3, 0.6], name="ball"),
                      tq.Capsule(radius=0.05, length=0.3, position=[0.3, -0.4, 0.5], name="bar"),
                      tq.Box(size=[0.2, 0.2, 0.1], position=[0.5, 0.0, 0.2], name="table"),
                      tq.PointCloud(np.array([[0.4, 0.4, 0.9], [0.45, 0.4, 0.9]]), name="cloud")])
    state = tq.State(robot, robot.q_home, scene)
    ee = tq.FrameTask("ee", gain=10.0)
    ee.set_target(state.frame_pose("ee"))
    limits = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=0.05, d_i=0.3)]
    tq.solve(state, [[ee, tq.PostureTask(robot.q_home)]], method="wqp", constraints=limits)


#: The groups ``taskqp compile`` runs by default (what the demo and the quick start use), largest first.
GROUPS: dict[str, Callable[[], None]] = {"hqp_run": _hierarchy_kernel, "demo and quick start": _demo_methods}
#: The groups ``taskqp compile --all`` adds.
EXTRA_GROUPS: dict[str, Callable[[], None]] = {"obstacle shapes": _obstacle_shapes}


def _run_group(name: str) -> tuple[float, int]:
    from . import _jit

    _jit.set_announce(False)
    _jit.set_helper(False)  # the groups are the parallel processes
    seconds, kernels = _jit.compile_seconds(), _jit.compiled_kernels()  # a process may run several groups
    {**GROUPS, **EXTRA_GROUPS}[name]()
    return _jit.compile_seconds() - seconds, _jit.compiled_kernels() - kernels


def compile_kernels(processes: int | None = None, announce: Callable[[str], None] | None = None,
                    everything: bool = False) -> CompileReport:
    """Compile (or load from the cache) the kernels the demo and the quick start use (``everything``: also
    those of every obstacle shape); ``processes`` (this one and spawned workers) defaults to the number of
    cores, at most one per group."""
    groups = [*GROUPS, *EXTRA_GROUPS] if everything else list(GROUPS)
    processes = max(1, min(processes or os.cpu_count() or 1, len(groups)))
    started = time.perf_counter()
    if announce is not None:
        plural = "process" if processes == 1 else "processes"
        announce(f"taskqp: compiling taskqp's kernels, once per install ({processes} {plural}; {COMPILE_ESTIMATE}"
                 ", a second when they are cached) ...")
    if processes == 1:
        results = {name: _run_group(name) for name in groups}
    else:  # this process compiles the first group while spawned workers (importing taskqp meanwhile) take the rest
        with ProcessPoolExecutor(max_workers=processes - 1, mp_context=get_context("spawn")) as pool:
            others = {name: pool.submit(_run_group, name) for name in groups[1:]}
            results = {groups[0]: _run_group(groups[0])}
            results.update({name: future.result() for name, future in others.items()})
    seconds = time.perf_counter() - started
    return CompileReport(seconds, sum(k for _, k in results.values()), processes, results)


def main(argv: list[str] | None = None) -> int:
    everything = "--all" in (sys.argv[1:] if argv is None else argv)
    report = compile_kernels(announce=lambda line: print(line, flush=True), everything=everything)
    print(report.summary(), flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
