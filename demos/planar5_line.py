"""Fig. 2-5: a planar 5-DOF arm draws a straight line past a 0.2 m obstacle; EX vs AP vs the tool task alone.

The control loop is written out: a State (kinematics and distances once per step), a PositionTask that follows a
LineTrajectory, an AvoidanceTask (one 1-D task per critical point, eq. 14-18) and one ``tq.solve`` per step with
the stack ``[ee, avoid]`` (first = highest priority: the avoidance acts in the null space of the tool task).
"ex" is the exact null-space solution (17-20), "ap" the approximate one (22-23), "dls" the baseline without
avoidance. The scenario's numbers (P1, P2, obstacle, d_m, gain, dt) come from ``get_scenario("planar5-line")``.

    python demos/planar5_line.py [--duration 1.0] [--out out/planar5_line]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import taskqp as tq
from taskqp.scenarios import get_scenario
from taskqp.trajectories import LineTrajectory
from taskqp.viz import plots


def run(sc, method: str, duration: float) -> SimpleNamespace:
    robot = tq.load_robot(sc.robot)
    scene = tq.Scene([tq.Sphere(o.radius, o.position, name=o.name) for o in sc.obstacles])
    ee = tq.PositionTask("ee", gain=sc.gain, axes=sc.axes, max_feedback=sc.max_feedback)  # x and y only
    avoid = tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o)
    stack = [ee] if method == "dls" else [ee, avoid]
    line = LineTrajectory(sc.p1, sc.p2, v_max=sc.v_max, a_max=sc.a_max, t0=sc.t_start)  # trapezoidal profile
    q = sc.start_configuration(robot)  # the tool at P1
    state = tq.State(robot, q, scene)
    rows = {k: [] for k in ("t", "q", "qdot", "ee_position", "ee_target", "tracking_error", "min_distance")}
    for t in np.arange(0.0, duration + sc.dt / 2, sc.dt):
        state.update(q)
        target, _ = line.sample(t)
        ee.set_target(target, velocity=(line.sample(t + sc.dt)[0] - target) / sc.dt)  # discrete feed-forward
        sol = tq.solve(state, stack, method=method)
        x = state.frame_position("ee")
        for key, value in zip(rows, (t, q, sol.qdot, x, target, np.linalg.norm((target - x)[:2]),
                                     state.min_distance()[0]), strict=True):
            rows[key].append(value)
        q = robot.integrate(q, sol.qdot, sc.dt)
    log = SimpleNamespace(**{k: np.array(v) for k, v in rows.items()}, method=method, scenario=sc.name,
                          joint_names=robot.joint_names)
    log.obstacle_positions = {o.name: np.tile(o.position, (len(log.t), 1)) for o in scene}
    return log


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default: whole line)")
    parser.add_argument("--out", type=Path, default=Path("out/planar5_line"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    sc = get_scenario("planar5-line")
    duration = args.duration or sc.duration
    logs = {m: run(sc, m, duration) for m in ("ex", "ap", "dls")}

    print(f"{sc.description}\n{'method':8s} {'min dist [m]':>13s} {'max err [m]':>12s} {'max |qdot| [rad/s]':>19s}")
    for m, log in logs.items():
        print(f"{m:8s} {log.min_distance.min():13.4f} {log.tracking_error.max():12.2e} {np.abs(log.qdot).max():19.3f}")
    args.out.mkdir(parents=True, exist_ok=True)
    robot, scene = sc.setup()
    for m, log in logs.items():
        print("wrote", plots.plot_three_panel(log, args.out / f"planar5_line_{m}_three_panel.png", d_m=sc.d_m))
        print("wrote", plots.plot_arm_motion(robot, log, scene, args.out / f"planar5_line_{m}_arm.png",
                                             line=(sc.p1, sc.p2)))
    print("wrote", plots.plot_method_comparison(logs, args.out / "planar5_line_comparison.png", d_m=sc.d_m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
