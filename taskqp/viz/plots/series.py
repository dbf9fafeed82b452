"""Time series of simulation logs: the paper's three panels (Fig. 3, 5, 9, 11) and several methods overlaid."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..._checks import positive
from ...exceptions import InvalidInputError
from ._common import ERROR_FLOOR, log_label, log_series, log_table, log_times, mark_halted, new_figure, save_png


def three_panel_figure(log: Any, d_m: float | None = None, d_s: float | None = None,
                       title: str | None = None) -> Figure:
    """The paper's three panels over one time axis (s): distance to the nearest link (m) with ``d_m``/``d_s``,
    joint velocities (rad/s), end-effector tracking error (m, log axis)."""
    what = "three_panel_figure"
    t = log_times(log, what)
    T = t.shape[0]
    distance = log_series(log, "min_distance", T, what)
    qdot = log_table(log, "qdot", T, None, what)
    error = log_series(log, "tracking_error", T, what)

    fig = new_figure((8.0, 8.0))
    ax_d, ax_v, ax_e = fig.subplots(3, 1, sharex=True)
    halted = mark_halted(ax_d, t, log)
    mark_halted(ax_v, t, log)
    mark_halted(ax_e, t, log)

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
    fig.suptitle(title or log_label(log))
    return fig


def plot_three_panel(log: Any, path: str | Path, d_m: float | None = None, d_s: float | None = None,
                     title: str | None = None) -> Path:
    """Write :func:`three_panel_figure` as PNG to ``path``; returns the path."""
    return save_png(three_panel_figure(log, d_m, d_s, title), path)


def method_comparison_figure(logs: Mapping[str, Any], d_m: float | None = None, title: str | None = None) -> Figure:
    """Minimum distance (m) and tracking error (m, log axis) over time (s) of several methods, one line each."""
    what = "method_comparison_figure"
    if not isinstance(logs, Mapping) or not logs:
        raise InvalidInputError(f"{what}: expected a non-empty dict {{method name: log}}")
    fig = new_figure((8.0, 6.5))
    ax_d, ax_e = fig.subplots(2, 1, sharex=True)
    for k, (name, log) in enumerate(logs.items()):
        t = log_times(log, f"{what}[{name!r}]")
        color = f"C{k % 10}"
        ax_d.plot(t, log_series(log, "min_distance", t.shape[0], what), color=color, lw=1.4, label=str(name))
        error = log_series(log, "tracking_error", t.shape[0], what)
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
    return save_png(method_comparison_figure(logs, d_m, title), path)

