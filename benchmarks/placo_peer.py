"""placo (Rhoban's C++ kinematics, QP by eiquadprog) as a benchmark peer: the mapping and the timed loops.

placo's ``KinematicsSolver`` solves for a displacement x (rad) of every degree of freedom, its robot always
has a floating base (6 leading velocity coordinates, masked here with ``mask_fbase(True)``), and its cost is
``Σ w ‖A x − b‖² + r ‖x‖²`` (soft tasks with weight w, ``problem.regularization`` r; hard tasks are equality
constraints). Its tasks have no gain: ``b`` is the whole error, so a task asks to close it in one step.
Its position task error is ``p_d − p`` with the world-aligned Jacobian, its orientation error ``log3(R_d Rᵀ)``
with the angular rows of the world Jacobian, its joints task error ``q_d − q``: taskqp's own errors.
Joint limits are ``q_min ≤ q + x ≤ q_max``, velocity limits ``|x| ≤ solver.dt · v_max``.

The matched problem (see ``mapping``). taskqp's cost times dt², with Δq = q̇ dt and α = K dt, is
``w_ee ‖J Δq − α e‖² + w_p ‖Δq − α_p e_q‖² + λ² ‖Δq‖²``. Writing Δq = α x and dividing by α² gives
``w_ee ‖J x − e‖² + w_p (α_p/α) ‖x − e_q‖² + (w_p (1 − α_p/α) + λ²) ‖x‖²`` plus a constant: placo's form with
the frame weight w_ee, the joints weight w_p α_p/α and the regularisation w_p (1 − α_p/α) + λ². Its limits on
x are the limits on Δq = α x when ``solver.dt = dt/α`` (velocity) and taskqp's joint-limit gain is α
(``q_min ≤ q + x`` is ``Δq ≥ α (q_min − q)``). The loop then moves by α x, not by x (so ``solve(False)``
and the integration in Python). A hard frame task maps the same way: ``J x = e`` is ``J Δq = α e``.

Two deviations from the timed taskqp loops, as for mink and pink: no feed-forward of the target's velocity,
and taskqp's joint-limit gain is 0.5, not α = K dt = 0.1 (the two differ only where a joint limit binds;
the agreement check gives taskqp the gain α). The "own conventions" loop uses placo as its examples do:
the whole error per step (α = 1), ``solver.dt = dt``, ``solve(True)``.

Why a hard frame task reported "Infeasible QP" at the start pose: the target circle is centred on the home
tool position, so at home the tool is 0.1 m from its target. With α = 1 a hard frame task demands the whole
0.1 m in one step of 10 ms (10 m/s), more than ``|x| ≤ dt · v_max`` allows, and an equality that the
inequalities exclude is an infeasible QP for eiquadprog. The matched α = 0.1 (1 m/s at the tool) is infeasible
at home too: with the velocity limits off, placo's hard-task solution there needs 1.5 times the velocity bound
of one joint (15 times with α = 1); with them on, both conventions raise "Infeasible QP". It is neither dt
(solver.dt only scales the velocity bounds) nor the joint limits (feasible with them alone). taskqp's "hqp"
minimises the first level's residual under the limits instead, so it never meets that case. The two-level
placo loop starts on the circle (at taskqp's configuration after one revolution), where the matched hard task
is feasible, and counts the steps placo could not solve (the loop then holds still).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import scenario as scen
from .cases import Case

HINT = ("placo is not installed in this environment: `make bench` creates .venv-bench with taskqp, mink, pink "
        "and placo (and the pinocchio/coal that placo pins) and runs the benchmark there")
FBASE_NQ, FBASE_NV = 7, 6   # placo's floating base: position + quaternion (q), twist (v)


def missing() -> str | None:
    """None when placo imports, else why not and how to get it."""
    try:
        import placo  # noqa: F401
    except ImportError as exc:
        return f"{HINT} ({exc})"
    return None


@dataclass(frozen=True)
class Mapping:
    """placo's settings for the benchmark's problem (taskqp constants in ``scenario.py``)."""

    alpha: float             # α = K_ee dt: the placo solution x moves the robot by α x
    frame_weight: float      # position and orientation weights (taskqp weight of the frame task)
    joints_weight: float     # w_p α_p / α
    regularization: float    # w_p (1 − α_p/α) + λ²
    solver_dt: float         # dt / α: placo's |x| ≤ solver_dt · v_max is |q̇| ≤ v_max
    joint_limit_gain: float  # the taskqp JointLimits gain whose rows equal placo's joint limits (= α)

    def describe(self) -> str:
        """One line for the report."""
        return (f"placo (matched): x = Δq/α with α = K·dt = {self.alpha:g}; frame weights {self.frame_weight:g}, "
                f"joints weight w_p·α_p/α = {self.joints_weight:g}, regularization w_p(1 − α_p/α) + λ² = "
                f"{self.regularization:g}, solver.dt = dt/α = {self.solver_dt:g} s (velocity limits), "
                f"joint limits ≡ taskqp gain {self.joint_limit_gain:g}; fbase masked; the loop moves by α·x")


def mapping(dt: float = scen.DT, gain_ee: float = scen.GAIN_EE, gain_posture: float = scen.GAIN_POSTURE,
            weight_ee: float = 1.0, weight_posture: float = scen.WEIGHT_POSTURE,
            damping: float = scen.DAMPING) -> Mapping:
    """The placo settings equivalent to taskqp's ``[[FrameTask(K_ee, w_ee), PostureTask(K_p, w_p)]]`` with
    damping λ at period ``dt`` (s); gains in 1/s. Derivation in the module docstring."""
    alpha, alpha_p = gain_ee * dt, gain_posture * dt
    if not 0.0 < alpha_p <= alpha:
        raise ValueError(f"the mapping needs 0 < K_posture ≤ K_ee (got {gain_posture} and {gain_ee} 1/s)")
    ratio = alpha_p / alpha
    return Mapping(alpha, weight_ee, weight_posture * ratio, weight_posture * (1.0 - ratio) + damping ** 2,
                   dt / alpha, alpha)


class PlacoLoop:
    """placo's control loop on lwr: set the state, ``update_kinematics``, set the target, ``solve``, move.

    ``hard``: the frame task is a hard equality above the soft joints task (the two-level case).
    ``own``: placo's own conventions (whole error per step, ``solve(True)``) instead of the matched problem.
    ``q0``, ``k0``: the start configuration and target index (the two-level case starts on the circle)."""

    def __init__(self, sc: scen.Scenario, hard: bool = False, own: bool = False, q0: np.ndarray | None = None,
                 k0: int = 0) -> None:
        import placo

        self.sc = sc
        self.map = mapping()
        self.own = own
        self.robot = placo.RobotWrapper(str(scen.urdf_path()), placo.Flags.ignore_collisions)
        if self.robot.model.nv != sc.robot.nv + FBASE_NV:
            raise RuntimeError(f"placo's lwr has {self.robot.model.nv} velocity coordinates, expected "
                               f"{sc.robot.nv} + {FBASE_NV} (floating base)")
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        m = self.map
        self.solver.dt = scen.DT if own else m.solver_dt
        if not own:
            self.solver.problem.regularization = m.regularization
        self.frame = self.solver.add_frame_task("ee", sc.home.homogeneous)
        self.frame.configure("ee", "hard" if hard else "soft", m.frame_weight, m.frame_weight)
        self.position = self.frame.position()
        self.joints = self.solver.add_joints_task()
        for name, value in zip(self._joint_names(), sc.q_home, strict=True):
            self.joints.set_joint(name, float(value))
        self.joints.configure("posture", "soft", scen.WEIGHT_POSTURE if own else m.joints_weight)
        self.q_full = self.robot.state.q.copy()
        self.q_full[FBASE_NQ:] = sc.q_home if q0 is None else q0
        self.robot.state.q = self.q_full
        self.k = k0
        self.v = np.zeros(sc.robot.nv)
        self.failures = 0  # steps where placo raised (e.g. "Infeasible QP"); the loop then holds still

    def _joint_names(self) -> list[str]:
        names = list(self.robot.model.names)[2:]  # after "universe" and the floating base
        if len(names) != self.sc.robot.nv:
            raise RuntimeError(f"placo's lwr joints {names} do not match taskqp's {self.sc.robot.nv} joints")
        return names

    @property
    def q(self) -> np.ndarray:
        """The arm's joint positions (rad), without the floating base."""
        return self.q_full[FBASE_NQ:]

    def _solve(self, apply: bool) -> np.ndarray:
        try:
            return self.solver.solve(apply)[FBASE_NV:]
        except RuntimeError:  # placo's QPError reaches Python as RuntimeError("QPError: ...")
            self.failures += 1
            return np.zeros(self.sc.robot.nv)

    def step(self) -> None:
        """One control step (timed)."""
        k = self.k % self.sc.samples
        self.k += 1
        robot = self.robot
        if self.own:  # placo integrates its own state
            robot.update_kinematics()
            self.position.target_world = self.sc.positions[k]
            x = self._solve(True)
            self.v = x / scen.DT
            return
        robot.state.q = self.q_full
        robot.update_kinematics()
        self.position.target_world = self.sc.positions[k]
        dq = self.map.alpha * self._solve(False)
        self.q_full[FBASE_NQ:] += dq  # lwr's joints are revolute: integration is addition
        self.v = dq / scen.DT

    def velocity(self, q: np.ndarray, target: pin.SE3) -> np.ndarray:
        """placo's joint velocity (rad/s) at ``q`` for ``target`` in the matched problem (no time stepping)."""
        q_full = self.q_full.copy()
        q_full[FBASE_NQ:] = q
        self.robot.state.q = q_full
        self.robot.update_kinematics()
        self.frame.T_world_frame = target.homogeneous
        return self.map.alpha * self._solve(False) / scen.DT

    def last_qdot(self) -> np.ndarray:
        return self.v


MATCHED_A = "KinematicsSolver"             # the method names of the timed cases (ratios select on them)
OWN_A = "KinematicsSolver own conventions"
TWO_LEVEL = "KinematicsSolver 2 levels"
FAILURE = "placo raised (Infeasible QP or a rank-deficient equality)"


def cases(sc: scen.Scenario, qs: np.ndarray) -> list[Case]:
    """The timed placo cases: (a) matched, (a) with placo's own conventions, and the two-level (c) case
    starting on the circle at ``qs[-1]`` (taskqp's configuration after ``len(qs)`` steps, target index
    ``len(qs)``). Empty when placo is missing (``missing()`` says why)."""
    if missing() is not None:
        return []
    out = []
    for case, method, note, loop in (
            ("a", MATCHED_A, "soft frame + soft joints, matched mapping", PlacoLoop(sc)),
            ("a", OWN_A, "whole error per step (α = 1), solve(True)", PlacoLoop(sc, own=True)),
            ("c", TWO_LEVEL, "hard frame > soft joints, matched, starts on the circle",
             PlacoLoop(sc, hard=True, q0=qs[-1], k0=len(qs) % sc.samples))):
        c = Case(case, "placo", method, "eiquadprog", 0, loop.step, note=note, qdot=loop.last_qdot,
                 failures=_counter(loop))
        c.extra["failure"] = FAILURE
        out.append(c)
    return out


def _counter(loop: PlacoLoop) -> Callable[[], int]:
    return lambda: loop.failures


def agreement(sc: scen.Scenario, steps: int = 200) -> list[str]:
    """Velocity agreement with taskqp at configurations of taskqp's loop (every 10th of ``steps``), same
    targets, no feed-forward, taskqp given the joint-limit gain α that placo's limits equal. The soft case
    uses the benchmark's damping λ; the two-level case λ = 0 on both sides (placo's hard task is an exact
    equality, taskqp's first "hqp" level a damped least squares otherwise)."""
    import taskqp as tq

    from . import check

    m = mapping()
    state = tq.State(sc.robot, sc.q_home)
    ee = tq.FrameTask("ee", gain=scen.GAIN_EE)
    posture = tq.PostureTask(sc.q_home, gain=scen.GAIN_POSTURE, weight=scen.WEIGHT_POSTURE)
    constraints = [tq.JointLimits(m.joint_limit_gain, a_max=np.inf), tq.VelocityLimits()]
    soft, hard = PlacoLoop(sc), PlacoLoop(sc, hard=True)
    hard.solver.problem.regularization = mapping(damping=0.0).regularization
    samples = check._samples(sc, 0, steps)
    worst = {"soft": 0.0, "hard": 0.0, "scale": 0.0, "active": 0}
    for q, k in samples:
        state.update(q)
        ee.set_target(sc.poses[k])
        sol = tq.solve(state, [[ee, posture]], "wqp", constraints=constraints, damping=scen.DAMPING, dt=scen.DT)
        worst["soft"] = max(worst["soft"], float(np.abs(sol.qdot - soft.velocity(q, sc.poses[k])).max()))
        worst["scale"] = max(worst["scale"], float(np.abs(sol.qdot).max()))
        worst["active"] += bool(sol.active)
        sol = tq.solve(state, [ee, posture], "hqp", constraints=constraints, damping=0.0, dt=scen.DT)
        worst["hard"] = max(worst["hard"], float(np.abs(sol.qdot - hard.velocity(q, sc.poses[k])).max()))
    n = len(samples)
    failed = f"; placo failed on {hard.failures} of them" if hard.failures else ""
    return [f"- placo (a) soft frame + soft joints, matched: {n} configurations ({worst['active']} with a binding "
            f"limit), |q̇|∞ ≤ {worst['scale']:.3f} rad/s; max |q̇_taskqp − q̇_placo|∞ = {worst['soft']:.2e} rad/s",
            f"- placo (c) hard frame > soft joints vs taskqp \"hqp\" [ee] > [posture], λ = 0: {n} configurations; "
            f"max |q̇_taskqp − q̇_placo|∞ = {worst['hard']:.2e} rad/s{failed}"]
