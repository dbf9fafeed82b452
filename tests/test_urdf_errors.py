"""Bad URDF input is refused with URDFError naming the element; meshes resolve by ROS conventions."""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq

_LINK = """<link name="{name}"><collision><origin xyz="0 0 0.1"/><geometry>{shape}</geometry></collision></link>"""
_JOINT = """<joint name="j{k}" type="revolute"><parent link="{parent}"/><child link="{child}"/>
<origin xyz="0 0 0.2"/><axis xyz="{axis}"/><limit lower="{lower}" upper="{upper}" velocity="{velocity}" effort="1"/>
</joint>"""


def _urdf(shape: str = '<cylinder radius="0.05" length="0.2"/>', lower: str = "-1", upper: str = "1",
          velocity: str = "1.0", name: str = "tiny", axis: str = "0 1 0") -> str:
    links = [_LINK.format(name="base", shape='<sphere radius="0.05"/>'), _LINK.format(name="l1", shape=shape),
             _LINK.format(name="l2", shape='<sphere radius="0.04"/>')]
    joints = [_JOINT.format(k=1, parent="base", child="l1", lower=lower, upper=upper, velocity=velocity, axis=axis),
              _JOINT.format(k=2, parent="l1", child="l2", lower="-1", upper="1", velocity="1", axis=axis)]
    return f'<robot name="{name}">{"".join(links)}{"".join(joints)}</robot>'


def _write(tmp_path, text: str, name: str = "arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("shape", "message"), [
    ('<cylinder radius="-0.05" length="0.2"/>', r"link 'l1'.*cylinder radius='-0.05'"),
    ('<cylinder radius="0.05" length="0"/>', r"link 'l1'.*cylinder length='0'"),
    ('<sphere radius="-1"/>', r"link 'l1'.*sphere radius='-1'"),
    ('<box size="0.1 -0.1 0.1"/>', r"link 'l1'.*box size="),
])
def test_non_positive_sizes_refused(tmp_path, shape, message):
    with pytest.raises(tq.URDFError, match=message):
        tq.Robot.from_urdf(_write(tmp_path, _urdf(shape)))


def test_lower_above_upper_refused(tmp_path):
    with pytest.raises(tq.URDFError, match=r"joint 'j1'.*lower must not exceed upper"):
        tq.Robot.from_urdf(_write(tmp_path, _urdf(lower="1", upper="-1")))


@pytest.mark.parametrize("velocity", ["0", "-2"])
def test_non_positive_velocity_limit_refused(tmp_path, velocity):
    with pytest.raises(tq.URDFError, match=rf"joint 'j1'.*velocity='{velocity}'.*must be positive"):
        tq.Robot.from_urdf(_write(tmp_path, _urdf(velocity=velocity)))


def test_missing_mesh_names_the_file_and_the_folders(tmp_path):
    path = _write(tmp_path, _urdf('<mesh filename="package://my_arm/meshes/l1.stl"/>'))
    with pytest.raises(tq.URDFError, match=r"link 'l1'.*package://my_arm/meshes/l1.stl.*searched in: .*"
                                           + str(tmp_path)):
        tq.Robot.from_urdf(path)
    with pytest.raises(tq.URDFError, match=r"meshes/none.stl"):
        tq.Robot.from_urdf(_write(tmp_path, _urdf('<mesh filename="meshes/none.stl"/>')))


def test_unreadable_mesh_names_the_file(tmp_path):
    (tmp_path / "broken.stl").write_bytes(b"\x00\x01 this is not a mesh")
    with pytest.raises(tq.URDFError, match=r"broken.stl"):
        tq.Robot.from_urdf(_write(tmp_path, _urdf('<mesh filename="broken.stl"/>')))


def test_missing_tool_frame_refused(tmp_path):
    with pytest.raises(tq.URDFError, match=r"tool frame 'flange' does not exist; frames: .*l2"):
        tq.Robot.from_urdf(_write(tmp_path, _urdf()), end_effectors=["flange"])


def _cube_stl(path) -> None:
    """An ASCII STL of a 0.1 m cube centred at the origin."""
    corners = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.05, 0.05) for z in (-0.05, 0.05)])
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
             (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    lines = ["solid cube"]
    for face in faces:
        lines += ["facet normal 0 0 0", "outer loop", *(f"vertex {' '.join(map(str, corners[i]))}" for i in face),
                  "endloop", "endfacet"]
    path.write_text("\n".join([*lines, "endsolid cube"]))


def test_mesh_paths_resolve_like_ros(tmp_path):
    """package:// from a package folder beside the URDF's package, and paths relative to the URDF's folder;
    the robot is named after <robot name>, and a mesh link has an exact hull."""
    package = tmp_path / "ws" / "my_arm"
    (package / "meshes").mkdir(parents=True)
    (package / "urdf").mkdir()
    _cube_stl(package / "meshes" / "l1.stl")
    by_package = _write(package / "urdf", _urdf('<mesh filename="package://my_arm/meshes/l1.stl"/>', name="mine"))
    robot = tq.Robot.from_urdf(by_package)
    assert robot.name == "mine"
    hull = next(s.hull for s in robot.links if s.name == "l1")
    assert hull is not None and hull.exact and len(hull.points) == 8
    relative = _write(package / "urdf", _urdf('<mesh filename="../meshes/l1.stl"/>'), "relative.urdf")
    assert tq.Robot.from_urdf(relative).name == "tiny"


def test_locked_joint_and_singular_home(tmp_path):
    path = _write(tmp_path, _urdf())
    robot = tq.Robot.from_urdf(path, joints=["j1"], locked={"j2": 0.3})
    assert robot.joint_names == ["j1"]
    with pytest.raises(tq.URDFError, match="joint 'nope' does not exist"):
        tq.Robot.from_urdf(path, joints=["nope"])
    with pytest.raises(tq.URDFError, match="outside its limits"):
        tq.Robot.from_urdf(path, joints=["j1"], locked={"j2": 2.0})
    # two joints about the same vertical axis, the tool on it: their Jacobian columns are equal
    on_axis = _write(tmp_path, _urdf(axis="0 0 1"), "on_axis.urdf")
    with pytest.raises(tq.InvalidInputError, match="q_home is singular for tool frame 'l2'"):
        tq.Robot.from_urdf(on_axis, end_effectors=["l2"], q_home=np.zeros(2))
