"""Replaying one episode: rerun it in this process and write its Meshcat animation and three-panel figure.

The episode is redrawn from the campaign's seed and its index (the same options give the same episode), run
with a per-step trace, and written as ``<out>/campaign_<seed>_<index>.html`` (standalone meshcat animation)
and ``<out>/campaign_<seed>_<index>_three_panel.png`` (the paper's panels: nearest distance with d_m and d_s,
joint velocities, tool tracking error).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import taskqp as tq

from .config import CampaignConfig
from .draw import build_obstacle, draw_episode
from .episode import robot_for, run_episode


def replay_episode(config: CampaignConfig, seed: int, index: int, out: Path) -> tuple[dict[str, Any], list[Path]]:
    """Rerun episode ``index``; returns its results row and the files written (HTML, PNG)."""
    from ..viz import plots, record_animation

    row, trace = run_episode(config, seed, index, trace=True)
    if trace is None:  # pragma: no cover - run_episode returns a trace when asked for one
        raise tq.TaskqpError(f"replay: episode {index} returned no trace")
    log = trace.arrays()
    robot = robot_for(row["robot"])
    spec = draw_episode(config, seed, index, robot)
    scene = tq.Scene([build_obstacle(o) for o in spec.obstacles])
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"campaign_{seed}_{index}"
    written = []
    if len(log.t):
        written.append(record_animation(robot, log.t, np.asarray(log.q), scene=scene,
                                        obstacle_positions=log.obstacle_positions, targets=np.asarray(log.ee_target),
                                        path=stem.with_suffix(".html")))
        title = (f"campaign seed {seed}, episode {index}: {row['robot']} / {row['method']}, "
                 f"fastest obstacle {row['max_speed']:.2f} m/s, dt {row['dt'] * 1e3:.1f} ms")
        written.append(plots.plot_three_panel(log, f"{stem}_three_panel.png", d_m=config.d_m, d_s=config.d_s,
                                              title=title))
    return row, written
