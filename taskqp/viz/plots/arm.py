"""The arm drawn in a plane with its obstacles and path: the paper's motion figures (Fig. 2, 4, 8, 10)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from ..._checks import as_matrix, as_vector
from ...exceptions import InvalidInputError
from ...robot import Robot
from ...scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere
from ...state import State
from ._common import Array, log_label, log_table, log_times, new_figure, plane_axes, save_png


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
    i, j = plane_axes(plane)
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
    i, j = plane_axes(plane)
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
    i, j = plane_axes(plane)
    t = log_times(log, what)
    T = t.shape[0]
    q = log_table(log, "q", T, robot.nq, what)
    ee = log_table(log, "ee_position", T, 3, what)
    positions = getattr(log, "obstacle_positions", None) or {}

    fig = new_figure((8.0, 7.0))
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
        target = log_table(log, "ee_target", T, 3, what)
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
    ax.set_title(title or f"{log_label(log)}: arm motion ({plane} plane)")
    return fig


def plot_arm_motion(robot: Robot, log: Any, scene_obstacles: Scene | Iterable[Obstacle] | Obstacle | None,
                    path: str | Path, line: Any = None, snapshots: int = 12, plane: str = "xy",
                    title: str | None = None) -> Path:
    """Write :func:`arm_motion_figure` as PNG to ``path``; returns the path."""
    return save_png(arm_motion_figure(robot, log, scene_obstacles, line, snapshots, plane, title), path)

