"""Do the libraries solve the same problem? Velocities at the same configurations and targets.

taskqp's frame task error is ``[p_d − p; log3(R_d Rᵀ)]`` in world axes with the world-aligned frame Jacobian;
mink and pink use the body-frame ``log6(T_bt)`` and its exact derivative ``−Jlog6(T_tb) J_body``. The two
coincide to first order in the error, so their velocities differ by O(|e|²) (and exactly where e = 0). pink
and mink share one formulation (pinocchio vs MuJoCo kinematics of the same URDF) and should agree to solver
tolerance. The comparison runs without feed-forward (which neither peer has) and with matched gains,
weights, damping and limits (see ``scenario.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import taskqp as tq

from . import cases as loops
from . import scenario as scen


@dataclass
class Agreement:
    """Largest differences over the sampled configurations (rad/s; angles in degrees)."""

    label: str
    samples: int
    qdot_scale: float             # largest ‖q̇‖∞ seen, rad/s
    taskqp_vs_mink: float         # max ‖q̇_taskqp − q̇_mink‖∞
    taskqp_vs_pink: float
    pink_vs_mink: float
    ee_angle_deg: float           # max angle between taskqp's and mink's tool linear velocities
    ee_speed_ratio: float         # max | |v_taskqp| / |v_mink| − 1 |
    rows_within_d_i: float = 0.0  # mean number of (link, sphere) pairs within d_i (collision cases)
    binding_rows: float = 0.0     # mean number of binding collision rows in taskqp's solution

    def line(self) -> str:
        rows = (f"; {self.rows_within_d_i:.1f} pairs within d_i, {self.binding_rows:.1f} binding rows (taskqp)"
                if self.rows_within_d_i else "")
        return (f"- {self.label}: {self.samples} configurations, |q̇|∞ ≤ {self.qdot_scale:.3f} rad/s; "
                f"max |q̇_taskqp − q̇_mink|∞ = {self.taskqp_vs_mink:.2e}, taskqp − pink {self.taskqp_vs_pink:.2e}, "
                f"pink − mink {self.pink_vs_mink:.2e} rad/s; tool velocity direction within "
                f"{self.ee_angle_deg:.3f}°, speed within {100 * self.ee_speed_ratio:.2f} %{rows}")


def _samples(sc: scen.Scenario, n_spheres: int, steps: int = 200, every: int = 10) -> list[tuple[np.ndarray, int]]:
    """(q, target index) pairs along taskqp's own closed loop (with feed-forward and the same constraints)."""
    constraints = loops._limits() + ([tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)] if n_spheres else [])
    loop = loops.TaskqpLoop(sc, "wqp", n_spheres, constraints=constraints)
    out = []
    for i in range(steps):
        if i % every == every - 1:
            out.append((loop.q.copy(), loop.k % sc.samples))
        loop.step()
    return out


def agreement(sc: scen.Scenario, n_spheres: int = 0, small_error: bool = False, steps: int = 200) -> Agreement:
    """Compare taskqp "wqp", pink and mink (daqp) at configurations of one revolution (``steps`` of taskqp's
    loop, every 10th). ``small_error``: the target is the current tool pose moved by 1 mm and 1 mrad instead of
    the trajectory's, where the formulations coincide up to O(1e-6)."""
    robot = sc.robot
    constraints = loops._limits() + ([tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)] if n_spheres else [])
    state = tq.State(robot, sc.q_home, sc.scene(n_spheres))
    ee = tq.FrameTask("ee", gain=scen.GAIN_EE)
    posture = tq.PostureTask(sc.q_home, gain=scen.GAIN_POSTURE, weight=scen.WEIGHT_POSTURE)
    pink = loops.PinkLoop(sc, "daqp", n_spheres)
    mink = loops.MinkLoop(sc, "daqp", n_spheres)
    worst = dict(scale=0.0, tm=0.0, tp=0.0, pm=0.0, angle=0.0, speed=0.0, rows=0.0, binding=0.0)
    samples = _samples(sc, n_spheres, steps)
    for q, k in samples:
        state.update(q)
        target = sc.poses[k]
        if small_error:
            target = state.frame_pose("ee") * pin.exp6(pin.Motion(np.array([1e-3, -5e-4, 5e-4, 1e-3, 0.0, -5e-4])))
        ee.set_target(target)  # no feed-forward: the peers have none
        sol = tq.solve(state, [[ee, posture]], "wqp", constraints=constraints, damping=scen.DAMPING, dt=scen.DT)
        v_t = sol.qdot
        v_p = pink.velocity(q, target)
        v_m = mink.velocity(q, target)
        Jp = state.frame_jacobian("ee")[:3]
        a, b = Jp @ v_t, Jp @ v_m
        cos = float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
        worst["scale"] = max(worst["scale"], float(np.abs(v_t).max()))
        worst["tm"] = max(worst["tm"], float(np.abs(v_t - v_m).max()))
        worst["tp"] = max(worst["tp"], float(np.abs(v_t - v_p).max()))
        worst["pm"] = max(worst["pm"], float(np.abs(v_p - v_m).max()))
        worst["angle"] = max(worst["angle"], float(np.degrees(np.arccos(min(1.0, max(-1.0, cos))))))
        worst["speed"] = max(worst["speed"], abs(float(np.linalg.norm(a) / max(np.linalg.norm(b), 1e-300)) - 1.0))
        if n_spheres:
            worst["rows"] += len(state.critical_set(scen.D_I)) / len(samples)
            worst["binding"] += sum(n.startswith("collision:") for n in sol.active) / len(samples)
    label = f"(b) {n_spheres} spheres, collision rows" if n_spheres else "(a) pose + posture + limits"
    if small_error:
        label += ", target 1 mm / 1 mrad from the tool"
    return Agreement(label, len(samples), worst["scale"], worst["tm"], worst["tp"], worst["pm"], worst["angle"],
                     worst["speed"], worst["rows"], worst["binding"])
