"""Section 4.2: a planar 3-DOF arm with a 2-D tool task has one redundant DOF; avoidance must be 1-D.

The full critical-point task (eq. 9-11, ``AvoidanceTask(mode="3d")``) asks a whole velocity vector of the
critical point; in the null space N of the tool task J_o N has rank 1, so the exact null-space solution
("nullspace") cannot give it. The reduced operational space (eq. 14, the default 1-D ``AvoidanceTask``)
asks only the speed along the normal n_o, J_do = n_o^T J_o, which the one redundant DOF can give ("ex").
The demo runs both and the tool task alone ("dls"), and prints the singular values of J_o N and J_do N at
the closest approach.

    python demos/planar3_reduced.py [--duration 1.0] [--out out/planar3_reduced]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import taskqp as tq
from taskqp.scenarios import get_scenario
from taskqp.sim import simulate
from taskqp.viz import plots


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default: whole line)")
    parser.add_argument("--out", type=Path, default=Path("out/planar3_reduced"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    sc = get_scenario("planar3-reduced")
    robot, _ = sc.setup()
    ee = tq.PositionTask("ee", gain=sc.gain, axes="xy", max_feedback=sc.max_feedback)
    one_d = tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o)                              # eq. 14: 1 row
    full = tq.AvoidanceTask(d_m=sc.d_m, d_i=sc.d_i, v_o=sc.v_o, mode="3d", name="avoidance-2d")  # eq. 9-11
    runs = {"dls": ([ee], "dls"), "ex (1-D)": ([ee, one_d], "ex"), "nullspace (2-D)": ([ee, full], "nullspace")}
    logs = {}
    for label, (stack, method) in runs.items():
        _, scene = sc.setup()
        logs[label] = simulate(robot, scene, sc.start_configuration(robot), stack, ee, sc.trajectory(),
                               args.duration or sc.duration, sc.dt, method, progress=False, scenario=sc.name)

    print(f"{sc.description}\n{'method':16s} {'min dist [m]':>13s} {'max err [m]':>12s}")
    for label, log in logs.items():
        r = log.metrics()
        print(f"{label:16s} {r['min_distance']:13.4f} {r['max_tracking_error']:12.2e}")

    log = logs["dls"]  # the closest approach without avoidance
    _, scene = sc.setup()
    state = tq.State(robot, log.q[int(np.argmin(log.min_distance))], scene)
    J = state.frame_jacobian("ee")[:2]          # x, y rows of the tool
    N = np.eye(robot.nv) - np.linalg.pinv(J) @ J  # null-space projector of the tool task
    cp = min(state.critical_points(), key=lambda c: c.distance)
    print(f"at d = {cp.distance:.3f} m ({cp.link}): singular values of J_o N (2x3): "
          f"{np.round(np.linalg.svd(cp.jacobian[:2] @ N, compute_uv=False), 4)}, of J_do N (1x3): "
          f"{np.round(np.linalg.svd(cp.jacobian_1d @ N, compute_uv=False), 4)}")

    args.out.mkdir(parents=True, exist_ok=True)
    for label, log in logs.items():
        name = label.split()[0]
        print("wrote", plots.plot_three_panel(log, args.out / f"planar3_reduced_{name}_three_panel.png", d_m=sc.d_m,
                                              title=f"{sc.name}: {label}"))
        print("wrote", plots.plot_arm_motion(robot, log, scene, args.out / f"planar3_reduced_{name}_arm.png",
                                             line=(sc.p1, sc.p2), title=f"{sc.name}: {label}"))
    print("wrote", plots.plot_method_comparison(logs, args.out / "planar3_reduced_comparison.png", d_m=sc.d_m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
