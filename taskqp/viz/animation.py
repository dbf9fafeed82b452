"""Simulation logs as standalone meshcat animations: one HTML file that plays from file://, no server, no network."""

from __future__ import annotations

from collections.abc import Mapping
from itertools import pairwise
from pathlib import Path

import numpy as np
import pinocchio as pin
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.path import Path as MeshcatPath
from numpy.typing import ArrayLike

from .._checks import as_matrix, as_vector
from ..exceptions import InvalidInputError, UnknownNameError
from ..robot import Robot
from ..scene import Obstacle, Scene
from .meshcat_protocol import pack_transform
from .meshcat_scene import line_object, obstacle_matrix, obstacle_path, target_path, trace_path
from .meshcat_view import MeshcatView

MAX_FPS = 30.0          # frames per second of simulated time kept in an animation
MAX_FRAMES = 3000       # frames in one animation (long logs get a lower frame rate)
MAX_TRACE_POINTS = 2000


def subsample_indices(times: ArrayLike, fps: float = MAX_FPS) -> np.ndarray:
    """Indices of the samples kept for an animation at ``fps`` frames per second of ``times`` (s).

    The sample nearest to each frame time t0 + k / fps is kept; the first and the last are always kept.
    """
    t = as_vector(times, None, "times")
    if fps <= 0 or not np.isfinite(fps):
        raise InvalidInputError(f"fps must be finite and > 0, received {fps}")
    if len(t) <= 2:
        return np.arange(len(t))
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    right = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
    nearest = np.where(np.abs(t[right - 1] - grid) <= np.abs(t[right] - grid), right - 1, right)
    return np.unique(np.concatenate([[0], nearest, [len(t) - 1]]))


def _clip(frames: list[float], matrices: np.ndarray, fps: float) -> AnimationClip:
    """A position + quaternion clip from world poses (N, 4, 4) at ``frames``."""
    positions = [m[:3, 3].tolist() for m in matrices]
    quaternions = [pin.Quaternion(m[:3, :3]).coeffs().tolist() for m in matrices]  # (x, y, z, w) as three.js
    for a, b in pairwise(quaternions):  # same hemisphere: shortest interpolation
        if np.dot(a, b) < 0:
            b[:] = [-c for c in b]
    return AnimationClip(tracks={"position": AnimationTrack("position", "vector3", list(frames), positions),
                                 "quaternion": AnimationTrack("quaternion", "quaternion", list(frames), quaternions)},
                         fps=fps)


def record_animation(robot: Robot, times: ArrayLike, qs: np.ndarray, scene: Scene | None = None,
                     obstacle_positions: Mapping[str, np.ndarray] | None = None, targets: np.ndarray | None = None,
                     path: str | Path = "out/run.html", fps: float | None = None,
                     ee_frame: str | None = None) -> Path:
    """Save a simulation log as one standalone HTML meshcat animation and return its path.

    ``times`` (T,) in s, ``qs`` (T, nq) in rad, ``obstacle_positions`` {scene obstacle name: (T, 3)} in m,
    ``targets`` (T, 3) tool targets in m. At most ``fps`` (default 30) frames per second of simulated time
    are kept (and at most 3000 frames), always the first and the last sample, at their logged times: the
    animation time is t - times[0] (s), see ``subsample_indices``. The tool trace
    (``ee_frame``, default every tool frame) is drawn over the whole log.
    """
    t = as_vector(times, None, "record_animation: times")
    if len(t) == 0:
        raise InvalidInputError("record_animation: the log is empty")
    if np.any(np.diff(t) < 0):
        raise InvalidInputError("record_animation: times must be non-decreasing")
    q = as_matrix(qs, (len(t), robot.nq), f"record_animation: qs (T={len(t)}, nq={robot.nq})")
    tools = list(robot.end_effectors) if ee_frame is None else [ee_frame]
    for frame in tools:
        robot.frame_id(frame)
    moving: dict[str, tuple[Obstacle, np.ndarray]] = {}  # name -> (scene obstacle, (T, 3) positions)
    for name, value in (obstacle_positions or {}).items():
        if scene is None or name not in scene:
            raise UnknownNameError("obstacle", name, [] if scene is None else scene.names)
        moving[name] = (scene[name], as_matrix(value, (len(t), 3),
                                               f"record_animation: obstacle_positions[{name!r}]"))
    target_log = None if targets is None else as_matrix(targets, (len(t), 3), "record_animation: targets")
    rate = MAX_FPS if fps is None else float(fps)
    if t[-1] > t[0]:
        rate = min(rate, MAX_FRAMES / (t[-1] - t[0]))
    keep = subsample_indices(t, rate)
    frames = ((t[keep] - t[0]) * rate).tolist()

    view = MeshcatView(robot, scene, open_server=False, tools=tools, trace_length=0)
    model, data = robot.model, robot.model.createData()
    joints = view.layout.joints
    tool_nodes = view.layout.tools
    joint_poses = np.empty((len(keep), len(joints), 4, 4))
    tool_poses = np.empty((len(keep), len(tools), 4, 4))
    trace = np.empty((len(t), len(tools), 3))
    kept = {int(k): i for i, k in enumerate(keep)}
    tool_ids = [tool_nodes[f][0] for f in tools]
    for k in range(len(t)):
        pin.forwardKinematics(model, data, q[k])
        for i, fid in enumerate(tool_ids):
            pose = pin.updateFramePlacement(model, data, fid)
            trace[k, i] = pose.translation
            if k in kept:
                tool_poses[kept[k], i] = pose.homogeneous
        if k in kept:
            for i, (joint, _) in enumerate(joints):
                joint_poses[kept[k], i] = data.oMi[joint].homogeneous

    animation = Animation(default_framerate=rate)
    window = view._window
    for i, (_, node) in enumerate(joints):
        animation.clips[MeshcatPath(tuple(node.strip("/").split("/")))] = _clip(frames, joint_poses[:, i], rate)
        window.push("set_transform", node, pack_transform(node, joint_poses[0, i]))
    for i, frame in enumerate(tools):
        node = tool_nodes[frame][1]
        animation.clips[MeshcatPath(tuple(node.strip("/").split("/")))] = _clip(frames, tool_poses[:, i], rate)
        window.push("set_transform", node, pack_transform(node, tool_poses[0, i]))
        step = max(1, int(np.ceil(len(t) / MAX_TRACE_POINTS)))
        points = np.vstack([trace[::step, i], trace[-1:, i]])
        if len(points) >= 2:
            view.vis[trace_path(frame)].set_object(line_object(points))
    for name, (obstacle, positions) in moving.items():
        base = obstacle_matrix(obstacle)
        poses = np.repeat(base[None], len(keep), axis=0)
        poses[:, :3, 3] = positions[keep]
        node = obstacle_path(name)
        animation.clips[MeshcatPath(tuple(node.strip("/").split("/")))] = _clip(frames, poses, rate)
        window.push("set_transform", node, pack_transform(node, poses[0]))
    if target_log is not None:
        poses = np.repeat(np.eye(4)[None], len(keep), axis=0)
        poses[:, :3, 3] = target_log[keep]
        view._set_targets({tools[0]: target_log[0]})
        node = target_path(tools[0])
        animation.clips[MeshcatPath(tuple(node.strip("/").split("/")))] = _clip(frames, poses, rate)
    view.vis.set_animation(animation, play=True, repetitions=float("inf"))
    return view.save_html(path)
