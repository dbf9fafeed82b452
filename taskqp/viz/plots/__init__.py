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

from ._common import DPI, ERROR_FLOOR, PLANES
from .arm import arm_motion_figure, draw_arm, plot_arm_motion
from .priorities import (
    ControlPoint,
    paper_priority_sets,
    plot_priority_ellipses,
    priority_ellipses_figure,
    priority_mappings,
)
from .series import method_comparison_figure, plot_method_comparison, plot_three_panel, three_panel_figure

__all__ = [
    "DPI",
    "ERROR_FLOOR",
    "PLANES",
    "ControlPoint",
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
