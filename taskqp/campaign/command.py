"""``taskqp campaign``: its command-line options and what it does with them.

``add_parser(subparsers)`` registers the subcommand; ``main(args)`` runs it. Bad input (unknown robot or
method, negative or absurd counts, speeds, dt) exits 2 with the usage; an unreachable scheduler exits 1 with
a message within ``CONNECT_TIMEOUT`` s; Ctrl-C (or SIGTERM) stops the workers and keeps the rows already
written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import taskqp as tq

from .config import (
    CAMPAIGN_METHODS,
    DEFAULT_ROBOTS,
    MAX_DT,
    MAX_DURATION,
    MAX_LEAD_TIME,
    MAX_LOOKAHEAD,
    MAX_OBSTACLES,
    MAX_REACTION_TIME,
    MAX_SPEED,
    CampaignConfig,
)
from .episode import robot_for

MAX_EPISODES = 100_000_000
MAX_WORKERS = 4096


def _int_in(low: int, high: int, what: str) -> Any:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected a whole number, received {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{what}: expected {low} to {high}, received {value}")
        return value
    return parse


def _float_in(low: float, high: float, what: str, unit: str, open_low: bool) -> Any:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected a number, received {text!r}") from None
        too_low = value <= low if open_low else value < low
        if not math.isfinite(value) or too_low or value > high:
            bound = ">" if open_low else ">="
            raise argparse.ArgumentTypeError(f"{what}: expected a number {bound} {low:g} and <= {high:g} {unit}, "
                                             f"received {text!r}")
        return value
    return parse


def _robots(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("--robots: give at least one robot name")
    for name in names:
        try:
            robot_for(name)
        except tq.TaskqpError as exc:  # an unknown name, or a real arm without example-robot-data
            raise argparse.ArgumentTypeError(str(exc)) from None
    return names


def _horizons(text: str) -> tuple[float, ...]:
    """``--lookahead``: comma-separated horizons in (0, MAX_LOOKAHEAD] s."""
    parse = _float_in(0.0, MAX_LOOKAHEAD, "--lookahead", "s", open_low=True)
    values = tuple(sorted({parse(part.strip()) for part in text.split(",") if part.strip()}))
    if not values:
        raise argparse.ArgumentTypeError("--lookahead: give at least one horizon in s, e.g. 0.1,0.25,0.5")
    return values


def _methods(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in CAMPAIGN_METHODS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown method(s) {', '.join(bad) or '(none given)'}; valid methods: "
                                         f"{', '.join(CAMPAIGN_METHODS)}")
    return names


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``taskqp campaign`` on the ``taskqp`` subparsers."""
    d = CampaignConfig()
    p = subparsers.add_parser(
        "campaign", help="randomized closed-loop safety episodes on Dask, judged by an independent referee",
        description="Run N randomized closed-loop episodes from one seed (robot, start, 1-10 obstacles, moving or "
                    "static, tool target, dt, duration and method drawn per episode), recompute every distance with "
                    "coal, and report breaches of d_s, limit excess, failures and smoothness per method and per "
                    "obstacle-speed band. Units: m, s, m/s, rad/s².")
    p.add_argument("--episodes", type=_int_in(1, MAX_EPISODES, "--episodes"), default=100,
                   help="number of episodes (default 100)")
    p.add_argument("--seed", type=_int_in(0, 2**63 - 1, "--seed"), default=0, help="campaign seed (default 0)")
    p.add_argument("--workers", type=_int_in(1, MAX_WORKERS, "--workers"), default=None,
                   help="Dask worker processes of the embedded cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster, e.g. tcp://host:8786 (default: an embedded LocalCluster)")
    p.add_argument("--json", action="store_true",
                   help="print the summary and the per-episode rows as JSON (progress goes to stderr)")
    p.add_argument("--robots", type=_robots, default=DEFAULT_ROBOTS,
                   help=f"comma-separated robot names (default {','.join(DEFAULT_ROBOTS)}; any name "
                        "taskqp.load_robot accepts, or the real arms panda, ur5, xarm7 of example-robot-data)")
    p.add_argument("--methods", type=_methods, default=CAMPAIGN_METHODS,
                   help=f"comma-separated methods (default all: {','.join(CAMPAIGN_METHODS)})")
    speed = _float_in(0.0, MAX_SPEED, "--speed", "m/s", open_low=False)
    p.add_argument("--speed", nargs=2, type=speed, metavar=("MIN", "MAX"), default=d.speed,
                   help=f"speed range of moving obstacles, m/s (default {d.speed[0]:g} {d.speed[1]:g})")
    p.add_argument("--static-fraction", type=_float_in(0.0, 1.0, "--static-fraction", "", open_low=False),
                   default=d.static_fraction, help=f"probability that an obstacle is static (default "
                                                   f"{d.static_fraction:g})")
    p.add_argument("--dt", nargs=2, type=_float_in(0.0, MAX_DT, "--dt", "s", open_low=True), metavar=("MIN", "MAX"),
                   default=d.dt, help=f"control period range, s (default {d.dt[0]:g} {d.dt[1]:g})")
    p.add_argument("--duration", nargs=2, type=_float_in(0.0, MAX_DURATION, "--duration", "s", open_low=True),
                   metavar=("MIN", "MAX"), default=d.duration,
                   help=f"simulated time range per episode, s (default {d.duration[0]:g} {d.duration[1]:g})")
    p.add_argument("--obstacles", nargs=2, type=_int_in(1, MAX_OBSTACLES, "--obstacles"), metavar=("MIN", "MAX"),
                   default=d.obstacles, help=f"obstacle count range (default {d.obstacles[0]} {d.obstacles[1]})")
    p.add_argument("--accel-limit", type=_float_in(0.0, 1e6, "--accel-limit", "rad/s²", open_low=True),
                   default=d.accel_limit, help=f"joint acceleration limit for robots without their own, rad/s² "
                                               f"(default {d.accel_limit:g})")
    p.add_argument("--reaction-time", type=_float_in(0.0, MAX_REACTION_TIME, "--reaction-time", "s", open_low=False),
                   default=d.reaction_time, help="reaction time of the QP methods' collision constraint, s: d_s and "
                                                 "d_i grow with approach speed × it plus the braking distance "
                                                 f"(default {d.reaction_time:g} = off)")
    p.add_argument("--lookahead", type=_horizons, default=d.lookahead, metavar="T1,T2,...",
                   help="look-ahead horizons of the QP methods' collision constraint, s, e.g. 0.1,0.25,0.5: rows "
                        "at the moving obstacles' positions that far ahead (default none = off)")
    p.add_argument("--lead-time", type=_float_in(0.0, MAX_LEAD_TIME, "--lead-time", "s", open_low=False),
                   default=d.lead_time, help="start every moving obstacle this long upstream on its path, s, so "
                                             "that it approaches from farther away (default 0 = at its drawn "
                                             "place near the arm)")
    p.add_argument("--closed-form-limits", action="store_true",
                   help="run the closed forms (ex, ap, primary, smooth) with scale_to_limits and the previous "
                        "command: every command within the velocity and acceleration limits (default off: the "
                        "paper's unlimited commands)")
    p.add_argument("--results", type=Path, default=None,
                   help="JSON-lines results file, one episode per line, appended as episodes finish "
                        "(default out/campaign_<seed>.jsonl)")
    p.add_argument("--resume", type=Path, metavar="FILE", default=None,
                   help="continue the campaign of this results file: skip its episodes, append the others")
    p.add_argument("--markdown", type=Path, metavar="FILE", default=None, help="also write the report as markdown")
    p.add_argument("--replay", type=_int_in(0, MAX_EPISODES, "--replay"), metavar="INDEX", default=None,
                   help="rerun episode INDEX of this seed and options; write its meshcat animation (HTML) and "
                        "three-panel figure (PNG) to --out")
    p.add_argument("--out", type=Path, default=Path("out"), help="folder of the replay files (default ./out)")
    p.set_defaults(campaign_parser=p)
    return p


def _config(args: argparse.Namespace) -> CampaignConfig:
    try:
        return CampaignConfig(robots=tuple(args.robots), methods=tuple(args.methods), speed=tuple(args.speed),
                              static_fraction=args.static_fraction, dt=tuple(args.dt), duration=tuple(args.duration),
                              obstacles=tuple(args.obstacles), accel_limit=args.accel_limit,
                              reaction_time=args.reaction_time, lead_time=args.lead_time,
                              closed_form_limits=args.closed_form_limits, lookahead=tuple(args.lookahead))
    except tq.InvalidInputError as exc:
        args.campaign_parser.error(str(exc))  # exits 2 with the usage
        raise


def _option_text(args: argparse.Namespace) -> str:
    """The options that define the episodes, as a command line (for the replay hint and the report)."""
    parts = [f"--seed {args.seed}", f"--robots {','.join(args.robots)}", f"--methods {','.join(args.methods)}",
             f"--speed {args.speed[0]:g} {args.speed[1]:g}", f"--static-fraction {args.static_fraction:g}",
             f"--dt {args.dt[0]:g} {args.dt[1]:g}", f"--duration {args.duration[0]:g} {args.duration[1]:g}",
             f"--obstacles {args.obstacles[0]} {args.obstacles[1]}", f"--accel-limit {args.accel_limit:g}"]
    if args.reaction_time:
        parts.append(f"--reaction-time {args.reaction_time:g}")
    if args.lookahead:
        parts.append("--lookahead " + ",".join(f"{h:g}" for h in args.lookahead))
    if args.lead_time:
        parts.append(f"--lead-time {args.lead_time:g}")
    if args.closed_form_limits:
        parts.append("--closed-form-limits")
    return " ".join(parts)


def main(args: argparse.Namespace) -> int:
    """Run ``taskqp campaign`` with parsed ``args``; returns the exit code."""
    config = _config(args)
    if args.replay is not None:
        from .replay import replay_episode

        row, written = replay_episode(config, args.seed, args.replay, args.out)
        print(json.dumps(row, indent=2) if args.json else _episode_text(row))
        for path in written:
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
        return 0
    from .report import format_report, summarize
    from .runner import run_campaign

    results = args.resume or args.results or Path("out") / f"campaign_{args.seed}.jsonl"
    workers = args.workers or os.cpu_count() or 1
    if args.resume is not None and not args.resume.exists():
        args.campaign_parser.error(f"--resume {args.resume}: no such results file")
    started = time.perf_counter()
    previous = signal.signal(signal.SIGTERM, _stop)  # `kill PID` stops as cleanly as Ctrl-C
    try:
        rows = run_campaign(config, args.seed, args.episodes, workers=workers, scheduler=args.scheduler,
                            results=results, resume=args.resume is not None, progress=True,
                            progress_stream=sys.stderr if args.json else sys.stdout)
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - started
    summary = summarize(rows)
    timing = summary["timing"]
    rate = (f"; {timing['episodes_per_cpu_s']:.3g} episodes ({timing['steps_per_cpu_s']:.0f} steps) per CPU-second "
            "of a worker" if timing["steps_per_cpu_s"] else "")
    header = (f"taskqp campaign: {len(rows)} episodes ({summary['steps']} steps), seed {args.seed}, "
              f"{workers if args.scheduler is None else 'cluster'} workers, {wall:.0f} s wall{rate}; "
              f"results in {results}.\n\nOptions: `{_option_text(args)}`")
    replay = f"taskqp campaign {_option_text(args)} --replay"
    report = format_report(summary, header=header, replay=replay)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report)
    if args.json:
        print(json.dumps({"campaign": {"seed": args.seed, "episodes": len(rows), "config": config.to_dict(),
                                       "fingerprint": config.fingerprint(args.seed), "results": str(results),
                                       "workers": workers, "scheduler": args.scheduler, "wall_s": wall},
                          "summary": summary, "episodes": rows}))
    else:
        print(report)
    return 0


def _stop(signum: int, frame: Any) -> None:
    """SIGTERM: stop like Ctrl-C (the workers are closed, the rows written so far are kept)."""
    raise KeyboardInterrupt


def _episode_text(row: dict[str, Any]) -> str:
    at = row.get("min_distance_at") or {}
    d = row.get("min_distance")
    lines = [f"episode {row['index']} (seed {row['seed']}): {row.get('robot')} / {row.get('method')}, "
             f"{row.get('obstacles')} obstacles, fastest {row.get('max_speed', 0.0):.2f} m/s, "
             f"dt {row.get('dt', 0.0) * 1e3:.2f} ms, {row.get('steps')} steps",
             f"  min true distance {'—' if d is None else f'{d:.4f} m'} ({at.get('link')} – {at.get('obstacle')} at "
             f"t = {at.get('t', 0.0):.3f} s); steps below d_s {row.get('steps_below_ds')} "
             f"(status ok at {row.get('steps_below_ds_ok')}), in contact {row.get('steps_below_zero')}",
             f"  statuses {row.get('statuses')}; peak accel {row.get('peak_accel', 0.0):.3g} rad/s²; "
             f"exception {row.get('exception')}"]
    return "\n".join(lines)
