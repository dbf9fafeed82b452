"""The simulation loop: pose trajectories, halting below d_b, the log, the progress bar."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import taskqp as tq
from taskqp.sim import simulate
from taskqp.trajectories import CartesianPath, LineTrajectory


def test_frame_task_follows_a_pose_path():
    robot = tq.load_robot("lwr")
    start = tq.State(robot, robot.q_home).frame_pose("ee")
    end = pin.SE3(start.rotation @ pin.exp3(np.array([0.0, 0.0, 0.4])), start.translation + [0.0, 0.1, 0.05])
    path = CartesianPath.from_poses([0.0, 1.0], [start, end])
    ee = tq.FrameTask("ee", gain=20.0)
    log = simulate(robot, tq.Scene(), robot.q_home, [ee, tq.PostureTask(robot.q_home)], ee, path, 1.2, 0.002,
                   "nullspace", progress=False)
    final = tq.State(robot, log.q[-1]).frame_pose("ee")
    assert np.linalg.norm(final.translation - end.translation) < 1e-4
    assert np.linalg.norm(pin.log3(final.rotation @ end.rotation.T)) < 1e-4
    assert log.tracking_error.max() < 1e-4


def test_main_task_halts_below_the_stop_distance():
    robot = tq.load_robot("planar5")
    scene = tq.Scene([tq.Sphere(0.2, [0.55, 1.05, 0.0], name="ball")])
    line = LineTrajectory([1.0, -0.3, 0.0], [1.0, 0.7, 0.0], t0=0.0)
    state = tq.State(robot, robot.q_home)
    ee = tq.PositionTask("ee", axes="xy", gain=50.0)
    q0 = robot.q_home.copy()
    ee.set_target(line.sample(0.0)[0])
    for _ in range(300):  # move the tool onto P1 first
        q0 = robot.integrate(q0, tq.solve(state, [ee], method="dls").qdot, 0.01)
        state.update(q0)
    avoid = tq.AvoidanceTask(d_m=0.2, d_i=0.4, d_b=0.3)
    free = simulate(robot, scene, q0, [ee], ee, line, 3.0, 0.002, "dls", progress=False)
    assert not free.halted.any()
    log = simulate(robot, scene, q0, [avoid, ee], ee, line, 3.0, 0.002, "primary", progress=False)
    halted = np.flatnonzero(log.halted)
    assert len(halted) > 10
    assert np.all(log.min_distance[halted] < 0.3)
    # the target stands still from the first halted step on, behind the free run's target
    first = halted[0]
    np.testing.assert_allclose(log.ee_target[first + 1], log.ee_target[first], atol=1e-12)
    assert log.ee_target[-1][1] < free.ee_target[-1][1] - 1e-3


def test_no_progress_bar_when_piped(capsys):
    robot = tq.load_robot("planar3")
    ee = tq.PositionTask("ee", axes="xy")
    start = tq.State(robot, robot.q_home).frame_position("ee")
    simulate(robot, tq.Scene(), robot.q_home, [ee], ee, LineTrajectory(start, start + [0.0, 0.05, 0.0]), 0.2,
             0.01, "dls")
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""
