"""taskqp's ``"wqp"`` against ``mink.solve_ik`` (mink 1.3) on the LWR, loaded into MuJoCo from the same URDF.

mink and taskqp pose the same problem in different conventions; the mapping used here (read off mink's
solve_ik.py, tasks/task.py, tasks/frame_task.py, tasks/posture_task.py, limits/configuration_limit.py,
limits/velocity_limit.py):

- **Unknown.** mink solves for the displacement Δq = v dt and returns v = Δq/dt; taskqp for q̇ = v. With
  ``½ΔqᵀHΔq + cᵀΔq``, Δq = v dt, both have the same minimiser when every quantity below is mapped.
- **Task rows.** A mink task asks ``J Δq = −α e`` with cost vector c on its rows (``‖diag(c)(J Δq + α e)‖²``);
  taskqp asks ``J q̇ = K e'`` with per-row weights w (``Σ w (J q̇ − ẋ)²``). So: w = c², K = α/dt, e' = −e.
- **mink's FrameTask** has the body-frame error e = log(T_b⁻¹ T_t) (right minus, [v; ω]) and the Jacobian
  ``−Jlog6(T_t⁻¹ T_b) · J_body``: the exact derivative of e, not taskqp's world-aligned first-order frame
  task (e = [p_t − p; log3(R_t Rᵀ)], J = world-aligned frame Jacobian). The two coincide only at zero error, so
  ``MinkFrameTask`` below is a taskqp Task that computes mink's error and Jacobian from pinocchio (LOCAL frame
  Jacobian, ``pin.log6``, ``pin.Jlog6``); the comparison then checks pinocchio's kinematics of the URDF against
  MuJoCo's and the QP conventions of taskqp against mink's. taskqp's own FrameTask is compared where both
  define the same objective: a target at the current pose (zero error), with block-uniform costs, where the
  body and world-aligned rows differ by a rotation.
- **mink's PostureTask**: e = q ⊖ q*, J = I; taskqp's PostureTask(q*, gain=α/dt, weight=c²) as it is.
- **Damping.** mink adds ``damping + Σ_i lm_damping_i ‖c_i α_i e_i‖²`` to the diagonal of H (Δq units; the
  Levenberg-Marquardt term depends on the error); taskqp adds λ² I. Dividing mink's objective by dt² maps
  both to the same λ² = damping + Σ lm terms, so ``damping=sqrt(that)`` is passed to ``tq.solve``.
- **Limits.** mink's ``ConfigurationLimit(gain g)``: −g (q − q_min) ≤ Δq ≤ g (q_max − q), min distance 0;
  taskqp's ``JointLimits(g, a_max=inf)`` (no braking, as mink): g (q_min − q)/dt ≤ q̇ ≤ g (q_max − q)/dt (the
  same inside the limits; taskqp clips its bounds to contain 0 outside them, where mink's would be
  infeasible). mink's ``VelocityLimit``: |Δq| ≤ v_max dt; taskqp's ``VelocityLimits(v_max)``: |q̇| ≤ v_max.
  The URDF's velocity limits, which MuJoCo does not read, are passed to mink by joint name (the names match).
- **Solvers.** daqp on both sides; mink's through qpsolvers with primal_tol = 1e-12 (daqp's default 1e-6 would
  allow 1e-6 rad of bound violation in Δq, 1e-4 rad/s in v at dt = 0.01 s).  The QP is strictly convex, so
  its solution is unique and both must return it.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pinocchio as pin
import pytest

import taskqp as tq
from taskqp.robot import _bundled_dir

N_CASES = 50
TOL = 1e-6


@pytest.fixture(scope="module")
def models() -> tuple[mujoco.MjModel, tq.Robot]:
    model = mujoco.MjModel.from_xml_path(str(_bundled_dir() / "lwr.urdf"))
    robot = tq.load_robot("lwr")
    return model, robot


class MinkFrameTask(tq.Task):
    """mink's FrameTask as a taskqp task: body-frame error log(T_b⁻¹ T_t) with its exact Jacobian (Jlog6).

    taskqp's conventions: error e' = −e_mink (so that ẋ = K e' is mink's −α e/dt), Jacobian J_mink, and the
    per-row weights cost² ([position; orientation], body axes).
    """

    def __init__(self, frame: str, target: pin.SE3, position_cost: np.ndarray, orientation_cost: np.ndarray,
                 gain: float, dt: float) -> None:
        super().__init__(f"mink-frame:{frame}", gain=gain / dt)
        self.frame = frame
        self.target = target
        self.cost = np.concatenate([np.broadcast_to(position_cost, 3), np.broadcast_to(orientation_cost, 3)])

    def mink_error(self, state: tq.State) -> np.ndarray:
        return pin.log6(state.frame_pose(self.frame).actInv(self.target)).vector

    def compute_error(self, state: tq.State) -> np.ndarray:
        return -self.mink_error(state)

    def compute_jacobian(self, state: tq.State) -> np.ndarray:
        J_body = pin.getFrameJacobian(state.model, state.data, state.robot.frame_id(self.frame),
                                      pin.ReferenceFrame.LOCAL)
        T_tb = self.target.actInv(state.frame_pose(self.frame))
        return -pin.Jlog6(T_tb) @ J_body

    def evaluate(self, state: tq.State) -> tq.tasks.base.TaskTerms:
        terms = super().evaluate(state)
        terms.weights = self.cost**2
        return terms


def to_mink_se3(pose: pin.SE3) -> mink.SE3:
    return mink.SE3.from_matrix(pose.homogeneous)


def random_case(rng: np.random.Generator, robot: tq.Robot) -> dict:
    """A configuration inside the limits, a target pose up to 0.4 m and 1 rad away, random costs and gains."""
    q = robot.random_configuration(rng, margin=0.05)
    state = tq.State(robot, q)
    pose = state.frame_pose("ee")
    target = pin.SE3(pin.exp3(rng.uniform(-1.0, 1.0, 3) / np.sqrt(3)) @ pose.rotation,
                     pose.translation + rng.uniform(-0.4, 0.4, 3) / np.sqrt(3))
    return {
        "q": q,
        "target": target,
        "position_cost": rng.uniform(0.2, 2.0, 3),
        "orientation_cost": rng.uniform(0.05, 1.0, 3),
        "frame_gain": 10.0 ** rng.uniform(-3.0, 0.0),  # mink's α in (0, 1]: from barely moving to dead-beat
        "frame_lm": rng.choice([0.0, rng.uniform(0.0, 2.0)]),
        "posture": robot.clip(q + rng.uniform(-0.5, 0.5, robot.nq)),
        "posture_cost": rng.uniform(1e-3, 0.3),
        "posture_gain": 10.0 ** rng.uniform(-3.0, 0.0),
        "posture_lm": rng.choice([0.0, rng.uniform(0.0, 1.0)]),
        "damping": rng.choice([1e-12, rng.uniform(1e-6, 1e-2)]),
        "limit_gain": rng.uniform(0.3, 1.0),
        "v_scale": rng.uniform(0.3, 1.0),
        "dt": rng.choice([0.005, 0.01, 0.02]),
    }


def mink_velocity(model: mujoco.MjModel, robot: tq.Robot, case: dict, frame_task: bool = True) -> np.ndarray:
    configuration = mink.Configuration(model)
    configuration.update(case["q"])
    tasks: list = []
    if frame_task:
        frame = mink.FrameTask("ee", "body", position_cost=case["position_cost"],
                               orientation_cost=case["orientation_cost"], gain=case["frame_gain"],
                               lm_damping=case["frame_lm"])
        frame.set_target(to_mink_se3(case["target"]))
        tasks.append(frame)
    posture = mink.PostureTask(model, cost=case["posture_cost"], gain=case["posture_gain"],
                               lm_damping=case["posture_lm"])
    posture.set_target(case["posture"])
    tasks.append(posture)
    limits = [mink.ConfigurationLimit(model, gain=case["limit_gain"]),
              mink.VelocityLimit(model, dict(zip(robot.joint_names, case["v_scale"] * robot.v_max, strict=True)))]
    return mink.solve_ik(configuration, tasks, case["dt"], solver="daqp", damping=case["damping"],
                         limits=limits, primal_tol=1e-12)


def taskqp_solution(robot: tq.Robot, case: dict, frame: tq.Task | None) -> tq.Solution:
    dt = case["dt"]
    state = tq.State(robot, case["q"])
    posture = tq.PostureTask(case["posture"], gain=case["posture_gain"] / dt, weight=case["posture_cost"] ** 2)
    tasks = [posture] if frame is None else [frame, posture]
    # mink's Levenberg-Marquardt terms: lm · ‖c α e‖² per task (displacement units, like its damping)
    lam2 = case["damping"] + case["posture_lm"] * case["posture_cost"] ** 2 * case["posture_gain"] ** 2 * float(
        np.sum(pin.difference(robot.model, case["q"], case["posture"]) ** 2))
    if isinstance(frame, MinkFrameTask):
        lam2 += case["frame_lm"] * float(np.sum((frame.cost * case["frame_gain"] * frame.mink_error(state)) ** 2))
    constraints = [tq.JointLimits(gain=case["limit_gain"], a_max=np.inf),
                   tq.VelocityLimits(v_max=case["v_scale"] * robot.v_max)]
    return tq.solve(state, [tasks], method="wqp", damping=np.sqrt(lam2), dt=dt, constraints=constraints,
                    backend="daqp")


def test_same_robot_in_both(models: tuple[mujoco.MjModel, tq.Robot]) -> None:
    """The URDF gives the same joints, limits and tool pose in MuJoCo and pinocchio."""
    model, robot = models
    assert [model.joint(j).name for j in range(model.njnt)] == robot.joint_names
    assert np.all(model.jnt_limited)
    np.testing.assert_allclose(model.jnt_range[:, 0], robot.q_min, atol=1e-12)
    np.testing.assert_allclose(model.jnt_range[:, 1], robot.q_max, atol=1e-12)
    rng = np.random.default_rng(0)
    configuration = mink.Configuration(model)
    for _ in range(10):
        q = robot.random_configuration(rng)
        configuration.update(q)
        state = tq.State(robot, q)
        T = configuration.get_transform_frame_to_world("ee", "body").as_matrix()
        np.testing.assert_allclose(T, state.frame_pose("ee").homogeneous, atol=1e-12)
        J_body = pin.getFrameJacobian(robot.model, state.data, robot.frame_id("ee"), pin.ReferenceFrame.LOCAL)
        np.testing.assert_allclose(configuration.get_frame_jacobian("ee", "body"), J_body, atol=1e-12)


def test_mink_frame_task_mapping(models: tuple[mujoco.MjModel, tq.Robot]) -> None:
    """MinkFrameTask reproduces mink's FrameTask error and Jacobian (so its rows are mink's rows)."""
    model, robot = models
    rng = np.random.default_rng(1)
    configuration = mink.Configuration(model)
    for _ in range(10):
        case = random_case(rng, robot)
        configuration.update(case["q"])
        theirs = mink.FrameTask("ee", "body", position_cost=1.0, orientation_cost=1.0)
        theirs.set_target(to_mink_se3(case["target"]))
        ours = MinkFrameTask("ee", case["target"], np.ones(3), np.ones(3), 1.0, 1.0)
        state = tq.State(robot, case["q"])
        np.testing.assert_allclose(ours.mink_error(state), theirs.compute_error(configuration), atol=1e-10)
        np.testing.assert_allclose(ours.compute_jacobian(state), theirs.compute_jacobian(configuration), atol=1e-10)


def test_wqp_equals_mink_solve_ik(models: tuple[mujoco.MjModel, tq.Robot]) -> None:
    """50 random configurations, targets, costs, gains, LM dampings, limit gains and velocity limits."""
    model, robot = models
    rng = np.random.default_rng(2024)
    binding = 0
    for k in range(N_CASES):
        case = random_case(rng, robot)
        frame = MinkFrameTask("ee", case["target"], case["position_cost"], case["orientation_cost"],
                              case["frame_gain"], case["dt"])
        ours = taskqp_solution(robot, case, frame)
        theirs = mink_velocity(model, robot, case)
        assert ours.status == "ok", (k, ours.info)
        scale = max(1.0, float(np.max(np.abs(theirs))))
        err = float(np.max(np.abs(ours.qdot - theirs)))
        assert err <= TOL * scale, f"case {k}: |v_taskqp − v_mink| = {err:.3e} (|v| ≤ {scale:.3g})"
        binding += bool(ours.active)
    assert binding >= N_CASES // 5, f"only {binding} of {N_CASES} cases had a binding limit"
    assert binding <= N_CASES - N_CASES // 5, f"{binding} of {N_CASES} cases had a binding limit"


def test_taskqp_frame_task_equals_mink_at_zero_error(models: tuple[mujoco.MjModel, tq.Robot]) -> None:
    """taskqp's own tasks holding the current pose against a posture pulling away: the same objective as mink's
    body-frame task when the costs are uniform per block (body and world-aligned rows differ by a rotation).

    Even cases: one cost for all six rows and taskqp's FrameTask; odd cases: a position and an orientation cost
    and taskqp's PositionTask + OrientationTask with those weights.
    """
    model, robot = models
    rng = np.random.default_rng(7)
    for k in range(N_CASES):
        case = random_case(rng, robot)
        dt = case["dt"]
        state = tq.State(robot, case["q"])
        case["target"] = state.frame_pose("ee")
        cp, co = rng.uniform(0.2, 2.0), rng.uniform(0.05, 1.0)
        if k % 2 == 0:
            co = cp
        case["position_cost"], case["orientation_cost"] = np.full(3, cp), np.full(3, co)
        theirs = mink_velocity(model, robot, case)
        gain = case["frame_gain"] / dt
        if k % 2 == 0:
            frame = tq.FrameTask("ee", gain=gain, weight=cp**2)
            frame.set_target(case["target"])
            tool = [frame]
        else:
            position = tq.PositionTask("ee", gain=gain, weight=cp**2)
            orientation = tq.OrientationTask("ee", gain=gain, weight=co**2)
            position.set_target(case["target"].translation)
            orientation.set_target(case["target"].rotation)
            tool = [position, orientation]
        lam2 = case["damping"] + case["posture_lm"] * case["posture_cost"] ** 2 * case["posture_gain"] ** 2 * float(
            np.sum(pin.difference(robot.model, case["q"], case["posture"]) ** 2))
        posture = tq.PostureTask(case["posture"], gain=case["posture_gain"] / dt, weight=case["posture_cost"] ** 2)
        constraints = [tq.JointLimits(gain=case["limit_gain"], a_max=np.inf),
                       tq.VelocityLimits(v_max=case["v_scale"] * robot.v_max)]
        ours = tq.solve(state, [[*tool, posture]], method="wqp", damping=np.sqrt(lam2), dt=dt,
                        constraints=constraints)
        assert ours.status == "ok"
        scale = max(1.0, float(np.max(np.abs(theirs))))
        assert np.max(np.abs(ours.qdot - theirs)) <= TOL * scale, k
        assert np.linalg.norm(ours.qdot) > 1e-6  # the posture does move the arm (the tool task resists)


def test_posture_only_equals_mink(models: tuple[mujoco.MjModel, tq.Robot]) -> None:
    """taskqp's PostureTask with gain α/dt and weight c² is mink's PostureTask, limits binding or not."""
    model, robot = models
    rng = np.random.default_rng(11)
    for k in range(20):
        case = random_case(rng, robot)
        theirs = mink_velocity(model, robot, case, frame_task=False)
        ours = taskqp_solution(robot, case, None)
        scale = max(1.0, float(np.max(np.abs(theirs))))
        assert np.max(np.abs(ours.qdot - theirs)) <= TOL * scale, k
