"""What every figure shares: the Agg figure and its PNG file, and reading a simulation log with clear errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ..._checks import as_matrix, as_vector
from ...exceptions import InvalidInputError, ShapeError

Array = NDArray[np.float64]

DPI = 120
ERROR_FLOOR = 1e-12
"""Tracking errors below this (m) are drawn at this value on the log axis."""
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def new_figure(size: tuple[float, float]) -> Figure:
    """A matplotlib figure of ``size`` inches on its own Agg canvas (no pyplot, no window)."""
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` (folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path


def log_attr(log: Any, name: str, what: str) -> Any:
    """``log.name``, or an error naming what a log must have."""
    if not hasattr(log, name):
        raise InvalidInputError(f"{what}: the log has no attribute {name!r} (expected a taskqp.sim.SimLog-like "
                                "object with t, q, qdot, ee_position, ee_target, tracking_error, min_distance, "
                                "obstacle_positions)")
    return getattr(log, name)


def log_times(log: Any, what: str) -> Array:
    """The log's time stamps (T,) s, at least one."""
    t = as_vector(log_attr(log, "t", what), None, f"{what}: log.t")
    if t.shape[0] == 0:
        raise InvalidInputError(f"{what}: the log is empty (log.t has no sample)")
    return t


def log_series(log: Any, name: str, T: int, what: str, finite: bool = True) -> Array:
    """A (T,) series of the log; inf (no obstacle) becomes NaN so that it is not drawn."""
    value = np.asarray(log_attr(log, name, what), dtype=float)
    if value.shape != (T,):
        raise ShapeError(f"{what}: log.{name}", (T,), value.shape)
    if finite:
        value = np.where(np.isfinite(value), value, np.nan)
    return value


def log_table(log: Any, name: str, T: int, cols: int | None, what: str) -> Array:
    """A (T, cols) table of the log (``cols`` None: any width)."""
    return as_matrix(log_attr(log, name, what), (T, cols), f"{what}: log.{name}")


def plane_axes(plane: str) -> tuple[int, int]:
    """The two world axes (indices into x, y, z) of ``plane`` (``"xy"``, ``"xz"`` or ``"yz"``)."""
    if plane not in PLANES:
        raise InvalidInputError(f"plane: expected one of {sorted(PLANES)}, received {plane!r}")
    return PLANES[plane]


def log_label(log: Any) -> str:
    """"scenario — method" of the log, for titles."""
    scenario = getattr(log, "scenario", "") or ""
    method = getattr(log, "method", "") or ""
    return " — ".join(str(s) for s in (scenario, method) if s) or "simulation"


def mark_halted(ax: Axes, t: Array, log: Any) -> bool:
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
