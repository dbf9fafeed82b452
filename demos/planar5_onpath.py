"""Fig. 8-11: a 0.4 m obstacle sits on the tool's path; avoidance must outrank the tool task.

Three ways to rank the same two tasks, each run by ``taskqp.sim.simulate`` with an explicitly built stack:

- "primary" (25): ``[avoid, ee]``, avoidance first; the tool leaves the line while it walks round the obstacle,
  and the hard switch at d_m can leave it stuck;
- "smooth" (30-31): the same stack, the avoidance blended in by α_h between d_h and d_i (a softer transition);
- "hqp": a strict QP hierarchy ``[ee, avoid, posture]`` with a hard CollisionConstraint (distance >= d_s, a
  velocity damper from d_i on) and joint position/velocity limits that bind at every level.

    python demos/planar5_onpath.py [--duration 2.0] [--out out/planar5_onpath]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import taskqp as tq
from taskqp.scenarios import get_scenario
from taskqp.sim import simulate
from taskqp.viz import plots


def stack_for(sc, method: str, robot: tq.Robot) -> tuple[tq.PositionTask, list, list]:
    """(tool task, stack in priority order, hard constraints) of ``method``."""
    ee = tq.PositionTask("ee", gain=sc.gain, axes=sc.axes, max_feedback=sc.max_feedback)
    if method == "primary":
        return ee, [tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o), ee], []
    if method == "smooth":
        return ee, [tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o, d_h=sc.smooth_d_h), ee], []
    posture = tq.PostureTask(robot.q_home, gain=1.0, weight=sc.posture_weight)
    limits = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=sc.d_s, d_i=sc.d_i, xi=sc.xi)]
    return ee, [ee, tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o), posture], limits


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default: whole run)")
    parser.add_argument("--out", type=Path, default=Path("out/planar5_onpath"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    sc = get_scenario("planar5-onpath")
    logs = {}
    for method in ("primary", "smooth", "hqp"):
        robot, scene = sc.setup()  # the planar arm and the sphere on the path (from the scenario's specs)
        ee, stack, constraints = stack_for(sc, method, robot)
        logs[method] = simulate(robot, scene, sc.start_configuration(robot), stack, ee, sc.trajectory(),
                                args.duration or sc.duration, sc.dt, method, constraints, progress=False,
                                scenario=sc.name)

    print(f"{sc.description}\n{'method':8s} {'min dist [m]':>13s} {'max err [m]':>12s} {'max accel [rad/s²]':>19s} "
          f"{'goal':>5s} {'stuck':>6s}")
    for m, log in logs.items():
        r = log.metrics()
        print(f"{m:8s} {r['min_distance']:13.4f} {r['max_tracking_error']:12.2e} {r['max_joint_accel']:19.3g} "
              f"{'yes' if r['reached_goal'] else 'no':>5s} {'yes' if r['stuck'] else 'no':>6s}")
    args.out.mkdir(parents=True, exist_ok=True)
    robot, scene = sc.setup()
    for m, log in logs.items():
        print("wrote", plots.plot_three_panel(log, args.out / f"planar5_onpath_{m}_three_panel.png", d_m=sc.d_m,
                                              d_s=sc.d_s if m == "hqp" else None))
        print("wrote", plots.plot_arm_motion(robot, log, scene, args.out / f"planar5_onpath_{m}_arm.png",
                                             line=(sc.p1, sc.p2)))
    print("wrote", plots.plot_method_comparison(logs, args.out / "planar5_onpath_comparison.png", d_m=sc.d_m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
