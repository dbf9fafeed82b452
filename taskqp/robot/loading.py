"""From a parsed URDF to the model taskqp controls: locked joints removed, adjacent links paired, meshes named."""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ..exceptions import URDFError


def unreadable_mesh(meshes: list[Path]) -> str:
    """The first collision mesh coal cannot read, named (or a general message)."""
    loader = coal.MeshLoader()
    for mesh in meshes:
        try:
            loader.load(str(mesh), np.ones(3))
        except (RuntimeError, ValueError, OSError) as exc:
            return f"mesh {str(mesh)!r} cannot be read: {exc}"
    return "a collision shape cannot be built"


def lock_joints(model: pin.Model, geometry: pin.GeometryModel, joints: list[str] | None,
                 locked: dict[str, float] | None, path: Path
                 ) -> tuple[pin.Model, pin.GeometryModel, dict[str, float]]:
    """The reduced model in which only ``joints`` move; the others fixed at ``locked`` (or the clipped neutral)."""
    names = [model.names[j] for j in range(1, model.njoints)]
    locked = dict(locked or {})
    for joint in [*(joints or []), *locked]:
        if joint not in names:
            raise URDFError(f"{path.name}: joint {joint!r} does not exist; joints: {', '.join(names)}")
    if joints is None and not locked:
        return model, geometry, {}
    moving = set(joints) if joints is not None else set(names) - set(locked)
    reference = np.clip(pin.neutral(model), model.lowerPositionLimit, model.upperPositionLimit)
    fixed: dict[str, float] = {}
    for j in range(1, model.njoints):
        name = model.names[j]
        if name in moving:
            continue
        jm = model.joints[j]
        if jm.nq != 1:
            raise URDFError(f"{path.name}: joint {name!r} has {jm.nq} coordinates: only 1-DOF joints can be locked")
        value = float(locked.get(name, reference[jm.idx_q]))
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if not lo - 1e-12 <= value <= hi + 1e-12:
            raise URDFError(f"{path.name}: locked value {value} of joint {name!r} is outside its limits [{lo}, {hi}]")
        reference[jm.idx_q] = fixed[name] = value
    ids = [model.getJointId(n) for n in fixed]
    reduced, reduced_geometry = pin.buildReducedModel(model, geometry, ids, reference)
    return reduced, reduced_geometry, fixed


def adjacent_links(model: pin.Model) -> set[frozenset[str]]:
    """Body-frame name pairs on the same joint or on a joint and its parent (never checked for self-collision)."""
    bodies: dict[int, list[str]] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY:
            bodies.setdefault(int(frame.parentJoint), []).append(frame.name)
    pairs = set()
    for joint, names in bodies.items():
        near = names + bodies.get(int(model.parents[joint]), []) if joint > 0 else names
        pairs |= {frozenset((a, b)) for a in names for b in near if a != b}
    return pairs

