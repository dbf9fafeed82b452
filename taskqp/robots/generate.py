"""Generate the bundled robot URDFs of taskqp (planar3/4/5, lwr, dual_lwr) from the parameters below.

Run from anywhere (pure Python, numpy only):

    python taskqp/robots/generate.py            # (re)write the five .urdf files next to this script
    python taskqp/robots/generate.py --check    # exit 1 if a file on disk differs from what would be written

The .urdf files are generated output: edit the parameters here, never the files, and commit both.
``tests/test_robot_files.py`` checks that the files on disk equal ``render(name)``.

Conventions shared by all files
- Units: metres, radians, kilograms.  Every joint frame is world-aligned in the zero configuration
  (no rpy on joints), so the joint axes below read directly in the world frame at q = 0.
- Collision geometry is primitive only: ``<cylinder>`` and ``<sphere>``; no ``<capsule>`` (pinocchio's
  URDF parser does not read it).  A URDF cylinder's axis is its local z; cylinders along x get
  rpy = (0, pi/2, 0).  Visual elements mirror the collision ones (with a colour).
- Static links (``base``, ``lwr_link_0``) carry no collision geometry: obstacle avoidance cannot move
  them, and every shape multiplies the number of distance pairs.  Each moving link has exactly one shape.
- Every link has a small, valid ``<inertial>`` (solid-body inertia of its shape) so MuJoCo accepts the
  file; the fixed tool links get a token 1 g point-like inertia.
- Every file holds ``<mujoco><compiler discardvisual="true" fusestatic="false" angle="radian"/></mujoco>``
  so ``mujoco.MjModel.from_xml_path`` loads it with the fixed tool link kept as a body named like the
  pinocchio frame ("ee", "left_ee", "right_ee").  pinocchio ignores the element.

Planar arms (planarN): base link ``base`` at the origin, revolute joints ``joint1..jointN`` about +z,
links ``link1..linkN``; link i extends along its local x by L_i (joint i+1 sits at x = L_i in link i),
a fixed joint ``ee_joint`` places the tool link ``ee`` at the end of the last link.  One cylinder of
radius 0.04 m per link, from its joint to the next.  Limits: +-170 deg, 2.0 rad/s, 10 rad/s², 10 N m.

LWR (KUKA LWR4-like, 7 DOF), standard DH: d1 = 0.31, d3 = 0.40, d5 = 0.39, d7 = 0.078 m,
alpha = (+90, -90, -90, +90, +90, -90, 0) deg, so at q = 0 the arm points straight up (+z) and the
joint axes are z, -y, z, +y, z, -y, z (as in the common kuka_lwr ROS description).  Layout along z at q = 0:
    lwr_link_0 (fixed base housing, 0 .. 0.11) -- lwr_joint_1 at 0.11 -- lwr_link_1 (cylinder, 0.11 .. 0.31)
    -- lwr_joint_2 at 0.31 (shoulder) = lwr_joint_3 -- lwr_link_2 (sphere at the shoulder)
    -- lwr_link_3 (cylinder, 0.31 .. 0.71) -- lwr_joint_4 at 0.71 (elbow) = lwr_joint_5
    -- lwr_link_4 (sphere at the elbow) -- lwr_link_5 (cylinder, 0.71 .. 1.10) -- lwr_joint_6 at 1.10
    (wrist) = lwr_joint_7 -- lwr_link_6 (sphere at the wrist) -- lwr_link_7 (cylinder, 1.10 .. 1.178)
    -- fixed lwr_ee_joint -- ee at 1.178 (flange, d7 past the wrist centre along the last axis).
Joints 3, 5, 7 sit at the same point as joints 2, 4, 6 (they rotate about the segment axis, so where they
sit along it does not change the kinematics); links 2, 4, 6 are the knuckles carrying the joint spheres,
so each sphere + cylinder pair forms a capsule-like cover of the arm: 4 cylinders + 3 spheres = 7 shapes.
Limits: +-170 deg (joints 1, 3, 5, 7), +-120 deg (2, 4, 6); velocity limits of the real arm
(1.92, 1.92, 2.23, 2.23, 3.56, 3.14, 3.14) rad/s; effort (176, 176, 100, 100, 100, 38, 38) N m.
Acceleration limits (12, 12, 14, 14, 22, 20, 20) rad/s²: assumed, KUKA publishes none for the LWR4; each joint
reaches its velocity limit in about 0.16 s, and they are within the values published for arms of this class
(the Franka Panda's are 7.5-20 rad/s²).

URDF has no acceleration field: the limits are stated here (``ACCELERATION_LIMITS``), written into each file's
comment, and ``taskqp.load_robot`` sets ``robot.a_max`` from ``acceleration_limits(name)``.

Dual LWR: a static torso link ``base`` at the origin with two upright LWRs mounted by fixed joints
``left_mount`` at (0, +0.3, 0) and ``right_mount`` at (0, -0.3, 0) (left = +y, looking along +x).
Every arm joint and link name gets the prefix ``left_`` / ``right_`` (``left_lwr_joint_1``,
``left_lwr_link_0``, ..., tool links ``left_ee``, ``right_ee``): 14 joints, 14 collision shapes.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

DEG = math.pi / 180.0

MUJOCO_ELEMENT = '<mujoco><compiler discardvisual="true" fusestatic="false" angle="radian"/></mujoco>'

# ---------------------------------------------------------------------------------------------------
# Parameters (the documented values; README.md beside this file repeats them)
# ---------------------------------------------------------------------------------------------------
PLANAR_LENGTHS: dict[str, tuple[float, ...]] = {
    "planar3": (0.5, 0.5, 0.5),  # reach 1.5 m
    "planar4": (0.4, 0.4, 0.4, 0.4),  # reach 1.6 m
    "planar5": (0.35, 0.35, 0.35, 0.35, 0.35),  # reach 1.75 m (paper Fig. 2 arm)
}
PLANAR_RADIUS = 0.04  # m, collision cylinder radius
PLANAR_LINK_MASS = 1.0  # kg
PLANAR_Q_LIMIT = 170.0 * DEG  # rad, symmetric
PLANAR_V_LIMIT = 2.0  # rad/s
PLANAR_A_LIMIT = 10.0  # rad/s², reaches the velocity limit in 0.2 s
PLANAR_EFFORT = 10.0  # N m

LWR_D1, LWR_D3, LWR_D5, LWR_D7 = 0.31, 0.40, 0.39, 0.078  # m, DH offsets
LWR_BASE_HEIGHT = 0.11  # m, height of joint 1 above the mounting plate (fixed base housing)
LWR_AXES = ((0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1))
LWR_Q_LIMITS = tuple(d * DEG for d in (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0))  # rad, +-
LWR_V_LIMITS = (1.92, 1.92, 2.23, 2.23, 3.56, 3.14, 3.14)  # rad/s
LWR_A_LIMITS = (12.0, 12.0, 14.0, 14.0, 22.0, 20.0, 20.0)  # rad/s², assumed (see the module docstring)
LWR_EFFORTS = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)  # N m
LWR_RADIUS = 0.065  # m, cylinders of links 1, 3, 5 and spheres of links 2, 4, 6
LWR_FLANGE_RADIUS = 0.05  # m, cylinder of link 7
LWR_MASSES = (2.0, 2.7, 2.7, 2.7, 2.7, 2.7, 1.7, 0.3)  # kg, lwr_link_0 .. lwr_link_7

DUAL_MOUNT_Y = 0.3  # m, arms at y = +0.3 (left) and -0.3 (right)
TORSO_MASS = 10.0  # kg

TOOL_MASS = 1e-3  # kg, token inertia of the fixed tool links

ROBOTS = ("planar3", "planar4", "planar5", "lwr", "dual_lwr")

#: Joint acceleration limits (rad/s²) per robot, in joint order.
ACCELERATION_LIMITS: dict[str, tuple[float, ...]] = {
    **{name: (PLANAR_A_LIMIT,) * len(lengths) for name, lengths in PLANAR_LENGTHS.items()},
    "lwr": LWR_A_LIMITS,
    "dual_lwr": LWR_A_LIMITS + LWR_A_LIMITS,
}


def acceleration_limits(name: str) -> tuple[float, ...]:
    """The joint acceleration limits (rad/s²) of the bundled robot ``name``, in joint order."""
    if name not in ACCELERATION_LIMITS:
        raise KeyError(f"unknown robot {name!r}; valid names: {', '.join(ROBOTS)}")
    return ACCELERATION_LIMITS[name]

# colours of the visual elements (rgba)
COLOR_LINK = "0.95 0.55 0.1 1"
COLOR_JOINT = "0.3 0.3 0.35 1"


# ---------------------------------------------------------------------------------------------------
# A tiny URDF model: links with one optional primitive shape, joints
# ---------------------------------------------------------------------------------------------------
@dataclass
class Shape:
    """A primitive: kind "cylinder" (axis along ``axis``: "x" or "z") or "sphere", centred at xyz."""

    kind: str
    radius: float
    xyz: tuple[float, float, float]
    length: float = 0.0
    axis: str = "z"


@dataclass
class Link:
    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]  # ixx, iyy, izz about the com, principal axes = link axes
    shape: Shape | None = None
    color: str = COLOR_LINK


@dataclass
class Joint:
    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[int, int, int] = (0, 0, 1)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0


@dataclass
class Robot:
    name: str
    comment: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)


def _num(x: float) -> str:
    """Shortest text that reads back as the same float (no -0)."""
    x = float(x)
    if x == 0.0:
        return "0"
    s = repr(x)
    return s[:-2] if s.endswith(".0") else s


def _z(*parts: float) -> str:
    """Sum of lengths, printed without float noise (0.31 + 0.4 -> 0.71)."""
    return _num(round(sum(parts), 12))


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _shape_inertia(shape: Shape, mass: float) -> tuple[float, float, float]:
    """Principal inertia (ixx, iyy, izz) of a solid cylinder or sphere about its centre, kg m^2."""
    r = shape.radius
    if shape.kind == "sphere":
        i = 0.4 * mass * r * r
        return (i, i, i)
    axial = 0.5 * mass * r * r
    transverse = mass * (3.0 * r * r + shape.length**2) / 12.0
    if shape.axis == "x":
        return (axial, transverse, transverse)
    return (transverse, transverse, axial)


def _solid_link(name: str, mass: float, shape: Shape, color: str = COLOR_LINK) -> Link:
    return Link(name, mass, shape.xyz, _shape_inertia(shape, mass), shape, color)


def _massive_link(name: str, mass: float, proxy: Shape) -> Link:
    """A link without collision geometry whose inertia is that of ``proxy``."""
    return Link(name, mass, proxy.xyz, _shape_inertia(proxy, mass), None)


def _tool_link(name: str) -> Link:
    i = 0.4 * TOOL_MASS * 0.01**2
    return Link(name, TOOL_MASS, (0.0, 0.0, 0.0), (i, i, i), None)


def _geometry_xml(shape: Shape) -> tuple[str, str]:
    """(origin element, geometry element) of a shape."""
    rpy = (0.0, math.pi / 2, 0.0) if (shape.kind == "cylinder" and shape.axis == "x") else (0.0, 0.0, 0.0)
    origin = f'<origin xyz="{_vec(shape.xyz)}" rpy="{_vec(rpy)}"/>'
    if shape.kind == "sphere":
        geom = f'<sphere radius="{_num(shape.radius)}"/>'
    elif shape.kind == "cylinder":
        geom = f'<cylinder radius="{_num(shape.radius)}" length="{_num(shape.length)}"/>'
    else:  # pragma: no cover - programming error
        raise ValueError(f"unknown shape kind {shape.kind!r}")
    return origin, geom


def _link_xml(link: Link) -> list[str]:
    ixx, iyy, izz = link.inertia
    out = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{_vec(link.com)}" rpy="0 0 0"/>',
        f'      <mass value="{_num(link.mass)}"/>',
        f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" izz="{_num(izz)}"/>',
        "    </inertial>",
    ]
    if link.shape is not None:
        origin, geom = _geometry_xml(link.shape)
        out += [
            "    <visual>",
            f"      {origin}",
            f"      <geometry>{geom}</geometry>",
            f'      <material name="{link.name}_color"><color rgba="{link.color}"/></material>',
            "    </visual>",
            "    <collision>",
            f"      {origin}",
            f"      <geometry>{geom}</geometry>",
            "    </collision>",
        ]
    out.append("  </link>")
    return out


def _joint_xml(joint: Joint) -> list[str]:
    out = [
        f'  <joint name="{joint.name}" type="{joint.kind}">',
        f'    <parent link="{joint.parent}"/>',
        f'    <child link="{joint.child}"/>',
        f'    <origin xyz="{_vec(joint.xyz)}" rpy="0 0 0"/>',
    ]
    if joint.kind == "revolute":
        out += [
            f'    <axis xyz="{_vec(joint.axis)}"/>',
            f'    <limit lower="{_num(joint.lower)}" upper="{_num(joint.upper)}" '
            f'effort="{_num(joint.effort)}" velocity="{_num(joint.velocity)}"/>',
        ]
    out.append("  </joint>")
    return out


def to_urdf(robot: Robot) -> str:
    """The URDF text of ``robot``: links first, then joints, in tree order."""
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by taskqp/robots/generate.py: do not edit by hand; change the generator and re-run it.",
        *(f"     {line}".rstrip() for line in robot.comment.strip().splitlines()),
        "-->",
        f'<robot name="{robot.name}">',
        f"  {MUJOCO_ELEMENT}",
    ]
    for link in robot.links:
        lines += _link_xml(link)
    for joint in robot.joints:
        lines += _joint_xml(joint)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------
# The robots
# ---------------------------------------------------------------------------------------------------
def planar(name: str, lengths: tuple[float, ...]) -> Robot:
    """Serial planar arm in the xy plane, revolute joints about z, base at the origin."""
    n = len(lengths)
    table = ", ".join(f"L{i + 1} = {_num(L)}" for i, L in enumerate(lengths))
    comment = f"""
{name}: {n}-DOF planar arm in the xy plane, base link "base" at the origin.
Revolute joints joint1..joint{n} about +z, links link1..link{n}; link i extends along its local x by L_i:
{table} m (reach {_z(*lengths)} m).  Fixed joint ee_joint puts tool link "ee" at the tip.
Limits: +-170 deg = +-{_num(PLANAR_Q_LIMIT)} rad, {_num(PLANAR_V_LIMIT)} rad/s, {_num(PLANAR_A_LIMIT)} rad/s^2
(acceleration: not a URDF field; taskqp's robot.a_max).
Collision: one cylinder (radius {_num(PLANAR_RADIUS)} m) per link, {n} shapes.
"""
    robot = Robot(name, comment)
    base_proxy = Shape("sphere", 0.05, (0.0, 0.0, 0.0))
    robot.links.append(_massive_link("base", PLANAR_LINK_MASS, base_proxy))
    parent, offset = "base", 0.0
    for i, L in enumerate(lengths, start=1):
        shape = Shape("cylinder", PLANAR_RADIUS, (L / 2.0, 0.0, 0.0), length=L, axis="x")
        robot.links.append(_solid_link(f"link{i}", PLANAR_LINK_MASS, shape))
        robot.joints.append(
            Joint(f"joint{i}", "revolute", parent, f"link{i}", (offset, 0.0, 0.0), (0, 0, 1),
                  -PLANAR_Q_LIMIT, PLANAR_Q_LIMIT, PLANAR_V_LIMIT, PLANAR_EFFORT)
        )
        parent, offset = f"link{i}", L
    robot.links.append(_tool_link("ee"))
    robot.joints.append(Joint("ee_joint", "fixed", parent, "ee", (offset, 0.0, 0.0)))
    return robot


def _lwr_parts(prefix: str = "") -> tuple[list[Link], list[Joint]]:
    """Links and joints of one LWR whose base link is ``{prefix}lwr_link_0``, tool link ``{prefix}ee``."""
    p = prefix
    r, rf = LWR_RADIUS, LWR_FLANGE_RADIUS
    seg1 = LWR_D1 - LWR_BASE_HEIGHT
    m = LWR_MASSES
    links = [
        _massive_link(f"{p}lwr_link_0", m[0],
                      Shape("cylinder", r, (0.0, 0.0, LWR_BASE_HEIGHT / 2.0), length=LWR_BASE_HEIGHT)),
        _solid_link(f"{p}lwr_link_1", m[1], Shape("cylinder", r, (0.0, 0.0, seg1 / 2.0), length=seg1)),
        _solid_link(f"{p}lwr_link_2", m[2], Shape("sphere", r, (0.0, 0.0, 0.0)), COLOR_JOINT),
        _solid_link(f"{p}lwr_link_3", m[3], Shape("cylinder", r, (0.0, 0.0, LWR_D3 / 2.0), length=LWR_D3)),
        _solid_link(f"{p}lwr_link_4", m[4], Shape("sphere", r, (0.0, 0.0, 0.0)), COLOR_JOINT),
        _solid_link(f"{p}lwr_link_5", m[5], Shape("cylinder", r, (0.0, 0.0, LWR_D5 / 2.0), length=LWR_D5)),
        _solid_link(f"{p}lwr_link_6", m[6], Shape("sphere", r, (0.0, 0.0, 0.0)), COLOR_JOINT),
        _solid_link(f"{p}lwr_link_7", m[7], Shape("cylinder", rf, (0.0, 0.0, LWR_D7 / 2.0), length=LWR_D7)),
        _tool_link(f"{p}ee"),
    ]
    # offset of joint i's origin from joint i-1's (joint 1: from the base link), along z at q = 0
    offsets = (LWR_BASE_HEIGHT, seg1, 0.0, LWR_D3, 0.0, LWR_D5, 0.0)
    joints = [
        Joint(f"{p}lwr_joint_{i + 1}", "revolute", f"{p}lwr_link_{i}", f"{p}lwr_link_{i + 1}",
              (0.0, 0.0, offsets[i]), LWR_AXES[i], -LWR_Q_LIMITS[i], LWR_Q_LIMITS[i],
              LWR_V_LIMITS[i], LWR_EFFORTS[i])
        for i in range(7)
    ]
    joints.append(Joint(f"{p}lwr_ee_joint", "fixed", f"{p}lwr_link_7", f"{p}ee", (0.0, 0.0, LWR_D7)))
    return links, joints


_LWR_TABLE = f"""
DH (standard): d1 = {_num(LWR_D1)}, d3 = {_num(LWR_D3)}, d5 = {_num(LWR_D5)}, d7 = {_num(LWR_D7)} m,
alpha = (+90, -90, -90, +90, +90, -90, 0) deg.  At q = 0 the arm points straight up (+z), the tool at
z = d1 + d3 + d5 + d7; joint axes at q = 0: z, -y, z, +y, z, -y, z.  Joint origins (z at q = 0):
j1 {_num(LWR_BASE_HEIGHT)}, j2 = j3 {_z(LWR_D1)} (shoulder), j4 = j5 {_z(LWR_D1, LWR_D3)} (elbow),
j6 = j7 {_z(LWR_D1, LWR_D3, LWR_D5)} (wrist), tool {_z(LWR_D1, LWR_D3, LWR_D5, LWR_D7)}.
Limits: +-170 deg (joints 1, 3, 5, 7), +-120 deg (2, 4, 6);
velocity {", ".join(_num(v) for v in LWR_V_LIMITS)} rad/s;
acceleration {", ".join(_num(a) for a in LWR_A_LIMITS)} rad/s^2 (not a URDF field; taskqp's robot.a_max).
Collision (7 shapes, one per moving link): cylinders on links 1 (z {_num(LWR_BASE_HEIGHT)}..{_num(LWR_D1)}),
3 (upper arm), 5 (forearm) of radius {_num(LWR_RADIUS)} m and 7 (flange, radius {_num(LWR_FLANGE_RADIUS)} m);
spheres of radius {_num(LWR_RADIUS)} m on the knuckle links 2, 4, 6 (shoulder, elbow, wrist centres).
The fixed base lwr_link_0 has no collision geometry.
"""


def lwr() -> Robot:
    """KUKA LWR4-like 7-DOF arm, base ``lwr_link_0`` at the origin, tool link ``ee`` at the flange."""
    comment = (
        'lwr: 7-DOF KUKA LWR4-like arm. Joints lwr_joint_1..lwr_joint_7, links lwr_link_0 (fixed base)'
        ' .. lwr_link_7,\nfixed joint lwr_ee_joint to the tool link "ee" at the flange.' + _LWR_TABLE
    )
    robot = Robot("lwr", comment)
    robot.links, robot.joints = _lwr_parts()
    return robot


def dual_lwr() -> Robot:
    """Two LWRs side by side on a static torso ``base``: left at y = +0.3 m, right at y = -0.3 m."""
    y = _num(DUAL_MOUNT_Y)
    comment = (
        f'dual_lwr: two lwr arms on a static torso link "base" at the origin, mounted upright by fixed\n'
        f"joints left_mount at (0, +{y}, 0) and right_mount at (0, -{y}, 0) (left = +y looking along +x).\n"
        "Every arm joint/link name is prefixed left_ / right_ (left_lwr_joint_1, left_lwr_link_0, ...);\n"
        "tool links left_ee, right_ee.  14 revolute joints, 14 collision shapes (7 per arm).\n"
        "Each arm:" + _LWR_TABLE
    )
    robot = Robot("dual_lwr", comment)
    torso = Shape("cylinder", 0.15, (0.0, 0.0, -0.15), length=0.3)
    robot.links.append(_massive_link("base", TORSO_MASS, torso))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        links, joints = _lwr_parts(f"{side}_")
        robot.links += links
        robot.joints.append(Joint(f"{side}_mount", "fixed", "base", f"{side}_lwr_link_0",
                                  (0.0, sign * DUAL_MOUNT_Y, 0.0)))
        robot.joints += joints
    return robot


def build(name: str) -> Robot:
    """The robot model called ``name`` (one of ``ROBOTS``)."""
    if name in PLANAR_LENGTHS:
        return planar(name, PLANAR_LENGTHS[name])
    if name == "lwr":
        return lwr()
    if name == "dual_lwr":
        return dual_lwr()
    raise KeyError(f"unknown robot {name!r}; valid names: {', '.join(ROBOTS)}")


def render(name: str) -> str:
    """The URDF text of the bundled robot ``name``."""
    return to_urdf(build(name))


def path_of(name: str) -> Path:
    return HERE / f"{name}.urdf"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare the files on disk, exit 1 if stale")
    args = parser.parse_args(argv)
    stale = []
    for name in ROBOTS:
        text, path = render(name), path_of(name)
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(path.name)
        else:
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        print(f"stale (re-run taskqp/robots/generate.py): {', '.join(stale)}", file=sys.stderr)
        return 1
    return 0


def limits(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q_min, q_max, v_max) of the robot ``name`` in its joint order (rad, rad, rad/s)."""
    joints = [j for j in build(name).joints if j.kind == "revolute"]
    return (np.array([j.lower for j in joints]), np.array([j.upper for j in joints]),
            np.array([j.velocity for j in joints]))


if __name__ == "__main__":
    raise SystemExit(main())
