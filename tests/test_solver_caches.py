"""Nothing the solvers keep between calls can go stale: after a change of a constraint's or a task's public
attribute, or of the robot, the next solve gives the answer of freshly built objects (``reuse=False`` and new
tasks). Each test is a reproducer of a stale cache found on the earlier cached plan."""

from __future__ import annotations

import gc

import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq


def reach(state: tq.State, frame: str = "ee", offset: float = 0.3) -> tq.FrameTask:
    task = tq.FrameTask(frame, gain=10.0)
    task.set_target(state.frame_position(frame) + np.array([offset, -offset, offset]))
    return task


def same(a: tq.Solution, b: tq.Solution) -> None:
    assert a.status == b.status
    np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-9 * max(1.0, np.abs(b.qdot).max()))


@pytest.mark.parametrize("method", ["wqp", "hqp"])
def test_velocity_limit_scale_and_robot_v_max_changes_count(method: str) -> None:
    """``VelocityLimits.scale`` and ``robot.v_max`` (assigned or changed in place) after a first solve: the
    next q̇ honours the new limits and equals a fresh problem's."""
    r = tq.load_robot("lwr")  # a robot of this test only: its v_max is changed
    state = tq.State(r, r.q_home)
    ee = reach(state)
    stack = [[ee]] if method == "wqp" else [ee]
    limits = tq.VelocityLimits(scale=0.5)
    first = tq.solve(state, stack, method, constraints=[limits])
    limits.scale = 0.05
    after = tq.solve(state, stack, method, constraints=[limits])
    same(after, tq.solve(state, stack, method, constraints=[tq.VelocityLimits(scale=0.05)], reuse=False))
    assert np.all(np.abs(after.qdot) <= 0.05 * r.v_max + 1e-9) and not np.allclose(after.qdot, first.qdot)
    r.v_max = r.v_max * 0.5
    after = tq.solve(state, stack, method, constraints=[limits])
    assert np.all(np.abs(after.qdot) <= 0.025 * r.v_max / 0.5 + 1e-9)
    same(after, tq.solve(state, stack, method, constraints=[tq.VelocityLimits(scale=0.05)], reuse=False))
    v_max = r.v_max.copy()  # the robot's arrays are read-only views: a change is a new array, seen at once
    v_max[:3] *= 0.1
    r.v_max = v_max
    after = tq.solve(state, stack, method, constraints=[limits])
    assert np.all(np.abs(after.qdot) <= 0.05 * r.v_max + 1e-9)
    same(after, tq.solve(state, stack, method, constraints=[tq.VelocityLimits(scale=0.05)], reuse=False))


@pytest.mark.parametrize("method", ["wqp", "hqp", "dls"])
def test_frame_and_joints_changes_count(method: str) -> None:
    """``FrameTask.frame`` and ``JointTask.joints`` changed after a first solve drive the new frame and joints,
    as new tasks on them do."""
    r = tq.load_robot("lwr")
    state = tq.State(r, r.q_home)
    ee = reach(state)
    tq.solve(state, [ee], method)
    ee.frame = "lwr_link_4"
    pose = state.frame_pose("lwr_link_4")
    target = pin.SE3(pose.rotation, pose.translation + np.array([0.1, 0.0, 0.1]))
    ee.set_target(target)
    fresh = tq.FrameTask("lwr_link_4", gain=10.0)
    fresh.set_target(target)
    same(tq.solve(state, [ee], method), tq.solve(state, [fresh], method, reuse=False))
    joints = tq.JointTask([r.joint_names[0], r.joint_names[2]], np.array([0.3, -0.3]), gain=2.0)
    tq.solve(state, [joints], method)
    joints.joints = [r.joint_names[4], r.joint_names[6]]
    sol = tq.solve(state, [joints], method)
    other = tq.JointTask([r.joint_names[4], r.joint_names[6]], np.array([0.3, -0.3]), gain=2.0)
    same(sol, tq.solve(state, [other], method, reuse=False))
    assert sol.qdot[0] == pytest.approx(0.0, abs=1e-9) and abs(sol.qdot[4]) > 0.1


def test_frame_ids_never_pass_between_robots() -> None:
    """One FrameTask used on robots that are loaded, freed and loaded again (a new robot may reuse a freed one's
    address): every solve drives the robot's own frame, as a new task does; a frame the robot lacks raises
    UnknownNameError listing the robot's frames."""
    ee = tq.FrameTask("ee", gain=5.0)
    for name in ("planar5", "lwr", "planar3", "lwr", "planar5", "planar4"):
        r = tq.load_robot(name)
        state = tq.State(r, r.q_home)
        pose = state.frame_pose("ee")
        target = pin.SE3(pose.rotation, pose.translation + np.array([0.05, 0.05, 0.0]))
        ee.set_target(target)
        fresh = tq.FrameTask("ee", gain=5.0)
        fresh.set_target(target)
        same(tq.solve(state, [ee], "hqp"), tq.solve(state, [fresh], "hqp", reuse=False))
        del r, state
        gc.collect()
    r = tq.load_robot("planar5")
    link = tq.PositionTask("lwr_link_4")
    with pytest.raises(tq.UnknownNameError, match="lwr_link_4"):
        tq.solve(tq.State(r, r.q_home), [link], "hqp")
