"""The PWDLS task mapping ``A = J_E J_E#`` (42) drawn per control point: the paper's Fig. 14."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ..._checks import as_matrix, positive
from ...exceptions import InvalidInputError, ShapeError
from ...robot import Robot
from ...solvers.closed_form import task_mapping
from ...state import State
from ._common import Array, new_figure, plane_axes, save_png
from .arm import draw_arm

ControlPoint = str | Callable[[State], tuple[ArrayLike, ArrayLike]]
"""A control point: a frame name, or a callable ``state -> (point (m), jacobian)``."""


def paper_priority_sets(a: float = 5.0) -> list[list[float]]:
    """The priority factor sets of Fig. 14: [1, 1, 1], [1, a, a²], [a, 1, a²], [a, a², 1]."""
    a = positive(a, "a")
    return [[1.0, 1.0, 1.0], [1.0, a, a * a], [a, 1.0, a * a], [a, a * a, 1.0]]


def _control_points(state: State, control_points: Sequence[ControlPoint], plane: str) -> tuple[Array, list[Array]]:
    """Positions (k x 2, m) and 2 x nv Jacobians of the control points, in ``plane``."""
    rows = list(plane_axes(plane))
    if len(control_points) == 0:
        raise InvalidInputError("control_points: at least one control point (frame name or callable) is needed")
    points, jacobians = [], []
    for k, cp in enumerate(control_points):
        point: ArrayLike
        jacobian: ArrayLike
        if isinstance(cp, str):
            point, jacobian = state.frame_position(cp), state.frame_jacobian(cp)[:3]
        elif callable(cp):
            point, jacobian = cp(state)
        else:
            raise InvalidInputError(f"control_points[{k}]: expected a frame name or a callable state -> "
                                    f"(point, jacobian), received {type(cp).__name__}")
        p = np.asarray(point, dtype=float)
        J = np.asarray(jacobian, dtype=float)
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
    i, j = plane_axes(plane)
    base = np.asarray(state.data.oMi[1].translation)[[i, j]]
    xd = _default_desired(points, base) if desired is None else as_matrix(desired, (k, 2), "desired")

    n = len(sets)
    cols = 2 if n == 4 else min(n, 3)
    rows = int(np.ceil(n / cols))
    fig = new_figure((5.0 * cols, 4.6 * rows))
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
    return save_png(priority_ellipses_figure(robot, q, control_points, priority_sets, a, damping, desired, scale, plane,
                                          title), path)
