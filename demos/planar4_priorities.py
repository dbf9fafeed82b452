"""Fig. 14: three 2-D control-point tasks on a 4-DOF arm (6 rows, 4 joints), ranked by PWDLS priority factors.

No exact solution exists, so the priority factors p (eq. 37-39) decide which point gives way. A task's
``weight`` is 1/p; the three tasks share one level (an inner list) and ``tq.solve(..., method="pwdls")`` solves
the weighted, damped least-squares problem. Each point follows its own line (the directions conflict); the
demo runs the paper's four sets p = [1,1,1], [1,a,a²], [a,1,a²], [a,a²,1] and prints, per point, the mean
velocity residual ‖J_i q̇ − ẋ_i‖ (the task with the smallest p gives way least) and the final position error.
It also draws the task mappings A = J_E J_E# (42) at the start configuration, as in the paper's figure.

    python demos/planar4_priorities.py [--duration 1.0] [--out out/planar4_priorities]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import taskqp as tq
from taskqp.scenarios import get_scenario
from taskqp.trajectories import LineTrajectory
from taskqp.viz import plots


def run(sc, priorities: list[float], duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (T,) s, tracking errors (T, 3) m and velocity residuals (T, 3) m/s of the three control points."""
    robot = tq.load_robot(sc.robot)
    q = np.array(sc.q_seed)
    state = tq.State(robot, q)
    tasks = [tq.PositionTask(f, gain=sc.gain, axes="xy", weight=1.0 / p) for f, p in zip(sc.frames, priorities,
                                                                                         strict=True)]
    lines = [LineTrajectory(state.frame_position(f), state.frame_position(f) + np.array(s), sc.v_max, sc.a_max,
                            t0=0.1) for f, s in zip(sc.frames, sc.shifts, strict=True)]
    times, errors, residuals = np.arange(0.0, duration + sc.dt / 2, sc.dt), [], []
    for t in times:
        state.update(q)
        for task, line in zip(tasks, lines, strict=True):
            target, _ = line.sample(t)
            task.set_target(target, velocity=(line.sample(t + sc.dt)[0] - target) / sc.dt)
        errors.append([np.linalg.norm((line.sample(t)[0] - state.frame_position(f))[:2])
                       for f, line in zip(sc.frames, lines, strict=True)])
        sol = tq.solve(state, [tasks], method="pwdls", damping=sc.damping)  # [tasks]: one weighted level
        residuals.append([sol.residuals[task.name] for task in tasks])
        q = robot.integrate(q, sol.qdot, sc.dt)
    return times, np.array(errors), np.array(residuals)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated time in s (default 2 s)")
    parser.add_argument("--out", type=Path, default=Path("out/planar4_priorities"), help="output folder")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be a positive number of seconds")
    sc = get_scenario("planar4-priorities")
    sets = [sc.priorities(m) for m in sc.methods]
    args.out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True, sharey=True).ravel()
    print(f"{sc.description}\n{'':16s}" + "".join(f"{f + ' res [m/s]':>17s}" for f in sc.frames)
          + "".join(f"{f + ' err [m]':>15s}" for f in sc.frames))
    for ax, p in zip(axes, sets, strict=True):
        t, err, res = run(sc, p, args.duration or sc.duration)
        label = "p = [" + ", ".join(f"{v:g}" for v in p) + "]"
        print(f"{label:16s}" + "".join(f"{r:17.4f}" for r in res.mean(axis=0)) + "".join(f"{e:15.4f}" for e in err[-1]))
        for k, frame in enumerate(sc.frames):
            ax.plot(t, err[:, k], label=frame)
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.supxlabel("time [s]")
    fig.supylabel("control-point tracking error [m]")
    fig.savefig(args.out / "planar4_priorities_errors.png", dpi=100)
    print("wrote", args.out / "planar4_priorities_errors.png")
    robot = tq.load_robot(sc.robot)
    print("wrote", plots.plot_priority_ellipses(robot, np.array(sc.q_seed), list(sc.frames), sets,
                                                args.out / "planar4_priorities_ellipses.png", a=sc.a,
                                                damping=sc.damping))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
