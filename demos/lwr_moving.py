"""A 7-DOF LWR holds its tool on a slow line while a 0.1 m sphere sweeps through the elbow at 0.3 m/s.

Shows a moving obstacle (``tq.Sphere(..., motion=f)``: ``Scene.set_time`` moves it and sets its velocity, which
the avoidance task and the collision constraint feed forward) and three controllers of the same tool task:

- "dls": the tool task alone (the sphere hits the arm);
- "ex": the paper's exact null-space avoidance ``[ee, avoid]`` (17-20), damped with λ;
- "hqp": a strict QP hierarchy ``[ee, avoid, posture]`` under hard constraints: joint position and velocity
  limits and ``CollisionConstraint`` (distance >= d_s, a velocity damper inside d_i).

Writes the three-panel figure per method, a comparison and a standalone meshcat animation (HTML) of "hqp".

    python demos/lwr_moving.py [--duration 1.0] [--out out/lwr_moving]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import taskqp as tq
from taskqp.scenarios import get_scenario
from taskqp.sim import simulate
from taskqp.viz import plots, record_animation


def moving_scene(sc) -> tq.Scene:
    spec = sc.obstacles[0]
    p0, v = np.array(spec.position), np.array(spec.velocity)
    return tq.Scene([tq.Sphere(spec.radius, p0, name=spec.name, motion=lambda t: (p0 + v * t, v))])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default: whole run)")
    parser.add_argument("--out", type=Path, default=Path("out/lwr_moving"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    sc = get_scenario("lwr-moving")
    robot = tq.load_robot(sc.robot)
    ee = tq.PositionTask("ee", gain=sc.gain, axes="xyz", max_feedback=sc.max_feedback)
    avoid = tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o)
    posture = tq.PostureTask(robot.q_home, gain=1.0, weight=sc.posture_weight)
    limits = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=sc.d_s, d_i=sc.d_i, xi=sc.xi)]
    runs = {"dls": ([ee], [], {}), "ex": ([ee, avoid], [], {"damping": sc.paper_damping}),
            "hqp": ([ee, avoid, posture], limits, {})}
    logs = {}
    for method, (stack, constraints, options) in runs.items():
        logs[method] = simulate(robot, moving_scene(sc), sc.start_configuration(robot), stack, ee, sc.trajectory(),
                                args.duration or sc.duration, sc.dt, method, constraints, progress=False,
                                scenario=sc.name, **options)

    print(f"{sc.description}\n{'method':8s} {'min dist [m]':>13s} {'max err [m]':>12s} {'max |qdot| [rad/s]':>19s} "
          f"{'median step [us]':>17s}")
    for m, log in logs.items():
        r = log.metrics()
        print(f"{m:8s} {r['min_distance']:13.4f} {r['max_tracking_error']:12.2e} {r['max_joint_speed']:19.3f} "
              f"{r['step_us_median']:17.0f}")
    args.out.mkdir(parents=True, exist_ok=True)
    for m, log in logs.items():
        print("wrote", plots.plot_three_panel(log, args.out / f"lwr_moving_{m}_three_panel.png", d_m=sc.d_m,
                                              d_s=sc.d_s if m == "hqp" else None))
    print("wrote", plots.plot_arm_motion(robot, logs["hqp"], moving_scene(sc), args.out / "lwr_moving_hqp_arm.png",
                                         line=(sc.p1, sc.p2), plane=sc.plane))
    print("wrote", plots.plot_method_comparison(logs, args.out / "lwr_moving_comparison.png", d_m=sc.d_m))
    log = logs["hqp"]
    print("wrote", record_animation(robot, log.t, log.q, scene=moving_scene(sc), targets=log.ee_target,
                                    obstacle_positions=log.obstacle_positions, path=args.out / "lwr_moving_hqp.html"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
