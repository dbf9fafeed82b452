"""The real-robot cases alone: the Panda cases (p) and the lwr State case they are compared with, interleaved.

``python -m benchmarks.real_robots`` times the same cases as ``taskqp bench`` builds for the Panda (``panda.py``)
and the lwr's ``State.update + critical_points`` with 10 spheres, in interleaved rounds, and prints their medians
and the four Panda ratios of issue 14. ``--clock thread`` times per-thread CPU time (``time.thread_time_ns``: a
step preempted by another process on a shared machine is not charged for the wait; each reading costs a system
call, about 1 µs here, included in every step) instead of wall time (``time.perf_counter_ns``, the benchmark's).
Only ratios within one run mean anything: this machine's speed varies by up to 2× between runs.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from collections.abc import Callable

import numpy as np

from . import cases as loops
from . import scenario as scen
from .panda import N_SPHERES, STATE, available, panda_cases, panda_goals, panda_ratios
from .run import recorded_configurations

CLOCKS: dict[str, Callable[[], int]] = {"wall": time.perf_counter_ns, "thread": time.thread_time_ns}


def build(peers: bool) -> tuple[list[loops.Case], list[str]]:
    """The lwr State case (f, 10 spheres) and the Panda cases, as ``benchmarks.run.build_cases`` makes them."""
    sc = scen.build_scenario()
    qs = recorded_configurations(sc)
    lwr = loops.StateLoop(sc.robot, sc.scene(N_SPHERES), qs)
    cases = [loops.Case("f", "taskqp", STATE, "-", N_SPHERES, lwr.step, note="influence 0.4 m")]
    panda, notes = panda_cases(sc, qs, peers, recorded_configurations)
    return cases + panda, notes


def measure(cases: list[loops.Case], steps: int, rounds: int, warmup: int, clock: Callable[[], int]
            ) -> dict[str, np.ndarray]:
    """Per-step times (ns) of every case: ``warmup`` steps each, then ``rounds`` rounds of ``steps / rounds``
    steps per case, the case order rotating each round (as ``benchmarks.run.measure``)."""
    per = math.ceil(steps / max(1, rounds))
    for c in cases:
        for _ in range(warmup):
            c.step()
    times = {c.key: np.empty(per * rounds) for c in cases}
    for r in range(rounds):
        shift = r % len(cases)
        for c in cases[shift:] + cases[:shift]:
            out, step = times[c.key], c.step
            gc.collect()
            gc.disable()
            try:
                for i in range(r * per, (r + 1) * per):
                    t0 = clock()
                    step()
                    out[i] = clock() - t0
            finally:
                gc.enable()
    return times


def main(argv: list[str] | None = None) -> int:
    """Time the real-robot cases; print a markdown table and the ratios against the issue's goals."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.real_robots", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="timed steps per case (default 2000)")
    p.add_argument("--rounds", type=int, default=10, help="interleaved rounds (default 10)")
    p.add_argument("--warmup", type=int, default=200, help="warm-up steps per case (default 200)")
    p.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="wall (default) or thread CPU time")
    p.add_argument("--no-peers", action="store_true", help="skip mink")
    args = p.parse_args(argv)
    if args.steps < 1 or args.rounds < 1 or args.warmup < 0:
        p.error("--steps and --rounds must be >= 1, --warmup >= 0")
    if not available():
        print("example-robot-data is not installed: no real-robot cases to time", file=sys.stderr)
        return 1
    cases, notes = build(peers=not args.no_peers)
    start = time.perf_counter()
    times = measure(cases, args.steps, args.rounds, args.warmup, CLOCKS[args.clock])
    rows = []
    print(f"{args.clock} clock, {args.steps} steps per case in {args.rounds} interleaved rounds after "
          f"{args.warmup} warm-up steps ({time.perf_counter() - start:.0f} s)\n")
    print("| case | library | method | backend | median µs | p90 µs |\n|---|---|---|---|---:|---:|")
    for c in cases:
        t = times[c.key] / 1e3
        row = {"case": c.case, "library": c.library, "method": c.method, "backend": c.backend,
               "obstacles": c.obstacles, "median_us": float(np.median(t))}
        rows.append(row)
        print(f"| {c.case} | {c.library} | {c.method} | {c.backend} | {row['median_us']:.1f} | "
              f"{float(np.percentile(t, 90)):.1f} |")
    print()
    for text, value, threshold, at_least in panda_goals(panda_ratios(rows)):
        met = value is not None and (value >= threshold if at_least else value <= threshold)
        shown = "—" if value is None else f"{value:.2f}"
        print(f"- {text}: {shown} → {'met' if met else 'NOT met'}")
    for note in notes:
        print(f"- note: {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
