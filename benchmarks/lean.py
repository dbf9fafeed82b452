"""``python -m benchmarks.lean``: what a lean taskqp "wqp" step could cost (a diagnostic, not taskqp code).

The same problem as (a) and (b) — pose + posture + joint and velocity limits, plus velocity dampers on the
(link, sphere) pairs within d_i — written the way a cached fast path inside ``tq.solve`` could run it:
structure resolved once (frame ids, row counts, constant bounds, masks, buffers), then per step only the
native calls and a handful of numpy operations, and one direct ``daqp.solve``. Its joint velocities are
checked against ``tq.solve`` at the same states (they must agree to solver precision), and both are timed
interleaved. The numbers bound what the suggested changes to taskqp's hot path can reach.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

import taskqp as tq

from . import cases as loops
from . import scenario as scen

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class LeanWqp:
    """The (a) / (b) "wqp" step with everything that does not change between steps cached."""

    def __init__(self, sc: scen.Scenario, n_spheres: int = 0) -> None:
        import daqp

        self._solve = daqp.solve
        self.sc = sc
        robot = sc.robot
        self.model = robot.model
        self.data = self.model.createData()
        self.fid = robot.frame_id("ee")
        self.nv = nv = robot.nv
        self.q = sc.q_home.copy()
        self.k = 0
        self.e = np.empty(6)
        self.R_d = sc.home.rotation.copy()
        self.scale = scen.LIMIT_GAIN / scen.DT
        self.q_min, self.q_max, self.v_max = robot.q_min, robot.q_max, robot.v_max
        self.w_p = scen.WEIGHT_POSTURE
        self.diag = scen.WEIGHT_POSTURE + scen.DAMPING ** 2
        self.n_spheres = n_spheres
        # collision structure: capsules (L) x points (P), fixed sizes
        shapes = [s for s in robot.links if s.primitive]
        self.joints = sorted({s.joint for s in shapes})
        self.slot = np.array([self.joints.index(s.joint) for s in shapes])
        self.local = np.array([np.stack([np.append(s.a_local, 1.0), np.append(s.b_local, 1.0)], axis=1)
                               for s in shapes])
        length2 = np.array([float(np.sum((s.b_local - s.a_local) ** 2)) for s in shapes])
        self.inv_len2 = np.where(length2 > 1e-18, 1.0 / np.maximum(length2, 1e-300), 0.0)[:, None]
        self.pts = np.asarray(sc.spheres[:n_spheres], float)
        self.pt_radius = np.full(n_spheres, scen.SPHERE_RADIUS)
        self.rsum = np.array([s.radius for s in shapes])[:, None] + self.pt_radius[None, :]
        self.pair_joint = np.repeat([s.joint for s in shapes], n_spheres)
        self.pair_col = np.tile(np.arange(n_spheres), len(shapes))
        support = np.zeros((self.model.njoints, nv))
        for j in range(1, self.model.njoints):
            for i in self.model.supports[j]:
                if i > 0:
                    support[j, self.model.joints[i].idx_v] = 1.0
        self.pair_mask = support[self.pair_joint]
        self.H4 = np.empty((len(self.joints), 4, 4))
        m = len(shapes) * n_spheres
        self.m = m
        self.A = np.zeros((m, nv))
        self.bu = np.full(nv + m, np.inf)
        self.bl = np.full(nv + m, -np.inf)
        self.sense = np.zeros(nv + m, dtype=np.intc)
        self.damper = scen.XI / (scen.D_I - scen.D_S)
        self.w6 = np.empty((m, 6))
        self.qdot = np.zeros(nv)

    def velocity(self, q: np.ndarray, k: int, feedforward: bool = True) -> np.ndarray:
        """q̇ at ``q`` for target sample ``k``."""
        model, data, fid, nv = self.model, self.data, self.fid, self.nv
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        M = data.oMf[fid]
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        e = self.e
        e[:3] = self.sc.positions[k] - M.translation
        e[3:] = pin.log3(self.R_d @ M.rotation.T)
        x = scen.GAIN_EE * e
        if feedforward:
            x += self.sc.twists[k]
        H = J.T @ J
        H.flat[:: nv + 1] += self.diag
        f = -(J.T @ x) - (self.w_p * scen.GAIN_POSTURE) * (self.sc.q_home - q)
        bu, bl = self.bu, self.bl
        np.minimum(np.maximum(self.scale * (self.q_max - q), 0.0), self.v_max, out=bu[:nv])
        np.maximum(np.minimum(self.scale * (self.q_min - q), 0.0), -self.v_max, out=bl[:nv])
        if self.m:
            self._collision_rows()
        x_opt, _fval, flag, _info = self._solve(H, f, self.A, bu, bl, self.sense)
        self.qdot = x_opt if flag > 0 else np.zeros(nv)
        return self.qdot

    def _collision_rows(self) -> None:
        """Velocity-damper rows for the pairs within d_i (the other rows relaxed to −inf)."""
        oMi = self.data.oMi
        H4 = self.H4
        for slot, joint in enumerate(self.joints):
            H4[slot] = oMi[joint].homogeneous
        ends = H4[self.slot] @ self.local                       # (L, 4, 2)
        a = ends[:, :3, 0]
        ab = ends[:, :3, 1] - a
        ap = self.pts[None, :, :] - a[:, None, :]               # (L, P, 3)
        t = np.clip(np.einsum("lpk,lk->lp", ap, ab) * self.inv_len2, 0.0, 1.0)
        delta = (t[..., None] * ab[:, None, :] - ap).reshape(-1, 3)  # obstacle centre -> closest axis point
        norm = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        dist = norm - self.rsum.reshape(-1)
        rows = np.flatnonzero(dist < scen.D_I)
        nv = self.nv
        bl = self.bl
        bl[nv:] = -np.inf
        if rows.size:
            # the robot point p lies on the line c + t n through the sphere centre c, so p × n = c × n and
            # nᵀ (J_v − [p]× J_ω) = [n; c × n]ᵀ J (world-frame joint Jacobians), masked by the supporting joints
            n = delta[rows] / norm[rows, None]
            c = self.pts[self.pair_col[rows]]
            K = rows.size
            w6 = self.w6[:K]
            w6[:, :3] = n
            w6[:, 3] = c[:, 1] * n[:, 2] - c[:, 2] * n[:, 1]
            w6[:, 4] = c[:, 2] * n[:, 0] - c[:, 0] * n[:, 2]
            w6[:, 5] = c[:, 0] * n[:, 1] - c[:, 1] * n[:, 0]
            np.multiply(w6 @ self.data.J, self.pair_mask[rows], out=self.A[:K])
            bl[nv:nv + K] = -self.damper * (dist[rows] - scen.D_S)
        self.A[rows.size:] = 0.0

    def step(self) -> None:
        """One control step (update + target + solve + integrate)."""
        k = self.k % self.sc.samples
        self.k += 1
        qdot = self.velocity(self.q, k)
        self.q = pin.integrate(self.model, self.q, qdot * scen.DT)


def compare(sc: scen.Scenario, n_spheres: int, steps: int) -> tuple[float, float, float, float]:
    """(max |q̇_lean − q̇_taskqp|∞ along taskqp's loop, lean µs, taskqp µs, floor µs), timed interleaved."""
    constraints = loops._limits() + ([tq.CollisionConstraint(scen.D_S, scen.D_I, scen.XI)] if n_spheres else [])
    ref = loops.TaskqpLoop(sc, "wqp", n_spheres, constraints=constraints)
    lean = LeanWqp(sc, n_spheres)
    worst = 0.0
    for _ in range(200):
        k = ref.k % sc.samples
        q = ref.q.copy()
        ref.step()
        worst = max(worst, float(np.abs(lean.velocity(q, k) - ref.sol.qdot).max()))
    floor = loops.FloorLoop(sc.robot, str(scen.urdf_path()), "ee", np.array([sc.q_home]), sc.spheres[:n_spheres],
                            loops.floor_qp(sc, n_spheres))
    clock = time.perf_counter_ns
    times: dict[str, list[int]] = {"lean": [], "taskqp": [], "floor": []}
    for _ in range(10):
        for name, step in (("lean", lean.step), ("taskqp", ref.step), ("floor", floor.step)):
            for _ in range(steps // 10):
                t0 = clock()
                step()
                times[name].append(clock() - t0)
    med = {k: float(np.median(v)) / 1e3 for k, v in times.items()}
    return worst, med["lean"], med["taskqp"], med["floor"]


def main(argv: list[str] | None = None) -> int:
    """Print the agreement and the timings of the lean step against taskqp and the floor."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.lean", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000)
    args = p.parse_args(argv)
    sc = scen.build_scenario()
    print("| problem | max |q̇_lean − q̇_taskqp|∞ rad/s | lean µs | taskqp µs | floor µs | lean / floor |")
    print("|---|---:|---:|---:|---:|---:|")
    for n in (0, 10, 20):
        worst, lean_us, tq_us, floor_us = compare(sc, n, args.steps)
        label = "(a) pose + posture + limits" if n == 0 else f"(b) + collision, {n} spheres"
        print(f"| {label} | {worst:.1e} | {lean_us:.1f} | {tq_us:.1f} | {floor_us:.1f} | {lean_us / floor_us:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
