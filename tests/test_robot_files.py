"""The bundled URDFs in taskqp/robots/: up to date with taskqp/robots/generate.py, loadable by pinocchio and MuJoCo,
the same kinematics in both, the documented dimensions, limits and collision shapes."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

coal = pytest.importorskip("coal")

ROBOTS_DIR = Path(__file__).resolve().parents[1] / "taskqp" / "robots"
ROBOTS = ("planar3", "planar4", "planar5", "lwr", "dual_lwr")

# The documented values (taskqp/robots/README.md), written out here independently of the generator.
DEG = math.pi / 180.0
PLANAR_LENGTHS = {"planar3": [0.5] * 3, "planar4": [0.4] * 4, "planar5": [0.35] * 5}
LWR_JOINTS = [f"lwr_joint_{i}" for i in range(1, 8)]
LWR_Q_MAX = np.array([170, 120, 170, 120, 170, 120, 170]) * DEG
LWR_V_MAX = np.array([1.92, 1.92, 2.23, 2.23, 3.56, 3.14, 3.14])
LWR_SHAPES = ["Cylinder", "Sphere", "Cylinder", "Sphere", "Cylinder", "Sphere", "Cylinder"]
LWR_TOOL_HEIGHT = 0.31 + 0.40 + 0.39 + 0.078


def expected(name: str) -> dict:
    """Joint names, tool frames, limits and collision shapes (kind per moving link) of robot ``name``."""
    if name in PLANAR_LENGTHS:
        n = len(PLANAR_LENGTHS[name])
        return {
            "joints": [f"joint{i}" for i in range(1, n + 1)],
            "tools": ["ee"],
            "q_max": np.full(n, 170 * DEG),
            "v_max": np.full(n, 2.0),
            "shapes": {f"link{i}": "Cylinder" for i in range(1, n + 1)},
        }
    if name == "lwr":
        return {
            "joints": LWR_JOINTS,
            "tools": ["ee"],
            "q_max": LWR_Q_MAX,
            "v_max": LWR_V_MAX,
            "shapes": {f"lwr_link_{i}": LWR_SHAPES[i - 1] for i in range(1, 8)},
        }
    assert name == "dual_lwr"
    sides = ("left_", "right_")
    return {
        "joints": [s + j for s in sides for j in LWR_JOINTS],
        "tools": ["left_ee", "right_ee"],
        "q_max": np.concatenate([LWR_Q_MAX, LWR_Q_MAX]),
        "v_max": np.concatenate([LWR_V_MAX, LWR_V_MAX]),
        "shapes": {f"{s}lwr_link_{i}": LWR_SHAPES[i - 1] for s in sides for i in range(1, 8)},
    }


def path_of(name: str) -> str:
    return str(ROBOTS_DIR / f"{name}.urdf")


def load_pin(name: str):
    model = pin.buildModelFromUrdf(path_of(name))
    geom = pin.buildGeomFromUrdf(model, path_of(name), pin.COLLISION)
    return model, geom


def random_configurations(model, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(count, model.nq))


def load_generator():
    spec = importlib.util.spec_from_file_location("_taskqp_robot_generator", ROBOTS_DIR / "generate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------------------------------------
# The files are the generator's output
# --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
def test_file_matches_generator(name):
    gen = load_generator()
    assert Path(path_of(name)).read_text() == gen.render(name), "stale file: run python taskqp/robots/generate.py"


def test_generator_check_mode_passes():
    assert load_generator().main(["--check"]) == 0


@pytest.mark.parametrize("name", ROBOTS)
def test_file_holds_mujoco_compiler_element_and_no_capsule(name):
    text = Path(path_of(name)).read_text()
    assert '<mujoco><compiler discardvisual="true" fusestatic="false" angle="radian"/></mujoco>' in text
    assert "<capsule" not in text


# --------------------------------------------------------------------------------------------------------
# pinocchio
# --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
def test_pinocchio_loads_names_and_tool_frames(name):
    exp = expected(name)
    model, _ = load_pin(name)
    assert model.nq == model.nv == len(exp["joints"])
    assert list(model.names)[1:] == exp["joints"]
    for tool in exp["tools"]:
        assert model.existFrame(tool), f"{name}: no frame {tool}"
        assert model.frames[model.getFrameId(tool)].type == pin.FrameType.BODY


@pytest.mark.parametrize("name", ROBOTS)
def test_pinocchio_limits_equal_documented(name):
    exp = expected(name)
    model, _ = load_pin(name)
    np.testing.assert_allclose(model.upperPositionLimit, exp["q_max"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.lowerPositionLimit, -exp["q_max"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.velocityLimit, exp["v_max"], rtol=0, atol=1e-12)
    assert np.all(model.effortLimit > 0)


@pytest.mark.parametrize("name", ROBOTS)
def test_collision_geometry_one_primitive_per_moving_link(name):
    exp = expected(name)
    model, geom = load_pin(name)
    assert geom.ngeoms == len(exp["shapes"])
    got = {model.frames[g.parentFrame].name: type(g.geometry).__name__ for g in geom.geometryObjects}
    assert got == exp["shapes"]
    for g in geom.geometryObjects:
        assert isinstance(g.geometry, (coal.Cylinder, coal.Sphere))
        assert g.parentJoint > 0, f"{g.name} is on a static link"


def test_lwr_has_70_pairs_with_10_obstacles():
    _, geom = load_pin("lwr")
    assert geom.ngeoms * 10 == 70


@pytest.mark.parametrize("name", ROBOTS)
def test_every_link_has_positive_inertia(name):
    model, _ = load_pin(name)
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        assert inertia.mass > 0
        assert np.all(np.linalg.eigvalsh(inertia.inertia) > 0)


# --------------------------------------------------------------------------------------------------------
# Dimensions at q = 0 and against the published kinematics
# --------------------------------------------------------------------------------------------------------
def tool_poses(model, q) -> dict[str, pin.SE3]:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return {
        f.name: data.oMf[i].copy() for i, f in enumerate(model.frames) if f.name in ("ee", "left_ee", "right_ee")
    }


@pytest.mark.parametrize("name", list(PLANAR_LENGTHS))
def test_planar_tool_at_zero_is_sum_of_lengths(name):
    model, _ = load_pin(name)
    pose = tool_poses(model, np.zeros(model.nq))["ee"]
    np.testing.assert_allclose(pose.translation, [sum(PLANAR_LENGTHS[name]), 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", list(PLANAR_LENGTHS))
def test_planar_arm_stays_in_the_xy_plane(name):
    model, geom = load_pin(name)
    gdata = geom.createData()
    data = model.createData()
    for q in random_configurations(model, 20, seed=1):
        pin.framesForwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        for frame in data.oMf:
            assert abs(frame.translation[2]) < 1e-12
            np.testing.assert_allclose(frame.rotation[:, 2], [0, 0, 1], atol=1e-12)
        for oMg in gdata.oMg:  # cylinders lie in the plane
            assert abs(oMg.translation[2]) < 1e-12 and abs(oMg.rotation[2, 2]) < 1e-12
        # the tool position is the sum of the link vectors at the cumulative angles
        angles = np.cumsum(q)
        lengths = np.array(PLANAR_LENGTHS[name])
        tip = [np.sum(lengths * np.cos(angles)), np.sum(lengths * np.sin(angles)), 0.0]
        np.testing.assert_allclose(data.oMf[model.getFrameId("ee")].translation, tip, atol=1e-12)


def test_planar5_reaches_the_fig2_line_with_redundancy():
    model, _ = load_pin("planar5")
    reach = sum(PLANAR_LENGTHS["planar5"])
    corners = np.array([[1.0, -0.5], [1.0, 0.5]])
    assert 1.6 <= reach <= 2.0 and np.all(np.linalg.norm(corners, axis=1) < reach - 0.3)
    assert model.nq - 2 >= 3  # three spare DOFs for a planar position task


def test_lwr_tool_straight_up_at_zero():
    model, _ = load_pin("lwr")
    pose = tool_poses(model, np.zeros(7))["ee"]
    np.testing.assert_allclose(pose.translation, [0.0, 0.0, LWR_TOOL_HEIGHT], atol=1e-12)
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-12)
    assert abs(LWR_TOOL_HEIGHT - 1.178) < 1e-12


def test_dual_lwr_tools_at_zero():
    model, _ = load_pin("dual_lwr")
    poses = tool_poses(model, np.zeros(14))
    np.testing.assert_allclose(poses["left_ee"].translation, [0.0, 0.3, LWR_TOOL_HEIGHT], atol=1e-12)
    np.testing.assert_allclose(poses["right_ee"].translation, [0.0, -0.3, LWR_TOOL_HEIGHT], atol=1e-12)


def dh_flange(q) -> np.ndarray:
    """Standard-DH flange pose of the KUKA LWR4 (d = 0.31, 0, 0.40, 0, 0.39, 0, 0.078; a = 0)."""
    d = [0.31, 0.0, 0.40, 0.0, 0.39, 0.0, 0.078]
    alpha = np.array([90, -90, -90, 90, 90, -90, 0]) * DEG
    T = np.eye(4)
    for qi, di, ai in zip(q, d, alpha, strict=True):
        cq, sq, ca, sa = np.cos(qi), np.sin(qi), np.cos(ai), np.sin(ai)
        T = T @ np.array([[cq, -sq * ca, sq * sa, 0.0], [sq, cq * ca, -cq * sa, 0.0], [0.0, sa, ca, di],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


def test_lwr_matches_published_dh_kinematics():
    model, _ = load_pin("lwr")
    for q in random_configurations(model, 20, seed=2):
        pose = tool_poses(model, q)["ee"]
        np.testing.assert_allclose(pose.homogeneous, dh_flange(q), atol=1e-12)


def test_dual_lwr_arms_are_shifted_lwrs():
    single, _ = load_pin("lwr")
    dual, _ = load_pin("dual_lwr")
    for q in random_configurations(dual, 20, seed=3):
        poses = tool_poses(dual, q)
        for tool, qa, y in (("left_ee", q[:7], 0.3), ("right_ee", q[7:], -0.3)):
            ref = tool_poses(single, qa)["ee"]
            np.testing.assert_allclose(poses[tool].translation, ref.translation + np.array([0.0, y, 0.0]), atol=1e-12)
            np.testing.assert_allclose(poses[tool].rotation, ref.rotation, atol=1e-12)


# --------------------------------------------------------------------------------------------------------
# MuJoCo reads the same files with the same kinematics
# --------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mujoco():
    return pytest.importorskip("mujoco")


@pytest.mark.parametrize("name", ROBOTS)
def test_mujoco_loads_with_tool_bodies(mujoco, name):
    exp = expected(name)
    mj = mujoco.MjModel.from_xml_path(path_of(name))
    assert mj.nq == len(exp["joints"])
    assert sorted(mj.joint(i).name for i in range(mj.njnt)) == sorted(exp["joints"])
    bodies = {mj.body(i).name for i in range(mj.nbody)}
    assert set(exp["tools"]) <= bodies
    assert mj.ngeom == len(exp["shapes"])  # visuals discarded, one collision geom per moving link
    for j in range(mj.njnt):
        name_j = mj.joint(j).name
        k = exp["joints"].index(name_j)
        assert mj.jnt_limited[j]
        np.testing.assert_allclose(mj.jnt_range[j], [-exp["q_max"][k], exp["q_max"][k]], atol=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
def test_pinocchio_and_mujoco_agree_on_tool_and_geometry_poses(mujoco, name):
    exp = expected(name)
    model, geom = load_pin(name)
    data, gdata = model.createData(), geom.createData()
    mj = mujoco.MjModel.from_xml_path(path_of(name))
    md = mujoco.MjData(mj)
    # pinocchio joint k (q index model.idx_qs[k]) <-> MuJoCo joint of the same name
    qadr = np.array([mj.jnt_qposadr[mj.joint(jn).id] for jn in model.names[1:]])
    idx_q = np.array([model.idx_qs[k] for k in range(1, model.njoints)])
    geom_of_body = {mj.body(int(mj.geom_bodyid[g])).name: g for g in range(mj.ngeom)}
    for q in random_configurations(model, 20, seed=4):
        md.qpos[qadr] = q[idx_q]
        mujoco.mj_kinematics(mj, md)
        pin.framesForwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        for tool in exp["tools"]:
            pose = data.oMf[model.getFrameId(tool)]
            body = md.body(tool)
            np.testing.assert_allclose(body.xpos, pose.translation, atol=1e-9)
            np.testing.assert_allclose(body.xmat.reshape(3, 3), pose.rotation, atol=1e-9)
        for g, obj in enumerate(geom.geometryObjects):
            mg = geom_of_body[model.frames[obj.parentFrame].name]
            oMg = gdata.oMg[g]
            np.testing.assert_allclose(md.geom_xpos[mg], oMg.translation, atol=1e-9)
            if isinstance(obj.geometry, coal.Cylinder):  # same axis (sign free), radius, half length
                axis = md.geom_xmat[mg].reshape(3, 3)[:, 2]
                assert abs(abs(axis @ oMg.rotation[:, 2]) - 1.0) < 1e-9
                np.testing.assert_allclose(mj.geom_size[mg][:2],
                                           [obj.geometry.radius, obj.geometry.halfLength], atol=1e-12)
            else:
                assert mj.geom_size[mg][0] == pytest.approx(obj.geometry.radius, abs=1e-12)
