"""Real arms from example-robot-data (test extra) and the ``panda-shelf`` scenario.

``load_example_robot`` loads the Franka Panda (fingers locked, SRDF pairs skipped), the UR5 or the xArm7 with
their collision meshes. ``panda-shelf``: the Panda's tool moves in under a shelf board, between a side wall and
a ball; the distances are those of the Panda's convex collision meshes (exact).
"""

from __future__ import annotations

import site
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidInputError, TaskqpError, UnknownNameError
from ..robot import Robot
from ..scene import Box, Scene
from ..solvers.ik import inverse_kinematics
from ..tasks import PositionTask
from .base import ObstacleSpec, Scenario, register

#: URDF, SRDF, tool frame and controlled joints of the arms used here (paths below the package's robots/).
ARMS: dict[str, dict[str, Any]] = {
    "panda": {"urdf": "panda_description/urdf/panda.urdf", "srdf": "panda_description/srdf/panda.srdf",
              "tool": "panda_hand_tcp", "joints": [f"panda_joint{i}" for i in range(1, 8)]},
    "ur5": {"urdf": "ur_description/urdf/ur5_robot.urdf", "srdf": "ur_description/srdf/ur5.srdf", "tool": "tool0"},
    "xarm7": {"urdf": "xarm_description/urdf/xarm7.urdf", "tool": "link_eef"},
}


def example_robot_data_dir() -> Path:
    """The ``share`` folder holding ``example-robot-data/robots`` (pip package example-robot-data)."""
    roots = [Path(sys.prefix), *(Path(p) for p in site.getsitepackages())]
    for root in roots:
        for candidate in (root / "share", root / "cmeel.prefix" / "share",
                          *root.glob("lib/python*/site-packages/cmeel.prefix/share")):
            if (candidate / "example-robot-data" / "robots").is_dir():
                return candidate
    raise TaskqpError("example-robot-data is not installed: pip install example-robot-data (or taskqp[test])")


def load_example_robot(name: str, **options: Any) -> Robot:
    """An arm of ``ARMS`` from example-robot-data; ``options`` go to ``Robot.from_urdf`` (e.g. ``mesh=``)."""
    if name not in ARMS:
        raise UnknownNameError("example robot", name, list(ARMS))
    spec, share = ARMS[name], example_robot_data_dir()
    robots = share / "example-robot-data" / "robots"
    kwargs: dict[str, Any] = {"package_dirs": [share], "end_effectors": [spec["tool"]]}
    if "srdf" in spec:
        kwargs["srdf"] = robots / spec["srdf"]
    if "joints" in spec:
        kwargs["joints"] = spec["joints"]
    kwargs.update(options)
    return Robot.from_urdf(robots / spec["urdf"], **kwargs)


def write_mujoco_urdf(robot: Robot, path: Path) -> Path:
    """``robot``'s URDF as taskqp read it (absolute mesh paths) for MuJoCo: its locked joints made fixed and
    MuJoCo's compiler options (fixed tool links stay bodies, visuals discarded, radians) added; written to
    ``path``. MuJoCo then has the same joints as ``robot`` (e.g. for a mink comparison)."""
    if robot.urdf_xml is None:
        raise InvalidInputError(f"robot {robot.name!r} was not loaded by Robot.from_urdf: no URDF to write")
    root = ET.fromstring(robot.urdf_xml)
    for joint in root.iter("joint"):
        if joint.get("name") not in robot.joint_names and joint.get("type") != "fixed":
            joint.set("type", "fixed")
            for child in list(joint):
                if child.tag in ("limit", "axis", "mimic", "dynamics"):
                    joint.remove(child)
    ET.SubElement(ET.SubElement(root, "mujoco"), "compiler", discardvisual="true", fusestatic="false",
                  angle="radian")
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


@dataclass
class RealArmScenario(Scenario):
    """A ``Scenario`` on an example-robot-data arm: its tool frame, sphere and box obstacles."""

    tool: str = "panda_hand_tcp"
    boxes: list[tuple[str, tuple[float, float, float], tuple[float, float, float]]] = field(default_factory=list)

    def setup(self) -> tuple[Robot, Scene]:
        robot = load_example_robot(self.robot)
        boxes = [Box(size, position, name=name) for name, size, position in self.boxes]
        return robot, Scene([*(o.make() for o in self.obstacles), *boxes])

    def start_configuration(self, robot: Robot) -> np.ndarray:
        task = PositionTask(self.tool, gain=1.0, axes=self.axes)
        task.set_target(self.p1)
        return inverse_kinematics(robot, np.array(self.q_seed), [task])

    def stack(self, method: str, robot: Robot) -> tuple[PositionTask, list[Any], list[Any], dict[str, Any]]:
        ee, stack, constraints, options = super().stack(method, robot)
        ee.frame = self.tool
        return ee, stack, constraints, options


register(RealArmScenario(
    name="panda-shelf",
    description="Franka Panda (example-robot-data meshes): the tool reaches under a shelf board, between a side "
                "wall and a ball.",
    robot="panda",
    q_seed=(0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.8),
    p1=(0.35, 0.0, 0.30),
    p2=(0.65, 0.0, 0.28),
    obstacles=[ObstacleSpec("ball", 0.05, (0.5, 0.17, 0.33))],
    boxes=[("board", (0.3, 0.5, 0.02), (0.8, 0.0, 0.52)), ("wall", (0.4, 0.02, 0.5), (0.6, -0.28, 0.25))],
    axes="xyz",
    d_m=0.1,
    d_i=0.25,
    d_s=0.04,
    v_max=0.2,
    a_max=1.0,
    dt=0.01,
    gain=10.0,
    qp_damping=0.05,
    methods=("dls", "wqp", "hqp"),
    plane="xz",
    notes=["Distances of the Panda's collision meshes are exact (convex hulls, GJK); the board and the wall are "
           "boxes, the ball a sphere; the fingers are locked (closed)."],
))
