"""Your own robot: load any URDF with its meshes, move its tool past a sphere with "hqp" under hard limits.

Loads the URDF with ``tq.Robot.from_urdf`` (``package://`` and relative mesh paths resolved, the joints you
name controlled and the others locked, SRDF collision exclusions), puts a sphere next to a straight tool path
from the home pose, and runs ``[tool position, posture]`` with ``JointLimits``, ``VelocityLimits`` and
``CollisionConstraint`` (distance >= d_s). Without ``--urdf`` it takes the Franka Panda of example-robot-data
(pip install example-robot-data). Prints the robot and a result table; writes a figure and a meshcat animation.

    python demos/own_robot.py [--urdf arm.urdf --package-dir DIR --tool flange --joints j1 j2 ...]
                              [--srdf arm.srdf] [--duration 2.0] [--out out/own_robot]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import taskqp as tq
from taskqp.sim import simulate
from taskqp.trajectories.line import LineTrajectory
from taskqp.viz import plots, record_animation

D_S, D_I, XI = 0.04, 0.25, 0.5   # m, m, m/s: safety distance, influence distance, damper gain
PATH = np.array([0.0, -0.25, 0.0])  # m, tool displacement from home


def load(args: argparse.Namespace) -> tq.Robot:
    """The user's URDF, or the Panda of example-robot-data."""
    if args.urdf is None:
        from taskqp.scenarios.real import load_example_robot

        return load_example_robot("panda")
    return tq.Robot.from_urdf(args.urdf, package_dirs=args.package_dir, end_effectors=[args.tool] if args.tool
                              else None, joints=args.joints, srdf=args.srdf)


def sphere_near_path(robot: tq.Robot, p1: np.ndarray, p2: np.ndarray) -> tq.Sphere:
    """A 4 cm sphere 12–18 cm from the middle of the path, clear of the arm at home."""
    middle = 0.5 * (p1 + p2)
    for offset in ([0.0, 0.0, 0.12], [0.0, 0.0, -0.12], [0.12, 0.0, 0.0], [-0.12, 0.0, 0.0], [0.0, 0.0, 0.18]):
        ball = tq.Sphere(0.04, middle + np.array(offset), name="ball")
        if tq.State(robot, robot.q_home, tq.Scene([ball])).min_distance()[0] > 0.08:
            return ball
    raise tq.TaskqpError("no place for the sphere next to the tool path: the arm fills it")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", type=Path, default=None, help="URDF file (default: example-robot-data's Panda)")
    parser.add_argument("--package-dir", action="append", default=None, help="folder holding package:// packages")
    parser.add_argument("--tool", default=None, help="tool frame (default: ee / *_ee / the last body)")
    parser.add_argument("--joints", nargs="+", default=None, help="joints to control (the others are locked)")
    parser.add_argument("--srdf", type=Path, default=None, help="SRDF with <disable_collisions> pairs")
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default 2.0)")
    parser.add_argument("--out", type=Path, default=Path("out/own_robot"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    robot = load(args)
    tool = robot.end_effectors[0]
    print(robot, f"joints {robot.joint_names}, tool {tool!r}")
    p1 = tq.State(robot, robot.q_home).frame_position(tool)
    p2 = p1 + PATH
    scene = tq.Scene([sphere_near_path(robot, p1, p2)])
    ee = tq.PositionTask(tool, gain=10.0, axes="xyz", max_feedback=0.3)
    posture = tq.PostureTask(robot.q_home, gain=1.0, weight=1e-2)
    limits = [tq.JointLimits(), tq.VelocityLimits(), tq.CollisionConstraint(d_s=D_S, d_i=D_I, xi=XI)]
    trajectory = LineTrajectory(p1, p2, v_max=0.2, a_max=1.0, t0=0.1)
    log = simulate(robot, scene, robot.q_home, [ee, posture], ee, trajectory, args.duration or 2.0, 0.01, "hqp",
                   limits, damping=1e-3, progress=False, scenario="own-robot")
    r = log.metrics()
    print(f"{'method':8s} {'min dist [m]':>13s} {'max err [m]':>12s} {'max |qdot| [rad/s]':>19s} "
          f"{'median step [us]':>17s}")
    print(f"{'hqp':8s} {r['min_distance']:13.4f} {r['max_tracking_error']:12.2e} {r['max_joint_speed']:19.3f} "
          f"{r['step_us_median']:17.0f}")
    args.out.mkdir(parents=True, exist_ok=True)
    print("wrote", plots.plot_three_panel(log, args.out / "own_robot_three_panel.png", d_m=D_I, d_s=D_S))
    print("wrote", record_animation(robot, log.t, log.q, scene=scene, targets=log.ee_target,
                                    path=args.out / "own_robot.html", ee_frame=tool))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
