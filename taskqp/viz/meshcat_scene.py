"""What the meshcat views draw: the scene-tree paths and colours, the meshcat objects of robot shapes and
obstacles, the camera, and ``build_scene_tree`` (shared by the live view and the animations).

Object paths (meshcat scene tree, world frame = taskqp world frame, m):

- ``/taskqp/robot/links/<joint name>``: one node per joint carrying collision shapes, transform = joint pose;
  the shapes are its children ``<geometry name>``,
- ``/taskqp/robot/<tool frame>`` (e.g. ``/taskqp/robot/ee``): transform = tool pose (small triad),
- ``/taskqp/obstacles/<obstacle name>``: transform = obstacle pose,
- ``/taskqp/target/<tool frame>``: the tool's target, ``/taskqp/trace/<tool frame>``: its recent path,
- ``/taskqp/critical``: one segment per critical point, green beyond d_i, red at or below d_m.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import coal
import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import InvalidInputError
from ..robot import Robot
from ..scene import Box, Capsule, Obstacle, PointCloud, Scene, Sphere, rotation_z_to

ROOT = "/taskqp"
ROBOT_PATH = "/taskqp/robot"
LINKS_PATH = "/taskqp/robot/links"
OBSTACLES_PATH = "/taskqp/obstacles"
TARGET_PATH = "/taskqp/target"
TRACE_PATH = "/taskqp/trace"
CRITICAL_PATH = "/taskqp/critical"
GRID_PATH = "/taskqp/grid"

# Link colours (a qualitative palette without pure red and green, which encode distances).
LINK_COLORS = (0x4E79A7, 0xF28E2B, 0x76B7B2, 0xB07AA1, 0xEDC948, 0x86BCB6, 0x9C755F, 0xA0CBE8, 0xFF9DA7,
               0xBAB0AC)
OBSTACLE_COLOR = 0xD9534F
TARGET_COLOR = 0x2CA02C
TOOL_COLOR = 0x2F3B4C
TRACE_COLOR = 0x34495E
GRID_COLOR = 0xB4BAC2
_INFLATE = 1e-3  # m: shapes of consecutive links drawn 0, 1 or 2 mm larger (no z-fighting where they overlap)


def tool_path(frame: str) -> str:
    """Scene-tree path of a tool frame object, e.g. ``/taskqp/robot/ee``."""
    return f"{ROBOT_PATH}/{_clean(frame)}"


def obstacle_path(name: str) -> str:
    """Scene-tree path of an obstacle, ``/taskqp/obstacles/<name>``."""
    return f"{OBSTACLES_PATH}/{_clean(name)}"


def joint_path(robot: Robot, joint: int) -> str:
    """Scene-tree path of the node that carries the collision shapes of ``joint`` (pinocchio joint id)."""
    return f"{LINKS_PATH}/{_clean(robot.model.names[joint])}"


def target_path(frame: str) -> str:
    """Scene-tree path of the target of tool ``frame``."""
    return f"{TARGET_PATH}/{_clean(frame)}"


def trace_path(frame: str) -> str:
    """Scene-tree path of the trace (recent positions) of tool ``frame``."""
    return f"{TRACE_PATH}/{_clean(frame)}"


def _clean(name: str) -> str:
    return str(name).replace("/", "_") or "_"


def distance_color(distance: np.ndarray, d_m: float, d_i: float) -> np.ndarray:
    """RGB in [0, 1] per distance (m): red at or below ``d_m``, green at or beyond ``d_i``, through yellow."""
    d = np.atleast_1d(np.asarray(distance, dtype=float))
    s = np.clip((d - d_m) / max(d_i - d_m, 1e-12), 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - s)), np.minimum(1.0, 2.0 * s), np.zeros_like(s)], axis=-1)
    return rgb * np.array([0.9, 0.75, 0.0])



def f32_columns(points: np.ndarray) -> np.ndarray:
    """(N, 3) points as the (3, N) float32 array meshcat packs."""
    return np.ascontiguousarray(np.asarray(points, dtype=np.float32).T)


# -- meshcat objects ------------------------------------------------------------------------------------------------
def capsule_mesh(radius: float, length: float, segments: int = 32, rings: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of a capsule along z, centred at 0: vertices (V, 3) in m and faces (F, 3)."""
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    phi = np.linspace(0.0, 0.5 * np.pi, rings + 1)[1:]           # from the pole (excluded) to the equator
    half = 0.5 * length
    ring_z = np.concatenate([half + radius * np.cos(phi), -half - radius * np.cos(phi[::-1])])
    ring_r = np.concatenate([radius * np.sin(phi), radius * np.sin(phi[::-1])])
    n_rings = len(ring_z)
    ring_pts = np.stack([ring_r[:, None] * np.cos(theta)[None], ring_r[:, None] * np.sin(theta)[None],
                         np.repeat(ring_z[:, None], segments, axis=1)], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0.0, 0.0, half + radius], ring_pts, [0.0, 0.0, -half - radius]])
    top, bottom = 0, len(vertices) - 1
    j = np.arange(segments)
    jn = (j + 1) % segments
    faces = [np.stack([np.full(segments, top), 1 + j, 1 + jn], axis=1)]
    for i in range(n_rings - 1):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        faces.append(np.stack([a + j, b + j, b + jn], axis=1))
        faces.append(np.stack([a + j, b + jn, a + jn], axis=1))
    last = 1 + (n_rings - 1) * segments
    faces.append(np.stack([last + j, np.full(segments, bottom), last + jn], axis=1))
    return vertices, np.vstack(faces).astype(np.uint32)


def homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = rotation
    M[:3, 3] = translation
    return M


def material(color: int, opacity: float = 1.0) -> mg.MeshPhongMaterial:
    return mg.MeshPhongMaterial(color=color, opacity=opacity, shininess=40)


def _capsule_object(radius: float, length: float, color: int, opacity: float = 1.0) -> mg.Mesh:
    vertices, faces = capsule_mesh(radius, length)
    return mg.Mesh(mg.TriangularMeshGeometry(vertices, faces), material(color, opacity))


def line_object(points: np.ndarray, color: int | None = None, colors: np.ndarray | None = None,
          segments: bool = False) -> mg.Object:
    geometry = mg.PointsGeometry(f32_columns(points), None if colors is None else f32_columns(colors))
    material = (mg.LineBasicMaterial(vertexColors=True) if colors is not None
                else mg.LineBasicMaterial(color=color if color is not None else TRACE_COLOR))
    return mg.LineSegments(geometry, material) if segments else mg.Line(geometry, material)


def tool_object(scale: float = 0.08) -> mg.Object:
    return mg.triad(scale)


def obstacle_object(obstacle: Obstacle) -> tuple[mg.Object, np.ndarray | None]:
    """The meshcat object of an obstacle (in its own frame) and, for point clouds, the local points."""
    if isinstance(obstacle, Sphere):
        return mg.Mesh(mg.Sphere(obstacle.radius), material(OBSTACLE_COLOR, 0.6)), None
    if isinstance(obstacle, Capsule):
        return _capsule_object(obstacle.radius, obstacle.length, OBSTACLE_COLOR, 0.6), None
    if isinstance(obstacle, Box):
        return mg.Mesh(mg.Box(list(obstacle.size)), material(OBSTACLE_COLOR, 0.6)), None
    if isinstance(obstacle, PointCloud):
        local = np.asarray(obstacle.points, dtype=float) - obstacle.position
        colors = np.tile([0.85, 0.33, 0.31], (len(local), 1))
        size = max(2.0 * obstacle.radius, 0.01)
        geometry = mg.PointsGeometry(f32_columns(local), f32_columns(colors))
        return mg.Points(geometry, mg.PointsMaterial(size=size)), local
    raise InvalidInputError(f"obstacle {obstacle.name!r}: cannot draw a {type(obstacle).__name__}")


def obstacle_signature(obstacle: Obstacle) -> tuple:
    return (type(obstacle).__name__, float(getattr(obstacle, "radius", 0.0)), float(getattr(obstacle, "length", 0.0)),
            tuple(np.asarray(getattr(obstacle, "size", ()), dtype=float).tolist()))


def obstacle_matrix(obstacle: Obstacle) -> np.ndarray:
    """World pose (4 x 4) of an obstacle's drawing: rotation and position (centroid for point clouds)."""
    rotation = np.eye(3) if isinstance(obstacle, PointCloud) else obstacle.rotation
    return homogeneous(rotation, obstacle.position)


# -- the scene tree shared by the live view and the animations ------------------------------------------------
@dataclass
class SceneLayout:
    """What ``build_scene_tree`` drew: the moving nodes to update per step."""

    joints: list[tuple[int, str]]                   # (pinocchio joint id, node path), joints carrying shapes
    tools: dict[str, tuple[int, str]]               # tool frame -> (frame id, node path)
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))   # camera target, m
    reach: float = 1.0                              # robot size scale, m


def _robot_extent(robot: Robot) -> tuple[np.ndarray, float, bool]:
    """(centre of the robot at q_home for planar robots, else its base; reach in m; planar?)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_home)
    joints = np.array([data.oMi[j].translation for j in range(robot.model.njoints)])
    tools = np.array([data.oMf[robot.frame_id(f)].translation for f in robot.end_effectors])
    points = np.vstack([joints, tools])
    chain = [float(np.linalg.norm(data.oMi[j].translation - data.oMi[robot.model.parents[j]].translation))
             for j in range(1, robot.model.njoints)]
    tool_offsets = [float(np.linalg.norm(robot.model.frames[robot.frame_id(f)].placement.translation))
                    for f in robot.end_effectors]
    n_chains = max(len(robot.end_effectors), 1)
    reach = max(sum(chain) / n_chains + max(tool_offsets, default=0.0), 0.3)
    planar = bool(np.ptp(points[:, 2]) < 1e-6 and all(
        robot.model.joints[j].shortname() in ("JointModelRZ", "JointModelPX", "JointModelPY")
        for j in range(1, robot.model.njoints)))
    return points.mean(axis=0) if planar else points[0], reach, planar


# three.js is y-up, meshcat's scene root turns it z-up: world (x, y, z) -> three.js (x, z, -y)
_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def set_camera(vis: meshcat.Visualizer, eye: ArrayLike, target: ArrayLike, fov: float = 40.0) -> None:
    """Put meshcat's default camera at ``eye`` looking at ``target`` (world frame, m); ``fov`` in degrees.

    meshcat 0.3.2's orbit controls always look at (and orbit around) the three.js origin, so the scene root
    is shifted to put ``target`` there; poses relative to the scene root (the taskqp world) are unchanged.
    """
    eye_v, target_v = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    offset = eye_v - target_v
    vis["/"].set_transform(_Z_UP @ homogeneous(np.eye(3), -target_v))
    vis["/Cameras/default"].set_transform(homogeneous(np.eye(3), target_v))
    vis["/Cameras/default/rotated"].set_object(mg.PerspectiveCamera(fov=fov, near=0.05, far=100.0))
    # the camera's parent is rotated back to y-up: offset (x, y, z) is (x, z, -y) there
    vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])


def _default_camera(vis: meshcat.Visualizer, base: np.ndarray, reach: float, planar: bool) -> np.ndarray:
    if planar:  # look down on the plane of motion, slightly from the front
        center = base
        eye = center + reach * np.array([0.2, -0.75, 1.9])
    else:        # from the front-side, slightly above
        center = base + np.array([0.15 * reach, 0.0, 0.35 * reach])
        eye = center + reach * np.array([1.25, 0.8, 0.65])
    set_camera(vis, eye, center)
    return center


def grid_segments(half_size: float, cell: float) -> np.ndarray:
    """End points (2 S, 3) of a square ground grid in z = 0 (m), every line cut into one-cell segments
    (long lines crossing the camera plane vanish in software-rendered WebGL)."""
    n = round(half_size / cell)
    ticks = np.arange(-n, n + 1) * cell
    starts, ends = ticks[:-1], ticks[1:]
    a = np.array([[x, y0, 0.0] for x in ticks for y0 in starts])
    b = np.array([[x, y1, 0.0] for x in ticks for y1 in ends])
    along_y = np.stack([a, b], axis=1)
    along_x = along_y[:, :, [1, 0, 2]]
    return np.concatenate([along_y, along_x]).reshape(-1, 3)


def _style(vis: meshcat.Visualizer, center: np.ndarray, reach: float) -> None:
    vis["/Background"].set_property("top_color", [0.97, 0.97, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.83, 0.87])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    cell = 0.25 if reach > 1.0 else 0.1
    half = cell * np.ceil(1.6 * reach / cell)
    grid = vis[GRID_PATH]
    grid.set_object(line_object(grid_segments(half, cell), GRID_COLOR, segments=True))
    corner = np.array([center[0] - center[0] % cell, center[1] - center[1] % cell, 0.0])  # m, on the grid
    grid.set_transform(homogeneous(np.eye(3), corner))


def build_scene_tree(vis: meshcat.Visualizer, robot: Robot, scene: Scene | None = None,
                     tools: Sequence[str] | None = None, camera: bool = True) -> SceneLayout:
    """Draw ``robot``'s collision shapes, its tool frames and ``scene``'s obstacles under ``/taskqp``.

    Returns the layout: the joint and tool nodes whose transforms ``MeshcatView.update`` sets each step.
    """
    base, reach, planar = _robot_extent(robot)
    _style(vis, base, reach)
    center = _default_camera(vis, base, reach, planar) if camera else base
    geometry = robot.collision_model
    colors: dict[str, int] = {}
    joints: dict[int, str] = {}
    for k, shape in enumerate(robot.links):
        color = colors.setdefault(shape.name, LINK_COLORS[len(colors) % len(LINK_COLORS)])
        radius = shape.radius + _INFLATE * (k % 3)
        node = joint_path(robot, shape.joint)
        joints[shape.joint] = node
        geom_obj = geometry.geometryObjects[shape.geometry_index]
        child = vis[f"{node}/{_clean(geom_obj.name)}"]
        if shape.primitive:
            axis = shape.b_local - shape.a_local
            length = float(np.linalg.norm(axis))
            if length < 1e-9:
                child.set_object(mg.Mesh(mg.Sphere(radius), material(color)))
            else:
                child.set_object(_capsule_object(radius, length, color))
            child.set_transform(homogeneous(rotation_z_to(axis), 0.5 * (shape.a_local + shape.b_local)))
            continue
        primitive = geom_obj.geometry
        if isinstance(primitive, coal.Box):
            child.set_object(mg.Mesh(mg.Box(list(2.0 * np.asarray(primitive.halfSide))), material(color)))
        elif isinstance(primitive, coal.Cylinder):
            child.set_object(_capsule_object(primitive.radius, 2.0 * primitive.halfLength, color))
        elif isinstance(primitive, coal.BVHModelBase):  # a mesh link: its triangles, in the geometry's frame
            vertices = np.array(primitive.vertices(), dtype=float).reshape(-1, 3)
            faces = np.array([[t[0], t[1], t[2]] for t in (primitive.tri_indices(i)
                                                           for i in range(primitive.num_tris))], dtype=np.int64)
            child.set_object(mg.Mesh(mg.TriangularMeshGeometry(vertices, faces), material(color)))
        else:
            warnings.warn(f"MeshcatView: collision shape {geom_obj.name!r} ({type(primitive).__name__}) "
                          "is not drawn", stacklevel=3)
            continue
        child.set_transform(geom_obj.placement.homogeneous)
    for joint, node in joints.items():
        if joint == 0:
            vis[node].set_transform(np.eye(4))
    tool_frames = list(robot.end_effectors if tools is None else tools)
    tool_nodes = {}
    for frame in tool_frames:
        node = tool_path(frame)
        vis[node].set_object(tool_object())
        vis[f"{node}/tip"].set_object(mg.Mesh(mg.Sphere(0.012), material(TOOL_COLOR)))
        tool_nodes[frame] = (robot.frame_id(frame), node)
    if scene is not None:
        for obstacle in scene:
            vis[obstacle_path(obstacle.name)].set_object(obstacle_object(obstacle)[0])
            vis[obstacle_path(obstacle.name)].set_transform(obstacle_matrix(obstacle))
    return SceneLayout(sorted((j, p) for j, p in joints.items() if j > 0), tool_nodes, center, reach)
