"""Static figures (PNG) of simulation logs, in the style of the paper's figures.

- :func:`plot_three_panel`: distance to the nearest link, joint velocities, tracking error (Fig. 3, 5, 9, 11).
- :func:`plot_arm_motion`: the arm at evenly spaced instants with the obstacles and the line (Fig. 2, 4, 8, 10).
- :func:`plot_method_comparison`: minimum distance and tracking error of several methods overlaid.
- :func:`plot_priority_ellipses`: the PWDLS task mapping ``A = J_E J_E#`` (42) drawn per control point (Fig. 14).

Each ``plot_*`` function builds the figure with the matching ``*_figure`` function, writes it as PNG and returns
the path; the ``*_figure`` functions return the matplotlib ``Figure`` (for inspection or further drawing).
Figures are made with ``matplotlib.figure.Figure`` and the Agg canvas: no pyplot, no window, no global state.

A *log* is any object with the attributes of ``taskqp.sim.SimLog`` that a figure needs: ``t`` (T,) s, ``q``
(T, nq), ``qdot`` (T, nv) rad/s, ``ee_position``/``ee_target`` (T, 3) m, ``tracking_error`` (T,) m,
``min_distance`` (T,) m, ``obstacle_positions`` {name: (T, 3) m}, and optionally ``halted`` (T,) bool,
``method``, ``scenario`` and ``joint_names``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from numpy.typing import ArrayLike, NDArray

from .._checks import as_matrix, as_vector, positive
from ..exceptions import InvalidInputError, ShapeError
from ..robot import Robot
from ..scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere
from ..solvers.closed_form import task_mapping
from ..state import State

Array = NDArray[np.float64]
ControlPoint = str | Callable[[State], tuple[ArrayLike, ArrayLike]]

__all__ = [
    "arm_motion_figure",
    "draw_arm",
    "method_comparison_figure",
    "paper_priority_sets",
    "plot_arm_motion",
    "plot_method_comparison",
    "plot_priority_ellipses",
    "plot_three_panel",
    "priority_ellipses_figure",
    "priority_mappings",
    "three_panel_figure",
]

DPI = 120
ERROR_FLOOR = 1e-12
"""Tracking errors below this (m) are drawn at this value on the log axis."""
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


# --------------------------------------------------------------------------- helpers
def _new_figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path


def _attr(log: Any, name: str, what: str) -> Any:
    if not hasattr(log, name):
        raise InvalidInputError(f"{what}: the log has no attribute {name!r} (expected a taskqp.sim.SimLog-like "
                                "object with t, q, qdot, ee_position, ee_target, tracking_error, min_distance, "
                                "obstacle_positions)")
    return getattr(log, name)


def _times(log: Any, what: str) -> Array:
    t = as_vector(_attr(log, "t", what), None, f"{what}: log.t")
    if t.shape[0] == 0:
        raise InvalidInputError(f"{what}: the log is empty (log.t has no sample)")
    return t


def _series(log: Any, name: str, T: int, what: str, finite: bool = True) -> Array:
    """A (T,) series of the log; inf (no obstacle) becomes NaN so that it is not drawn."""
    value = np.asarray(_attr(log, name, what), dtype=float)
    if value.shape != (T,):
        raise ShapeError(f"{what}: log.{name}", (T,), value.shape)
    if finite:
        value = np.where(np.isfinite(value), value, np.nan)
    return value


def _table(log: Any, name: str, T: int, cols: int | None, what: str) -> Array:
    return as_matrix(_attr(log, name, what), (T, cols), f"{what}: log.{name}")


def _plane(plane: str) -> tuple[int, int]:
    if plane not in PLANES:
        raise InvalidInputError(f"plane: expected one of {sorted(PLANES)}, received {plane!r}")
    return PLANES[plane]


def _label(log: Any) -> str:
    scenario = getattr(log, "scenario", "") or ""
    method = getattr(log, "method", "") or ""
    return " — ".join(str(s) for s in (scenario, method) if s) or "simulation"


def _mark_halted(ax: Axes, t: Array, log: Any) -> bool:
    """Shade the intervals where the log says the robot was halted; True when there were any."""
    halted = getattr(log, "halted", None)
    if halted is None:
        return False
    h = np.asarray(halted, dtype=bool).reshape(-1)
    if h.shape != t.shape or not h.any():
        return False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], h.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[start], t[min(stop, t.shape[0] - 1)], color="0.85", zorder=0, lw=0)
    return True


def _arm_segments(state: State) -> list[tuple[Array, Array]]:
    """(start, end) world points (m) of every link drawn joint to joint, plus each tool frame from its joint."""
    model, data = state.model, state.data
    segments = [(np.array(data.oMi[model.parents[j]].translation), np.array(data.oMi[j].translation))
                for j in range(1, model.njoints)]
    for frame in state.robot.end_effectors:
        fid = state.robot.frame_id(frame)
        joint = model.frames[fid].parentJoint
        segments.append((np.array(data.oMi[joint].translation), np.array(data.oMf[fid].translation)))
    return [(a, b) for a, b in segments if np.linalg.norm(b - a) > 1e-12]


def draw_arm(ax: Axes, state: State, plane: str = "xy", color: Any = "0.3", lw: float = 4.0, alpha: float = 1.0,
             joints: bool = True, label: str | None = None, zorder: float = 2.0) -> None:
    """Draw the arm of ``state`` projected on ``plane``: links as thick lines joint to joint, joints as dots."""
    i, j = _plane(plane)
    for k, (a, b) in enumerate(_arm_segments(state)):
        ax.plot([a[i], b[i]], [a[j], b[j]], color=color, lw=lw, alpha=alpha, solid_capstyle="round",
                zorder=zorder, label=label if k == 0 else None)
        if joints:
            ax.plot([a[i]], [a[j]], "o", color="white", mec=color, ms=lw * 0.9, mew=1.0, alpha=alpha,
                    zorder=zorder + 0.1)


def _convex_hull(points: Array) -> Array:
    """Convex hull (counter-clockwise) of 2-D points, monotone chain."""
    pts = sorted(set(map(tuple, np.round(points, 12))))
    if len(pts) <= 2:
        return np.array(pts)

    def half(seq: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def _draw_obstacle(ax: Axes, obstacle: Obstacle, center: Array, plane: str, style: dict[str, Any]) -> None:
    """Draw ``obstacle`` at world position ``center`` (m) projected on ``plane``."""
    i, j = _plane(plane)
    offset = center - np.asarray(obstacle.position)
    if isinstance(obstacle, Sphere):
        ax.add_patch(Circle((center[i], center[j]), obstacle.radius, **style))
    elif isinstance(obstacle, Capsule):
        a, b = (np.asarray(p) + offset for p in obstacle.endpoints())
        r = obstacle.radius
        angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        ring = r * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        hull = _convex_hull(np.vstack([ring + [a[i], a[j]], ring + [b[i], b[j]]]))
        ax.add_patch(Polygon(hull, closed=True, **style))
    elif isinstance(obstacle, Box):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        corners = center + (signs * (obstacle.size / 2.0)) @ obstacle.rotation.T
        ax.add_patch(Polygon(_convex_hull(corners[:, [i, j]]), closed=True, **style))
    elif isinstance(obstacle, PointCloud):
        pts = np.asarray(obstacle.points) + offset
        ax.scatter(pts[:, i], pts[:, j], s=4, color=style.get("ec", "C3"), alpha=0.6)
    else:  # unknown kind: a marker at its position
        ax.plot([center[i]], [center[j]], "x", color=style.get("ec", "C3"))


def _obstacles(scene_obstacles: Scene | Iterable[Obstacle] | Obstacle | None) -> list[Obstacle]:
    if scene_obstacles is None:
        return []
    if isinstance(scene_obstacles, Obstacle):
        return [scene_obstacles]
    items = list(scene_obstacles)
    for k, item in enumerate(items):
        if not isinstance(item, Obstacle):
            raise InvalidInputError(f"scene_obstacles[{k}]: expected a taskqp obstacle (Sphere, Capsule, Box, "
                                    f"PointCloud), received {type(item).__name__}")
    return items


def _line_points(line: Any) -> tuple[Array, Array] | None:
    """(P1, P2) from a LineTrajectory-like object (``p1``, ``p2``) or a pair of points (m)."""
    if line is None:
        return None
    if hasattr(line, "p1") and hasattr(line, "p2"):
        return as_vector(line.p1, 3, "line.p1"), as_vector(line.p2, 3, "line.p2")
    try:
        p1, p2 = line
    except (TypeError, ValueError):
        raise InvalidInputError("line: expected a LineTrajectory or a pair of points (P1, P2)") from None
    return as_vector(p1, 3, "line P1"), as_vector(p2, 3, "line P2")


# --------------------------------------------------------------------------- three-panel figure
def three_panel_figure(log: Any, d_m: float | None = None, d_s: float | None = None,
                       title: str | None = None) -> Figure:
    """The paper's three panels over one time axis (s): distance to the nearest link (m) with ``d_m``/``d_s``,
    joint velocities (rad/s), end-effector tracking error (m, log axis)."""
    what = "three_panel_figure"
    t = _times(log, what)
    T = t.shape[0]
    distance = _series(log, "min_distance", T, what)
    qdot = _table(log, "qdot", T, None, what)
    error = _series(log, "tracking_error", T, what)

    fig = _new_figure((8.0, 8.0))
    ax_d, ax_v, ax_e = fig.subplots(3, 1, sharex=True)
    halted = _mark_halted(ax_d, t, log)
    _mark_halted(ax_v, t, log)
    _mark_halted(ax_e, t, log)

    ax_d.plot(t, distance, color="C0", lw=1.6, label="nearest link")
    if d_m is not None:
        ax_d.axhline(positive(d_m, "d_m"), color="C3", ls="--", lw=1.2, label=f"d_m = {d_m:g} m")
    if d_s is not None:
        ax_d.axhline(positive(d_s, "d_s"), color="C1", ls=":", lw=1.2, label=f"d_s = {d_s:g} m")
    if halted:
        ax_d.axvspan(np.nan, np.nan, color="0.85", label="halted")
    ax_d.set_ylabel("distance to obstacle [m]")
    ax_d.set_title("distance between the obstacle and the nearest link")
    ax_d.legend(loc="best", fontsize="small")

    names = getattr(log, "joint_names", None)
    if names is None or len(names) != qdot.shape[1]:
        names = [f"joint {k + 1}" for k in range(qdot.shape[1])]
    for k in range(qdot.shape[1]):
        ax_v.plot(t, qdot[:, k], lw=1.2, label=str(names[k]))
    ax_v.set_ylabel("joint velocity [rad/s]")
    ax_v.set_title("joint velocities")
    ax_v.legend(loc="upper right", fontsize="x-small", ncol=min(qdot.shape[1], 4))

    ax_e.semilogy(t, np.maximum(np.nan_to_num(error, nan=ERROR_FLOOR), ERROR_FLOOR), color="C2", lw=1.4,
                  label="‖x_d − x‖")
    ax_e.set_ylabel("tracking error [m]")
    ax_e.set_xlabel("time [s]")
    ax_e.set_title("end-effector tracking error")
    ax_e.legend(loc="best", fontsize="small")
    ax_e.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    for ax in (ax_d, ax_v, ax_e):
        ax.grid(True, alpha=0.3)
    fig.suptitle(title or _label(log))
    return fig


def plot_three_panel(log: Any, path: str | Path, d_m: float | None = None, d_s: float | None = None,
                     title: str | None = None) -> Path:
    """Write :func:`three_panel_figure` as PNG to ``path``; returns the path."""
    return _save(three_panel_figure(log, d_m, d_s, title), path)


# --------------------------------------------------------------------------- arm motion
def arm_motion_figure(robot: Robot, log: Any, scene_obstacles: Scene | Iterable[Obstacle] | Obstacle | None = None,
                      line: Any = None, snapshots: int = 12, plane: str = "xy", title: str | None = None) -> Figure:
    """The arm at ``snapshots`` evenly spaced instants, light (start) to dark (end), projected on ``plane``.

    Obstacles are drawn at their first and (when they moved) last logged positions with their track dotted
    between, the desired line ``line`` (a LineTrajectory or (P1, P2); the logged target path when None) dashed,
    the tool trace solid; the legend names only what is drawn. Axes in m.
    """
    what = "arm_motion_figure"
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"{what}: expected a taskqp Robot, received {type(robot).__name__}")
    if int(snapshots) < 1:
        raise InvalidInputError(f"{what}: snapshots must be >= 1, received {snapshots}")
    i, j = _plane(plane)
    t = _times(log, what)
    T = t.shape[0]
    q = _table(log, "q", T, robot.nq, what)
    ee = _table(log, "ee_position", T, 3, what)
    positions = getattr(log, "obstacle_positions", None) or {}

    fig = _new_figure((8.0, 7.0))
    ax = fig.add_subplot()
    cmap = colormaps["Blues"]
    shade = Normalize(vmin=-0.35 * max(t[-1] - t[0], 1e-9) + t[0], vmax=t[-1] if t[-1] > t[0] else t[0] + 1e-9)
    state = State(robot, q[0])
    for k in np.unique(np.linspace(0, T - 1, int(snapshots)).round().astype(int)):
        state.update(q[k])
        draw_arm(ax, state, plane, color=cmap(shade(t[k])), lw=4.0, zorder=2.0 + k / T)

    for obstacle in _obstacles(scene_obstacles):
        track = positions.get(obstacle.name)
        track = (np.asarray(obstacle.position)[None] if track is None
                 else as_matrix(track, (None, 3), f"{what}: log.obstacle_positions[{obstacle.name!r}]"))
        _draw_obstacle(ax, obstacle, track[0], plane, {"fc": (0.85, 0.2, 0.2, 0.25), "ec": "C3", "lw": 1.5})
        if track.shape[0] > 1 and np.linalg.norm(track[-1] - track[0]) > 1e-9:
            _draw_obstacle(ax, obstacle, track[-1], plane, {"fc": "none", "ec": "C3", "lw": 1.5, "ls": "--"})
            ax.plot(track[:, i], track[:, j], color="C3", lw=1.0, ls=":")
        ax.annotate(obstacle.name, (track[0][i], track[0][j]), ha="center", va="center", fontsize="small",
                    color="C3")

    points = _line_points(line)
    path_label = None
    if points is not None:
        path_label = "desired path P1 → P2"
        p1, p2 = points
        ax.plot([p1[i], p2[i]], [p1[j], p2[j]], "k--", lw=1.3, zorder=5)
        for p, name in ((p1, "P1"), (p2, "P2")):
            ax.plot([p[i]], [p[j]], "ko", ms=4, zorder=5)
            ax.annotate(name, (p[i], p[j]), textcoords="offset points", xytext=(5, 5), fontsize="small")
    elif getattr(log, "ee_target", None) is not None:
        target = _table(log, "ee_target", T, 3, what)
        ax.plot(target[:, i], target[:, j], "k--", lw=1.3, zorder=5)
        path_label = "target path"
    ax.plot(ee[:, i], ee[:, j], color="C1", lw=1.5, zorder=6)

    handles = [Line2D([], [], color=cmap(0.8), lw=4, label="arm (light → dark over time)")]
    if path_label is not None:
        handles.append(Line2D([], [], color="k", ls="--", lw=1.3, label=path_label))
    handles.append(Line2D([], [], color="C1", lw=1.5, label="tool trace"))
    if _obstacles(scene_obstacles):
        handles.append(Line2D([], [], color="C3", marker="o", ls="none", mfc=(0.85, 0.2, 0.2, 0.25), ms=10,
                              label="obstacle (dashed: final position)"))
    ax.legend(handles=handles, loc="best", fontsize="small")
    fig.colorbar(ScalarMappable(norm=Normalize(t[0], t[-1] if t[-1] > t[0] else t[0] + 1e-9), cmap=cmap),
                 ax=ax, label="time [s]", shrink=0.8)
    axis = "xyz"
    ax.set_xlabel(f"{axis[i]} [m]")
    ax.set_ylabel(f"{axis[j]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.autoscale_view()
    ax.set_title(title or f"{_label(log)}: arm motion ({plane} plane)")
    return fig


def plot_arm_motion(robot: Robot, log: Any, scene_obstacles: Scene | Iterable[Obstacle] | Obstacle | None,
                    path: str | Path, line: Any = None, snapshots: int = 12, plane: str = "xy",
                    title: str | None = None) -> Path:
    """Write :func:`arm_motion_figure` as PNG to ``path``; returns the path."""
    return _save(arm_motion_figure(robot, log, scene_obstacles, line, snapshots, plane, title), path)


# --------------------------------------------------------------------------- method comparison
def method_comparison_figure(logs: Mapping[str, Any], d_m: float | None = None, title: str | None = None) -> Figure:
    """Minimum distance (m) and tracking error (m, log axis) over time (s) of several methods, one line each."""
    what = "method_comparison_figure"
    if not isinstance(logs, Mapping) or not logs:
        raise InvalidInputError(f"{what}: expected a non-empty dict {{method name: log}}")
    fig = _new_figure((8.0, 6.5))
    ax_d, ax_e = fig.subplots(2, 1, sharex=True)
    for k, (name, log) in enumerate(logs.items()):
        t = _times(log, f"{what}[{name!r}]")
        color = f"C{k % 10}"
        ax_d.plot(t, _series(log, "min_distance", t.shape[0], what), color=color, lw=1.4, label=str(name))
        error = _series(log, "tracking_error", t.shape[0], what)
        ax_e.semilogy(t, np.maximum(np.nan_to_num(error, nan=ERROR_FLOOR), ERROR_FLOOR), color=color, lw=1.4,
                      label=str(name))
    if d_m is not None:
        ax_d.axhline(positive(d_m, "d_m"), color="k", ls="--", lw=1.0, label=f"d_m = {d_m:g} m")
    ax_d.set_ylabel("minimum distance [m]")
    ax_d.set_title("distance between the obstacle and the nearest link")
    ax_d.legend(loc="best", fontsize="small", ncol=2)
    ax_e.set_ylabel("tracking error [m]")
    ax_e.set_xlabel("time [s]")
    ax_e.set_title("end-effector tracking error")
    ax_e.legend(loc="best", fontsize="small", ncol=2)
    for ax in (ax_d, ax_e):
        ax.grid(True, alpha=0.3)
    scenario = getattr(next(iter(logs.values())), "scenario", "") or ""
    fig.suptitle(title or (f"{scenario}: method comparison" if scenario else "method comparison"))
    return fig


def plot_method_comparison(logs: Mapping[str, Any], path: str | Path, d_m: float | None = None,
                           title: str | None = None) -> Path:
    """Write :func:`method_comparison_figure` as PNG to ``path``; returns the path."""
    return _save(method_comparison_figure(logs, d_m, title), path)


# --------------------------------------------------------------------------- priority ellipses (Fig. 14)
def paper_priority_sets(a: float = 5.0) -> list[list[float]]:
    """The priority factor sets of Fig. 14: [1, 1, 1], [1, a, a²], [a, 1, a²], [a, a², 1]."""
    a = positive(a, "a")
    return [[1.0, 1.0, 1.0], [1.0, a, a * a], [a, 1.0, a * a], [a, a * a, 1.0]]


def _control_points(state: State, control_points: Sequence[ControlPoint], plane: str) -> tuple[Array, list[Array]]:
    """Positions (k x 2, m) and 2 x nv Jacobians of the control points, in ``plane``."""
    rows = list(_plane(plane))
    if len(control_points) == 0:
        raise InvalidInputError("control_points: at least one control point (frame name or callable) is needed")
    points, jacobians = [], []
    for k, cp in enumerate(control_points):
        if isinstance(cp, str):
            p, J = state.frame_position(cp), state.frame_jacobian(cp)[:3]
        elif callable(cp):
            p, J = cp(state)
        else:
            raise InvalidInputError(f"control_points[{k}]: expected a frame name or a callable state -> "
                                    f"(point, jacobian), received {type(cp).__name__}")
        p = np.asarray(p, dtype=float)
        J = np.asarray(J, dtype=float)
        if p.shape == (3,) and J.shape == (3, state.robot.nv):
            p, J = p[rows], J[rows]
        if p.shape != (2,) or J.shape != (2, state.robot.nv):
            raise ShapeError(f"control_points[{k}] (point, jacobian)", f"((2,) or (3,), (2 or 3, {state.robot.nv}))",
                             (p.shape, J.shape))
        points.append(p)
        jacobians.append(J)
    return np.array(points), jacobians


def priority_mappings(robot: Robot, q: ArrayLike, control_points: Sequence[ControlPoint],
                      priority_sets: Sequence[Sequence[float]] | None = None, a: float = 5.0, damping: float = 1e-8,
                      plane: str = "xy") -> list[Array]:
    """``A = J_E J_E#`` (42) for each priority set (PWDLS, ``task_mapping``), from 2-D control-point tasks.

    ``control_points``: frame names (their position in ``plane``) or callables ``state -> (point, jacobian)``
    with a (2,) or (3,) point (m) and a (2, nv) or (3, nv) Jacobian. ``priority_sets`` defaults to
    :func:`paper_priority_sets` ``(a)``.
    """
    state = State(robot, robot.check_q(q))
    _, jacobians = _control_points(state, control_points, plane)
    sets = paper_priority_sets(a) if priority_sets is None else priority_sets
    return [task_mapping(jacobians, p, damping)[0] for p in sets]


def _default_desired(points: Array, base: Array) -> Array:
    """Unit task velocities normal to the arm at each control point (the avoidance direction of Fig. 14)."""
    previous = np.vstack([base[None], points[:-1]])
    d = points - previous
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1)
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    return np.where(norm > 1e-12, normal / np.maximum(norm, 1e-12), [0.0, 1.0])


def priority_ellipses_figure(robot: Robot, q: ArrayLike, control_points: Sequence[ControlPoint],
                             priority_sets: Sequence[Sequence[float]] | None = None, a: float = 5.0,
                             damping: float = 1e-8, desired: ArrayLike | None = None, scale: float = 0.15,
                             plane: str = "xy", title: str | None = None) -> Figure:
    """Fig. 14: per priority set, the arm at ``q`` and at every control point i the unit circle (red) and its
    image through ``A_ii`` (blue), the desired task velocity ẋ_i (red arrow) and the achieved (A ẋ)_i (blue).

    Circles and arrows are drawn ``scale`` m per unit of task velocity. ``desired`` (k x 2) defaults to unit
    vectors normal to the arm at each control point.
    """
    scale = positive(scale, "scale")
    sets = paper_priority_sets(a) if priority_sets is None else [list(map(float, p)) for p in priority_sets]
    if not sets:
        raise InvalidInputError("priority_sets: at least one set of priority factors is needed")
    state = State(robot, robot.check_q(q))
    points, jacobians = _control_points(state, control_points, plane)
    k = points.shape[0]
    i, j = _plane(plane)
    base = np.asarray(state.data.oMi[1].translation)[[i, j]]
    xd = _default_desired(points, base) if desired is None else as_matrix(desired, (k, 2), "desired")

    n = len(sets)
    cols = 2 if n == 4 else min(n, 3)
    rows = int(np.ceil(n / cols))
    fig = _new_figure((5.0 * cols, 4.6 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    theta = np.linspace(0.0, 2.0 * np.pi, 121)
    circle = np.stack([np.cos(theta), np.sin(theta)])
    axis = "xyz"
    for s, (ax, p) in enumerate(zip(axes, sets, strict=False)):
        A, blocks = task_mapping(jacobians, p, damping)
        xa = (A @ xd.reshape(-1)).reshape(k, 2)
        draw_arm(ax, state, plane, color="0.55", lw=5.0)
        for c in range(k):
            center = points[c]
            ring = center[:, None] + scale * circle
            image = center[:, None] + scale * (blocks[c][c] @ circle)
            ax.plot(*ring, color="C3", lw=1.2, label="unit circle" if c == 0 else None)
            ax.plot(*image, color="C0", lw=1.6, label="A_ii · unit circle" if c == 0 else None)
            ax.quiver(*center, *(scale * xd[c]), color="C3", angles="xy", scale_units="xy", scale=1.0, width=0.006,
                      label="desired ẋ_i" if c == 0 else None, zorder=4)
            ax.quiver(*center, *(scale * xa[c]), color="C0", angles="xy", scale_units="xy", scale=1.0, width=0.006,
                      label="achieved (A ẋ)_i" if c == 0 else None, zorder=4)
            ax.annotate(str(c + 1), center, textcoords="offset points", xytext=(-12, -12), fontsize="small")
        letter = "abcdefghijklmnopqrstuvwxyz"[s % 26]
        ax.set_title(f"({letter}) p = [{', '.join(f'{v:g}' for v in p)}]")
        ax.set_xlabel(f"{axis[i]} [m]")
        ax.set_ylabel(f"{axis[j]} [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if s == 0:
            ax.legend(loc="best", fontsize="x-small", title=f"1 unit of task velocity = {scale:g} m",
                      title_fontsize="x-small")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(title or f"PWDLS task mapping A = J_E J_E# (42), a = {a:g}, λ = {damping:g}")
    return fig


def plot_priority_ellipses(robot: Robot, q: ArrayLike, control_points: Sequence[ControlPoint],
                           priority_sets: Sequence[Sequence[float]] | None, path: str | Path, a: float = 5.0,
                           damping: float = 1e-8, desired: ArrayLike | None = None, scale: float = 0.15,
                           plane: str = "xy", title: str | None = None) -> Path:
    """Write :func:`priority_ellipses_figure` as PNG to ``path``; returns the path."""
    return _save(priority_ellipses_figure(robot, q, control_points, priority_sets, a, damping, desired, scale, plane,
                                          title), path)
