"""A robot's collision shapes as capsules, with the exact convex hull of every box and mesh link.

Collision shapes come from the URDF's ``<collision>`` tags. pinocchio's URDF parser does not read ``<capsule>``,
so robot links are described with cylinders and spheres; taskqp reads every robot cylinder as the capsule of
the same radius and length (a swept link has rounded ends), which keeps distances smooth and lets the
sphere/capsule distances be computed in one batched call.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from ..exceptions import InvalidInputError
from ..geometry.hulls import ConvexPart, convex_part, convex_parts, mesh_is_convex

#: How mesh links enter the distances: their convex hull (exact for convex meshes), the hulls of a few
#: clusters of their triangles, or only the capsules that contain them (fastest, conservative).
MESH_MODES = ("hull", "parts", "capsules")


@dataclass(frozen=True)
class LinkShape:
    """One robot collision shape as a capsule (a sphere has zero length), in its parent joint's frame."""

    name: str              # link (body frame) name
    geometry_index: int    # index in the robot's collision GeometryModel
    joint: int             # parent joint id
    a_local: np.ndarray    # one end of the capsule axis, parent joint frame, m
    b_local: np.ndarray    # the other end, m
    radius: float          # m
    primitive: bool        # True: the capsule is the shape (URDF sphere or cylinder); False: it contains it
    hull: ConvexPart | None = None  # the exact convex shape (box, convex mesh or part), joint frame; None: capsule


def link_shapes(model: pin.Model, collision_model: pin.GeometryModel, mesh: str = "hull",
                mesh_parts: int = 4) -> list[LinkShape]:
    """The collision shapes: spheres and capsules as they are; meshes as their convex parts; the boxes of
    one link (e.g. a finger's pads) merged into one hull (conservative: it contains them), each with the
    capsule that contains it. ``mesh`` and ``mesh_parts``: see ``MESH_MODES`` and ``Robot.from_urdf``."""
    shapes: list[LinkShape] = []
    boxes: dict[tuple[str, int], list[np.ndarray]] = {}  # a link's box corners
    placeholders: list[int] = []
    for index, obj in enumerate(collision_model.geometryObjects):
        geometry = obj.geometry
        placement = obj.placement
        link = model.frames[obj.parentFrame].name if obj.parentFrame < len(model.frames) \
            else model.names[obj.parentJoint]
        joint = int(obj.parentJoint)
        if isinstance(geometry, coal.Capsule | coal.Sphere):
            half = np.array([0.0, 0.0, geometry.halfLength if isinstance(geometry, coal.Capsule) else 0.0])
            shapes.append(LinkShape(link, index, joint, placement.act(-half), placement.act(half),
                                    float(geometry.radius), True))
            continue
        for part in _convex_parts(obj, mesh, mesh_parts):
            local = np.array([placement.act(p) for p in part.points])
            if isinstance(geometry, coal.Box):
                group = boxes.setdefault((link, joint), [])
                group.append(local)
                if len(group) == 1:  # the link's first box: its place in the list, filled below
                    placeholders.append(len(shapes))
                    shapes.append(LinkShape(link, index, joint, local[0], local[0], 0.0, False))
                continue
            shapes.append(_hull_shape(mesh, link, index, joint, local, part.exact, obj.name))
    for k in placeholders:  # one hull over all the link's boxes
        shape = shapes[k]
        group = boxes[(shape.name, shape.joint)]
        shapes[k] = _hull_shape(mesh, shape.name, shape.geometry_index, shape.joint, np.concatenate(group),
                                len(group) == 1, shape.name)
    return shapes


def _hull_shape(mesh: str, link: str, index: int, joint: int, points: np.ndarray, exact: bool,
                name: str) -> LinkShape:
    hull = convex_part(points, exact, name)
    return LinkShape(link, index, joint, hull.a, hull.b, hull.radius, False,
                     None if mesh == "capsules" else hull)


def _convex_parts(obj: pin.GeometryObject, mesh: str, mesh_parts: int) -> list[ConvexPart]:
    """Convex parts of a box or mesh in its own frame (``mesh``: one of ``MESH_MODES``)."""
    geometry = obj.geometry
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, dtype=float)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        return [convex_part(corners, True, obj.name)]
    if isinstance(geometry, coal.BVHModelBase):
        vertices = np.array(geometry.vertices(), dtype=float).reshape(-1, 3)
        triangles = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i)
                                                           for i in range(geometry.num_tris))], dtype=np.int64)
        convex = mesh_is_convex(vertices, triangles)
        if convex or mesh != "parts":
            return [convex_part(vertices, convex, obj.name)]
        return [convex_part(v, False, obj.name) for v in convex_parts(vertices, triangles, mesh_parts)]
    if isinstance(geometry, coal.ConvexBase):
        return [convex_part(np.array(geometry.points(), dtype=float), True, obj.name)]
    raise InvalidInputError(f"collision shape {obj.name!r}: {type(geometry).__name__} is not supported "
                            "(spheres, cylinders, capsules, boxes and meshes are)")


def capsules_from_cylinders(geometry: pin.GeometryModel) -> pin.GeometryModel:
    """Replace every cylinder of a collision model by the capsule of the same radius and length."""
    for obj in geometry.geometryObjects:
        shape = obj.geometry
        if isinstance(shape, coal.Cylinder):
            obj.geometry = coal.Capsule(shape.radius, 2.0 * shape.halfLength)
        elif isinstance(shape, coal.Sphere | coal.Capsule) and shape.radius <= 0:
            raise InvalidInputError(f"collision shape {obj.name!r} has a non-positive radius")
    return geometry
