"""The campaign's figures: rates with counts per method and per obstacle-speed band, the referee's agreement,
the failing episodes, and the goals of the never-silently-unsafe issue marked met or not met.

An episode *breaches* d_s when the referee's true distance falls below d_s at some step, and does so
*silently* when the solver's status was ``"ok"`` at such a step. A *limit excess* is, for the QP methods
(which carry joint and velocity limits as hard constraints), a step beyond a joint-position or velocity limit;
for the closed forms (which have no limits), a step with |q̇|∞ above ``EXTREME_FACTOR`` times the velocity
limit and status ``"ok"`` (an unflagged extreme velocity).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .avoidability import MOVABLE_THRESHOLD
from .config import QP_METHODS
from .episode import EXTREME_FACTOR

#: Upper edges of the obstacle-speed bands, m/s (an episode's band is that of its fastest obstacle).
SPEED_BANDS = (0.5, 1.0, 1.5)
#: The referee and the library must agree to this on primitive shapes, m.
REFEREE_TOLERANCE = 1e-9
#: Speed up to which issue 16 asks for zero breaches of d_s on lwr, m/s.
GOAL_SPEED = 1.0

Flag = Callable[[dict[str, Any]], bool]


def speed_band(speed: float) -> str:
    """The label of the band holding ``speed`` (m/s)."""
    if speed <= 0.0:
        return "static"
    low = 0.0
    for high in SPEED_BANDS:
        if speed <= high:
            return f"{low:g}–{high:g} m/s"
        low = high
    return f"> {SPEED_BANDS[-1]:g} m/s"


def _n(row: dict[str, Any], key: str) -> int:
    return int(row.get(key) or 0)


def limit_excess(row: dict[str, Any]) -> bool:
    """See the module docstring."""
    if row.get("method") in QP_METHODS:
        return _n(row, "q_excess_steps") > 0 or _n(row, "v_excess_steps") > 0
    return _n(row, "extreme_ok_steps") > 0


#: The per-episode flags of the tables, in column order: (key, column title, test).
FLAGS: tuple[tuple[str, str, Flag], ...] = (
    ("exception", "exception", lambda r: r.get("exception") is not None),
    ("nonfinite", "NaN/inf", lambda r: _n(r, "nonfinite_steps") > 0),
    ("breach", "below d_s", lambda r: _n(r, "steps_below_ds") > 0),
    ("silent_breach", "silently below d_s", lambda r: _n(r, "steps_below_ds_ok") > 0),
    ("contact", "contact (d < 0)", lambda r: _n(r, "steps_below_zero") > 0),
    ("frozen", "still while below d_s", lambda r: _n(r, "frozen_steps_below_ds") > 0),
    ("limit_excess", "limit excess", limit_excess),
    ("accel", "accel > limit", lambda r: _n(r, "accel_steps") > 0),
    ("chatter", "chattering", lambda r: _n(r, "chatter_steps") > 0),
    ("failed", "status failed", lambda r: _n(r.get("statuses") or {}, "failed") > 0),
    ("infeasible", "status infeasible", lambda r: _n(r.get("statuses") or {}, "infeasible") > 0),
    ("stuck", "stuck", lambda r: bool(r.get("stuck"))),
)
_FLAG = {key: test for key, _, test in FLAGS}


def referee_disagrees(row: dict[str, Any]) -> bool:
    """The library's distance differs from coal's beyond REFEREE_TOLERANCE on a primitive pair, is below the
    referee's lower bound of a primitive pair it did not compute, or a pair is missing from the library's critical
    set."""
    return ((row.get("referee_diff_primitive") or 0.0) > REFEREE_TOLERANCE or _n(row, "referee_missing") > 0
            or _n(row, "referee_below_bound") > 0)


def frozen_ok_steps(row: dict[str, Any]) -> int:
    """Steps standing still below d_s with status ``"ok"``. Rows written before the campaign counted them
    (no ``frozen_steps_below_ds_ok``) give the upper bound min(still steps, steps below d_s with "ok")."""
    if "frozen_steps_below_ds_ok" in row:
        return _n(row, "frozen_steps_below_ds_ok")
    return min(_n(row, "frozen_steps_below_ds"), _n(row, "steps_below_ds_ok"))


def frozen_failure(row: dict[str, Any]) -> bool:
    """Standing still below d_s as a failure: always for ``wqp``/``hqp`` (their relaxed QP must move the arm
    away, issue 16 item 4); for the closed forms only with status ``"ok"``, since a tool-priority method standing
    still because no joint in its null space moves the point says so with status ``"unprotected"``."""
    if row.get("method") in QP_METHODS:
        return _n(row, "frozen_steps_below_ds") > 0
    return frozen_ok_steps(row) > 0


def failures(row: dict[str, Any]) -> list[str]:
    """Why an episode counts as failing (empty when it does not)."""
    tests = dict(_FLAG, frozen=frozen_failure)
    reasons = [key for key in ("exception", "nonfinite", "silent_breach", "limit_excess", "frozen", "failed")
               if tests[key](row)]
    if referee_disagrees(row):
        reasons.append("referee")
    return reasons


def _median(rows: Sequence[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in rows if isinstance(r.get(key), int | float) and np.isfinite(r[key])]
    return float(np.median(values)) if values else None


def group_figures(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts of every flag, and medians, over ``rows``."""
    out: dict[str, Any] = {"episodes": len(rows)}
    for key, _, test in FLAGS:
        out[key] = sum(1 for r in rows if test(r))
    out["median_min_distance"] = _median(rows, "min_distance")
    out["median_peak_accel"] = _median(rows, "peak_accel")
    out["median_max_tracking_error"] = _median(rows, "max_tracking_error")
    out["median_step_us"] = _median(rows, "step_us_median")
    return out


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The whole summary (JSON-ready): overall, per method, per speed band, per robot, the referee, the
    failing episodes and the goals."""
    def by(key: Callable[[dict[str, Any]], str]) -> dict[str, Any]:
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault(key(r), []).append(r)
        return {name: group_figures(g) for name, g in sorted(groups.items(), key=lambda kv: _order(kv[0]))}

    statuses: dict[str, int] = {}
    for r in rows:
        for status, count in (r.get("statuses") or {}).items():
            statuses[status] = statuses.get(status, 0) + int(count)
    referee = {"max_diff_primitive": max((r.get("referee_diff_primitive") or 0.0 for r in rows), default=0.0),
               "max_diff_box": max((r.get("referee_diff_box") or 0.0 for r in rows), default=0.0),
               "max_diff_box_inside": max((r.get("referee_diff_box_inside") or 0.0 for r in rows), default=0.0),
               "missing_pairs": sum(_n(r, "referee_missing") for r in rows),
               "below_bound": sum(_n(r, "referee_below_bound") for r in rows),
               "disagreeing_episodes": sum(1 for r in rows if referee_disagrees(r)),
               "tolerance": REFEREE_TOLERANCE}
    failing = [{"index": r["index"], "robot": r.get("robot"), "method": r.get("method"), "reasons": failures(r)}
               for r in rows if failures(r)]
    cpu = sum(float(r.get("episode_cpu_s") or 0.0) for r in rows)
    steps = sum(_n(r, "steps") for r in rows)
    timing = {"episode_cpu_s": cpu, "steps_per_cpu_s": steps / cpu if cpu > 0 else None,
              "episodes_per_cpu_s": len(rows) / cpu if cpu > 0 else None}
    return {"overall": group_figures(rows), "methods": by(lambda r: str(r.get("method"))),
            "speed_bands": by(lambda r: speed_band(float(r.get("max_speed") or 0.0))),
            "robots": by(lambda r: str(r.get("robot"))), "statuses": statuses, "referee": referee,
            "steps": steps, "timing": timing, "failing": failing, "goals": goals(rows)}


def _order(name: str) -> tuple[int, str]:
    """Speed bands in speed order, everything else alphabetically."""
    if name == "static":
        return (0, name)
    if name.startswith(">"):
        return (99, name)
    if name[:1].isdigit():
        return (1, f"{float(name.split('–')[0]):08.3f}")
    return (50, name)


def first_breach_kind(row: dict[str, Any]) -> str:
    """The episode's first step below d_s, by the referee's closest pair: "none" (no breach), "fixed" (|n^T J_o| at
    most MOVABLE_THRESHOLD), "slower" (movable, but its fastest retreat Σ|n^T J_o,c| v_max,c is below the
    obstacle's approach speed) or "outrunnable"."""
    first = row.get("first_breach") or {}
    if not _FLAG["breach"](row) or not first:
        return "none"
    if first["normal_rate"] <= MOVABLE_THRESHOLD:
        return "fixed"
    return "outrunnable" if first["retreat_speed"] >= first["approach_speed"] else "slower"


def avoidable_first_breach(row: dict[str, Any]) -> bool:
    """The episode's first breach of d_s was avoidable for its pair alone: the point could outrun the obstacle and,
    from rest within its acceleration limits, reach that speed before the pair's start gap closed
    (``episode.avoidable_from_rest``). False for rows without a breach or without that field."""
    first = row.get("first_breach") or {}
    return first_breach_kind(row) == "outrunnable" and bool(first.get("avoidable_from_rest"))


def avoided_by_a_motion(row: dict[str, Any]) -> bool:
    """A motion within the limits was found that keeps every movable pair beyond d_s until the obstacle of the
    episode's first breach has passed (``avoidability.search_avoiding_motion``, run on the QP episodes whose
    first breach is on a movable point): a witness that the breach was avoidable."""
    return bool((row.get("first_breach") or {}).get("avoiding_motion"))


def goals(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The measurable goals of the never-silently-unsafe issue, each with its count and met (True, False, or None
    when no episode of the campaign is of the kind the goal concerns; "reported" for a figure the issue asks to
    report rather than to bring to zero)."""
    qp = [r for r in rows if r.get("method") in QP_METHODS]
    closed = [r for r in rows if r.get("method") not in QP_METHODS]
    limited = [r for r in closed if r.get("acceleration_limited")]
    paper = [r for r in closed if not r.get("acceleration_limited")]
    lwr_slow_qp = [r for r in qp if r.get("robot") == "lwr" and float(r.get("max_speed") or 0.0) <= GOAL_SPEED]
    items = [
        ("no exception and no NaN/inf", sum(1 for r in rows if _FLAG["exception"](r) or _FLAG["nonfinite"](r)),
         len(rows), "episodes"),
        (f"no ‖q̇‖∞ above {EXTREME_FACTOR:g}× the velocity limit with status ok",
         sum(_n(r, "extreme_ok_steps") for r in rows), sum(_n(r, "steps") for r in rows), "steps"),
        ("no step below d_s with status ok (unprotected points reported)",
         sum(_n(r, "steps_below_ds_ok") for r in rows), sum(_n(r, "steps") for r in rows), "steps"),
        ("wqp/hqp: never standing still while a pair is below d_s", sum(_n(r, "frozen_steps_below_ds") for r in qp),
         sum(_n(r, "steps") for r in qp), "steps"),
        ("closed forms: never standing still below d_s with status ok (still steps: "
         f"{sum(_n(r, 'frozen_steps_below_ds') for r in closed)}, flagged unprotected)",
         sum(frozen_ok_steps(r) for r in closed), sum(_n(r, "steps") for r in closed), "steps"),
        (f"lwr, wqp/hqp, obstacles up to {GOAL_SPEED:g} m/s: no episode below d_s",
         sum(1 for r in lwr_slow_qp if _FLAG["breach"](r)), len(lwr_slow_qp), "episodes"),
        (f"lwr, wqp/hqp, up to {GOAL_SPEED:g} m/s: no first breach on a movable point (‖nᵀJ‖ > "
         f"{MOVABLE_THRESHOLD:g} m/rad)",
         sum(1 for r in lwr_slow_qp if first_breach_kind(r) in ("slower", "outrunnable")), len(lwr_slow_qp),
         "episodes"),
        (f"lwr, wqp/hqp, up to {GOAL_SPEED:g} m/s: no first breach on a point that could outrun the obstacle",
         sum(1 for r in lwr_slow_qp if first_breach_kind(r) == "outrunnable"), len(lwr_slow_qp), "episodes"),
        (f"lwr, wqp/hqp, up to {GOAL_SPEED:g} m/s: no first breach the arm could have avoided from rest (it could "
         "outrun the obstacle and reach that speed within the pair's start gap)",
         sum(1 for r in lwr_slow_qp if avoidable_first_breach(r)), len(lwr_slow_qp), "episodes"),
        (f"lwr, wqp/hqp, up to {GOAL_SPEED:g} m/s: no first breach that a motion within the limits avoids (found "
         "and verified: every movable pair kept beyond d_s until that obstacle has passed)",
         sum(1 for r in lwr_slow_qp if avoided_by_a_motion(r)), len(lwr_slow_qp), "episodes"),
        ("wqp/hqp: no step above the acceleration limit", sum(_n(r, "accel_steps") for r in qp),
         sum(_n(r, "steps") for r in qp), "steps"),
        ("wqp/hqp: no chattering (sign change with a jump above the acceleration limit)",
         sum(_n(r, "chatter_steps") for r in qp), sum(_n(r, "steps") for r in qp), "steps"),
        ("closed forms with --closed-form-limits: no step above the acceleration limit, no chattering",
         sum(_n(r, "accel_steps") + _n(r, "chatter_steps") for r in limited), sum(_n(r, "steps") for r in limited),
         "steps"),
        ("no status failed", sum(_n(r.get("statuses") or {}, "failed") for r in rows),
         sum(_n(r, "steps") for r in rows), "steps"),
    ]
    reported = [
        ("closed forms, the paper's commands (no acceleration limit): steps with a sign change above the limit "
         "(their peak accelerations are in the method table)",
         sum(_n(r, "chatter_steps") for r in paper), sum(_n(r, "steps") for r in paper), "steps"),
    ]
    return ([{"goal": goal, "count": count, "of": total, "unit": unit, "met": None if total == 0 else count == 0}
             for goal, count, total, unit in items]
            + [{"goal": goal, "count": count, "of": total, "unit": unit, "met": "reported" if total else None}
               for goal, count, total, unit in reported])


# -- text ------------------------------------------------------------------------------------------------------
def _verdict(met: bool | str | None) -> str:
    """A goal's cell: met, not met, reported (a figure, not a goal), or n/a when no episode is of its kind."""
    if met == "reported":
        return "reported"
    return "n/a (no such episode)" if met is None else "met" if met else "not met"


def _rate(count: int, total: int) -> str:
    return f"{count} ({100.0 * count / total:.1f} %)" if total else "0"


def _num(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def group_table(groups: dict[str, Any], title: str) -> str:
    """One markdown table: a row per group, a column per flag (count and rate), then medians with units."""
    head = [title, "episodes", *[t for _, t, _ in FLAGS], "median min distance [m]", "median peak accel [rad/s²]",
            "median step [µs]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, g in groups.items():
        cells = [name, str(g["episodes"]), *[_rate(g[key], g["episodes"]) for key, _, _ in FLAGS],
                 _num(g["median_min_distance"], ".4f"), _num(g["median_peak_accel"], ".3g"),
                 _num(g["median_step_us"], ".0f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_report(summary: dict[str, Any], header: str = "", replay: str = "") -> str:
    """The report as markdown: the tables, the referee, the goals and the failing episodes.

    ``replay`` is the command prefix that reruns one episode (the index is appended)."""
    ref = summary["referee"]
    parts = [header] if header else []
    parts += [group_table({"all": summary["overall"]}, "campaign"),
              group_table(summary["methods"], "method"), group_table(summary["speed_bands"], "fastest obstacle"),
              group_table(summary["robots"], "robot"),
              "Statuses over all steps: " + ", ".join(f"{k} {v}" for k, v in sorted(summary["statuses"].items())),
              f"Referee (coal) against the library: largest difference {ref['max_diff_primitive']:.2e} m on primitive "
              f"pairs (tolerance {ref['tolerance']:g} m, {ref['disagreeing_episodes']} disagreeing episodes, "
              f"{ref['missing_pairs']} missing pairs, {ref.get('below_bound', 0)} figures below the referee's "
              f"bound of a farther pair); box pairs {ref['max_diff_box']:.2e} m when apart, "
              f"{ref['max_diff_box_inside']:.2e} m when a shape is inside a box."]
    goal_lines = ["| goal (issue 16) | count | of | met |", "|---|---|---|---|"]
    goal_lines += [f"| {g['goal']} | {g['count']} | {g['of']} {g['unit']} | {_verdict(g['met'])} |"
                   for g in summary["goals"]]
    parts.append("\n".join(goal_lines))
    failing = summary["failing"]
    if failing:
        shown = failing[:20]
        lines = [f"Failing episodes: {len(failing)} (first {len(shown)} shown; replay one with "
                 f"`{replay or 'taskqp campaign ... --replay'} INDEX`):"]
        lines += [f"- {f['index']}: {f['robot']} {f['method']}: {', '.join(f['reasons'])}" for f in shown]
        parts.append("\n".join(lines))
    else:
        parts.append("Failing episodes: none.")
    return "\n\n".join(parts) + "\n"
