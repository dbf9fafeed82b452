"""The ``taskqp`` command: ``demo``, ``compare``, ``bench``, ``scenarios`` and ``compile``.

Exit codes: 0 on success, 2 on a usage error (unknown scenario or method, malformed number, unwritable output
folder; printed after the subcommand's usage line), 1 on failure. When stderr is not a terminal, runs print
plain progress lines (percent, ETA) instead of a progress bar.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from . import __version__
from ._extras import require
from .demo_runs import DemoRuns, method_figures, run_one, scenario_figures
from .exceptions import TaskqpError
from .scenarios import SCENARIOS, get_scenario
from .sim import SimLog

DEFAULT_SCENARIO = "planar5-line"
MAX_DURATION = 600.0  # s of simulated time: a longer run is a typo (1 ms steps: 600,000 steps)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taskqp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"taskqp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scenario_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                       help=f"scenario name (default {DEFAULT_SCENARIO}); one of: {', '.join(SCENARIOS)}")
        p.add_argument("--methods", default=None,
                       help="comma-separated methods to run (default: every method of the scenario)")
        p.add_argument("--duration", type=_duration, default=None,
                       help=f"simulated time in s, at most {MAX_DURATION:.0f} (default: the scenario's full run)")
        p.add_argument("--closed-form-limits", action="store_true",
                       help="run the closed forms within the robot's velocity and acceleration limits "
                            "(scale_to_limits with the previous command; default: the paper's unlimited commands)")

    demo = sub.add_parser("demo", help="run a scenario with every method: table, plots (PNG), animation (HTML)")
    scenario_args(demo)
    demo.add_argument("--out", type=Path, default=Path("out"), help="output folder (default ./out)")
    demo.add_argument("--live", action="store_true",
                      help="open a meshcat server (127.0.0.1), print its URL and play the showcase run at real time")
    demo.add_argument("--screenshot", action="store_true",
                      help="save a PNG of the animation's final frame rendered by headless Chromium")
    demo.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    demo.add_argument("--no-html", action="store_true", help="skip the meshcat HTML animation")

    compare = sub.add_parser("compare", help="run a scenario with every method and print the comparison")
    scenario_args(compare)
    compare.add_argument("--json", action="store_true", help="print the table as JSON (SI units)")

    bench = sub.add_parser("bench", help="per-step timings against mink and pink (code in benchmarks/)")
    bench.add_argument("--quick", action="store_true", help="a reduced run (under a minute)")
    bench.add_argument("--json", action="store_true", help="print JSON instead of the markdown table")
    bench.add_argument("--steps", type=_positive_int, default=None, help="timed steps per case")

    sub.add_parser("scenarios", help="list the scenarios with their methods")
    compile_ = sub.add_parser("compile", help="compile the numba kernels ahead of time (once per install), in parallel")
    compile_.add_argument("--processes", type=_positive_int, default=None,
                          help="compiling processes (default: one per core, at most one per kernel group)")
    compile_.add_argument("--all", action="store_true", dest="everything",
                          help="also the kernels of every obstacle shape (default: those the demo and the README's "
                               "quick start use; the others compile on first use)")
    _add_campaign(sub)
    for command in sub.choices.values():
        command.set_defaults(usage=command.format_usage)  # printed above a usage error found after parsing
    return parser


def _add_campaign(sub: Any) -> None:
    from .campaign import command

    command.add_parser(sub)


def _campaign(args: argparse.Namespace) -> int:
    from .campaign import command

    return command.main(args)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, received {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, received {text!r}")
    return value


def _duration(text: str) -> float:
    value = _positive_float(text)
    if value > MAX_DURATION:
        raise argparse.ArgumentTypeError(f"expected a duration in (0, {MAX_DURATION:.0f}] s, received {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, received {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, received {text!r}")
    return value


class UsageError(Exception):
    """Bad command-line input: printed with the valid choices, exit code 2."""


def _select(args: argparse.Namespace) -> tuple[Any, list[str]]:
    if args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; valid scenarios: {', '.join(SCENARIOS)}")
    scenario = get_scenario(args.scenario)
    if args.closed_form_limits:
        scenario = scenario.with_closed_form_limits()
    if args.methods is None:
        return scenario, list(scenario.methods)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in scenario.methods]
    if bad or not methods:
        raise UsageError(f"unknown method(s) {', '.join(bad) or '(none given)'} for {scenario.name}; valid "
                         f"methods: {', '.join(scenario.methods)}")
    return scenario, methods


def _check_out(out: Path) -> Path:
    """Create the output folder and make sure it takes files, before any simulation runs."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; give a folder (it is created if missing)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}); give a writable folder") from None
    return out


def run_methods(scenario: Any, methods: Sequence[str], duration: float | None = None,
                progress: bool | None = None, on_done: Callable[[str, SimLog], None] | None = None
                ) -> dict[str, SimLog]:
    """Simulate every method of ``methods`` on ``scenario``, one after the other: a progress bar on a terminal
    (stderr), progress lines otherwise; ``progress=False`` shows neither. ``on_done(method, log)`` is called after
    each run."""
    logs = {}
    for m in methods:
        logs[m] = run_one(scenario, m, duration, progress)
        if on_done is not None:
            on_done(m, logs[m])
    return logs


def comparison(scenario: Any, logs: dict[str, SimLog]) -> dict[str, Any]:
    """The JSON of ``taskqp compare --json``."""
    return {"scenario": scenario.name, "params": _jsonable(scenario.params()),
            "methods": {m: log.metrics() for m, log in logs.items()}}


def format_table(result: dict[str, Any], goal_applies: bool = True) -> str:
    """The comparison as a markdown table with units; "n/a" where a column does not apply (no obstacle; no
    common goal when ``goal_applies`` is False: tasks that conflict by design)."""
    head = ("| method | min distance [m] | max tracking error [m] | RMS tracking error [m] | max joint speed "
            "[rad/s] | max joint accel [rad/s²] | reached goal | stuck | median step [µs] |")
    rows = [head, "|" + "---|" * 9]
    for method, m in result["methods"].items():
        dmin = "n/a" if m["min_distance"] is None else f"{m['min_distance']:.4f}"
        reached, stuck = (("yes" if m["reached_goal"] else "no"), ("yes" if m["stuck"] else "no")) if goal_applies \
            else ("n/a", "n/a")
        rows.append(f"| {method} | {dmin} | {m['max_tracking_error']:.2e} | {m['rms_tracking_error']:.2e} | "
                    f"{m['max_joint_speed']:.3g} | {m['max_joint_accel']:.3g} | {reached} | {stuck} | "
                    f"{m['step_us_median']:.0f} |")
    return "\n".join(rows)


def _goal_applies(scenario: Any) -> bool:
    """False for a scenario whose tasks conflict by design (planar4-priorities: six rows on four joints), where
    "reached goal" and "stuck" mean nothing; its claim is the ordering of the residuals."""
    return not hasattr(scenario, "priorities")


def _table(scenario: Any, result: dict[str, Any]) -> str:
    table = format_table(result, goal_applies=_goal_applies(scenario))
    if not _goal_applies(scenario):
        table += ("\nreached goal, stuck: n/a, the tasks conflict by design (more task rows than joints); "
                  "the tasks' residuals rank by priority instead")
    return table


def format_params(scenario: Any) -> str:
    params = scenario.params()
    return "\n".join(f"  {k} = {v}" for k, v in params.items())


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def write_outputs(scenario: Any, logs: dict[str, SimLog], out: Path, plots: bool = True,
                  html: bool = True) -> list[Path]:
    """Per method the three-panel and arm-motion figures, the comparison figure, the scenario's extra figures
    (all skipped when ``plots`` is False) and the meshcat animation of its showcase method (when ``html``);
    returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if plots:
        written.extend(_write_plots(scenario, logs, out))
    if html:
        written.append(record(scenario, logs, out))
    return written


def _write_plots(scenario: Any, logs: dict[str, SimLog], out: Path) -> list[Path]:
    written = [path for method, log in logs.items() for path in method_figures(scenario, method, log, out)]
    return written + scenario_figures(scenario, logs, out)


def record(scenario: Any, logs: dict[str, SimLog], out: Path) -> Path:
    """The meshcat animation (standalone HTML) of the scenario's showcase run (or the first run)."""
    from .viz import record_animation

    method = scenario.showcase if scenario.showcase in logs else next(iter(logs))
    log = logs[method]
    robot, scene = scenario.setup()
    return record_animation(robot, log.t, log.q, scene=scene, obstacle_positions=log.obstacle_positions,
                            targets=log.ee_target, path=out / f"{scenario.name}_{method}.html")


def _demo(args: argparse.Namespace) -> int:
    scenario, methods = _select(args)
    _check_out(args.out)
    if not (args.no_plots and args.no_html) or args.screenshot or args.live:
        require("taskqp demo's figures, animation and live view", "viz", "meshcat", "matplotlib")
    print(f"scenario {scenario.name}: {scenario.description}")
    print("parameters:\n" + format_params(scenario), flush=True)
    # the runs and their figures shared between this process and workers (one process per core); the animation
    # here, while a worker draws the comparison figure
    with DemoRuns(scenario, args.out, plots=not args.no_plots) as runs:
        logs = runs.run(methods, args.duration)
        print(_table(scenario, comparison(scenario, logs)), flush=True)
        runs.draw_scenario_figures(logs)
        animation = [] if args.no_html else [record(scenario, logs, args.out)]
        written = runs.written() + animation
    for path in written:
        print(f"wrote {path}")
    if args.screenshot:
        from .viz import screenshot

        html = next((p for p in written if p.suffix == ".html"), None) or record(scenario, logs, args.out)
        log = logs[scenario.showcase if scenario.showcase in logs else methods[0]]
        png = screenshot(html, args.out / f"{scenario.name}_final.png", seek_time=float(log.t[-1]))
        print(f"wrote {png}")
    if args.live:
        _live(scenario, logs)
    return 0


def _live(scenario: Any, logs: dict[str, SimLog]) -> None:
    """Play the showcase run in a live meshcat view at real time (Ctrl-C or SIGTERM stop it cleanly)."""
    from .state import State
    from .viz import MeshcatView

    method = scenario.showcase if scenario.showcase in logs else next(iter(logs))
    log = logs[method]
    robot, scene = scenario.setup()
    with MeshcatView(robot, scene, d_m=scenario.d_m, d_i=getattr(scenario, "d_i", 0.4)) as view:
        print(f"meshcat: {view.url()}  (playing {scenario.name} / {method}; Ctrl-C to stop)", flush=True)
        state = State(robot, log.q[0], scene)
        start = time.perf_counter()
        for k, t in enumerate(log.t):
            for name, positions in log.obstacle_positions.items():
                scene[name].position = positions[k]
            state.update(log.q[k])
            view.update(state, target=log.ee_target[k])
            delay = t - (time.perf_counter() - start)
            if delay > 0:
                time.sleep(delay)
        print("run finished; the view stays open until Ctrl-C", flush=True)
        while True:
            time.sleep(0.5)


def _compare(args: argparse.Namespace) -> int:
    scenario, methods = _select(args)
    logs = run_methods(scenario, methods, args.duration)
    result = comparison(scenario, logs)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"scenario {scenario.name}: {scenario.description}")
        print("parameters:\n" + format_params(scenario))
        print(_table(scenario, result))
    return 0


def _bench(args: argparse.Namespace) -> int:
    root = Path(__file__).resolve().parent.parent
    if not (root / "benchmarks" / "run.py").exists():
        raise UsageError("taskqp bench needs the source checkout (benchmarks/ beside taskqp/); "
                         "run it from a clone of the repository")
    sys.path.insert(0, str(root))
    bench_main = importlib.import_module("benchmarks.run").main

    argv = (["--quick"] if args.quick else []) + (["--json"] if args.json else [])
    argv += ["--steps", str(args.steps)] if args.steps else []
    return int(bench_main(argv))


def _scenarios(_: argparse.Namespace) -> int:
    for name, scenario in SCENARIOS.items():
        print(f"{name:20s} {scenario.description}\n{'':20s} methods: {', '.join(scenario.methods)}")
    return 0


def _compile(args: argparse.Namespace) -> int:
    from .compile import compile_kernels

    report = compile_kernels(args.processes, announce=lambda line: print(line, flush=True),
                             everything=args.everything)
    print(report.summary(), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handlers = {"demo": _demo, "compare": _compare, "bench": _bench, "scenarios": _scenarios, "compile": _compile,
                "campaign": _campaign}
    try:
        return handlers[args.command](args)
    except UsageError as exc:
        print(args.usage().rstrip(), file=sys.stderr)
        print(f"taskqp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except TaskqpError as exc:
        print(f"taskqp {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
