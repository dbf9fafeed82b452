"""A DMP as an online task source: the Cartesian DMP (44)-(48) stepped one control step at a time, its
coupling term (49)-(54) evaluated against the scene's obstacles where they are *now*.

Section 6.2 of the paper (errata in docs/equations.md, "Dynamic movement primitives"): the
DMP encodes the tool's task-space motion; adding ``C_t`` to (44),

    tau zdot = alpha_z (beta_z (g - y) - z) + f(x) + C_t                                    (44), (54)
    tau ydot = z                                                                             (45)
    C_t = gamma sig(||o - y||) R ydot (pi - phi) exp(-beta phi)                             (49)-(53)

bends the tool's path around an obstacle, and the phase (48) ``tau xdot = -alpha_x x`` with the
critically damped attractor brings it back to the learned motion afterwards. The DMP only keeps the *tool
point* away; the rest of the arm is kept away by the velocity-level controllers of sections 4-5 (the
null-space methods or the QPs), which is what this module connects: a ``DMPTarget`` is a trajectory for
``taskqp.sim.simulate`` (``sample(t) -> (position, velocity)``) and can feed any ``PositionTask`` or
``FrameTask`` directly (``feed(task, dt)``), e.g. from a ``before_step`` hook for a second arm.

Units: time in s, positions in m, velocities in m/s.

Typical use::

    dmp = DMP(n_basis=30).fit(t, y)                               # a (T, 3) demonstration
    source = DMPTarget(dmp, obstacles=scene, margin=0.06, t0=0.1)
    log = simulate(robot, scene, q0, [ee, avoid, posture], ee, source, duration, dt, "hqp", ...)
    source.path().y                                               # the DMP path actually generated
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError
from .dmp import DMP, ROLLOUT_MARGIN

__all__ = ["DMPPath", "DMPTarget", "InflatedObstacle"]

_TIME_TOL = 1e-9  # s: two query times closer than this are the same sample


@dataclass
class InflatedObstacle:
    """What the coupling term (49) sees of one obstacle: its *current* centre (m), its radius plus a margin
    (m) and its velocity (m/s). Built afresh from the scene at every DMP step, so moving obstacles are seen
    where they are."""

    position: np.ndarray
    radius: float
    velocity: np.ndarray | None = None


@dataclass
class DMPPath:
    """The samples a ``DMPTarget`` generated so far: ``t`` (T,) s (simulation time, ``t0`` included),
    ``y`` (T, 3) m, ``yd`` (T, 3) m/s, ``ydd`` (T, 3) m/s^2 (the acceleration applied over the step that
    ended at the sample; zero for the first)."""

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray


class DMPTarget:
    """Step a 3-D Cartesian DMP online and serve it as the target of a position or frame task.

    Parameters
    ----------
    dmp:
        A fitted ``DMP`` with 3 DOFs (Cartesian position, m). It is copied (a shallow copy sharing the learned
        weights), so several sources may share one learned DMP; the copy's online state is ``self.dmp.state``.
    obstacles:
        What the coupling term (49)-(54) avoids: a ``Scene``, an obstacle, a list of obstacles (anything with
        ``.position``, optionally ``.radius`` and ``.velocity``) or of 3-vectors, or a callable returning one of
        these. Read again at *every* DMP step, so obstacles moved between steps (``Scene.set_time``, assigned
        positions) are avoided where they are. ``None``: no coupling, the plain DMP (44)-(48).
    goal, start:
        (3,) m; default the demonstration's last and first samples (the DMP's ``reset``).
    tau:
        Temporal scaling (s) of (44), (45), (48); default the demonstrated duration.
    t0:
        Simulation time (s) at which the DMP starts; before it the source holds ``start`` at rest.
    margin:
        Added to every obstacle's radius (m) for the coupling term: the DMP steers the tool *point*, so the
        margin should cover the tool's own radius plus the wanted clearance. Default 0.
    max_step:
        Longest integration step (s); a query further ahead than this is reached in several steps. Default
        0.002 s.
    actual:
        Optional callable returning the robot's measured tool position (3,) m; passed to ``DMP.step`` as
        ``actual`` so that phase stopping (``DMP.phase_stop > 0``) waits for a lagging robot.

    ``sample(t)`` expects non-decreasing ``t`` (the simulation loop asks for ``t`` and ``t + dt`` each step):
    a time beyond the last generated sample advances the DMP to it, an earlier time is answered from the
    recorded path (linear interpolation between generated samples). A query more than ``far`` s after ``t0``
    (default ``100 tau``; ``simulate`` asks ``sample(1e9)`` for the final goal) returns the goal ``g`` at rest
    without stepping.
    """

    def __init__(self, dmp: DMP, obstacles: Any = None, goal: ArrayLike | None = None,
                 tau: float | None = None, start: ArrayLike | None = None, t0: float = 0.0,
                 margin: float = 0.0, max_step: float = 0.002,
                 actual: Callable[[], ArrayLike] | None = None, far: float | None = None) -> None:
        if not isinstance(dmp, DMP):
            raise InvalidInputError(f"DMPTarget: expected a taskqp DMP, received {type(dmp).__name__}")
        if not dmp.is_fitted:
            dmp._require_fit()
        if dmp.dofs != 3:
            raise InvalidInputError(f"DMPTarget: needs a 3-D (Cartesian position) DMP, this one has "
                                    f"{dmp.dofs} DOFs")
        self.dmp = copy.copy(dmp)
        self.dmp._psi = np.empty(dmp.n_basis)      # own scratch buffer: the copies step independently
        self.obstacles = obstacles
        self.t0 = float(t0)
        if not math.isfinite(self.t0):
            raise InvalidInputError(f"DMPTarget.t0: expected a finite time, received {t0}")
        self.margin = positive(margin, "DMPTarget.margin", allow_zero=True)
        self.max_step = positive(max_step, "DMPTarget.max_step")
        self.actual = actual
        self._init = (start, goal, tau)
        self.reset()
        self.far = 100.0 * self.tau if far is None else positive(far, "DMPTarget.far")
        self._feed_t = 0.0

    # -- state ------------------------------------------------------------------------------------------
    def reset(self, start: ArrayLike | None = None, goal: ArrayLike | None = None,
              tau: float | None = None) -> None:
        """Restart the motion at phase ``x = 1`` (48); arguments left None keep the constructor's values."""
        s0, g0, tau0 = self._init
        st = self.dmp.reset(start=s0 if start is None else start, goal=g0 if goal is None else goal,
                            tau=tau0 if tau is None else tau)
        self._t = [self.t0]
        self._y = [st.y.copy()]
        self._yd = [st.yd.copy()]
        self._ydd = [np.zeros(3)]
        self._feed_t = 0.0

    @property
    def start(self) -> np.ndarray:
        """Start position of the motion (3,) m."""
        return self.dmp.state.start.copy()

    @property
    def goal(self) -> np.ndarray:
        """Goal ``g`` of (44) (3,) m; assign to move the goal online (the attractor follows at once)."""
        return self.dmp.state.goal.copy()

    @goal.setter
    def goal(self, value: ArrayLike) -> None:
        self.dmp.state.goal[:] = as_vector(value, 3, "DMPTarget.goal")

    @property
    def tau(self) -> float:
        """Temporal scaling tau (s)."""
        return float(self.dmp.state.tau)

    @property
    def duration(self) -> float:
        """Nominal length of the motion (s): ``1.2 tau``, the span of ``DMP.rollout`` (x has decayed to 0.4 %)."""
        return ROLLOUT_MARGIN * self.tau

    @property
    def t_end(self) -> float:
        """``t0 + duration`` (s)."""
        return self.t0 + self.duration

    @property
    def time(self) -> float:
        """Simulation time (s) of the last generated sample."""
        return self._t[-1]

    @property
    def position(self) -> np.ndarray:
        """DMP position ``y`` (3,) m at ``time``."""
        return self._y[-1].copy()

    @property
    def velocity(self) -> np.ndarray:
        """DMP velocity ``ydot = z / tau`` (3,) m/s at ``time``."""
        return self._yd[-1].copy()

    def path(self) -> DMPPath:
        """Every sample generated since the last ``reset`` (arrays, copies)."""
        return DMPPath(np.array(self._t), np.array(self._y), np.array(self._yd), np.array(self._ydd))

    def current_obstacles(self) -> list[Any] | None:
        """The obstacles as the coupling term sees them now: current centres, radii + ``margin`` (m)."""
        source = self.obstacles() if callable(self.obstacles) and not hasattr(self.obstacles, "position") \
            else self.obstacles
        if source is None:
            return None
        if _is_single(source):
            source = [source]
        out: list[Any] = []
        for ob in _iterate(source):
            if hasattr(ob, "points"):
                if self.margin:
                    raise InvalidInputError("DMPTarget.margin: not supported for point clouds; give the "
                                            "cloud's own radius instead")
                out.append(ob)
            elif hasattr(ob, "position"):
                radius = float(getattr(ob, "radius", 0.0) or 0.0)
                velocity = getattr(ob, "velocity", None)
                out.append(InflatedObstacle(np.array(ob.position, dtype=float), radius + self.margin,
                                            None if velocity is None else np.array(velocity, dtype=float)))
            else:
                out.append(InflatedObstacle(as_vector(ob, 3, "DMPTarget obstacle position"), self.margin))
        return out

    # -- stepping -----------------------------------------------------------------------------------------
    def advance(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Step the DMP by ``dt`` (s) from its last sample (obstacles read now); returns ``(y, ydot)``."""
        dt = positive(dt, "DMPTarget.advance dt")
        actual = None if self.actual is None else as_vector(self.actual(), 3, "DMPTarget.actual()")
        y, yd, ydd = self.dmp.step(dt, obstacles=self.current_obstacles(), actual=actual)
        self._t.append(self._t[-1] + dt)
        self._y.append(y)
        self._yd.append(yd)
        self._ydd.append(ydd)
        return y.copy(), yd.copy()

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """DMP position (3,) m and velocity (3,) m/s at simulation time ``t`` (s).

        Before ``t0``: the start at rest. Beyond the last generated sample: the DMP is stepped (steps of at
        most ``max_step``, the coupling term (49)-(54) against the obstacles where they are now) up to ``t``.
        Within the generated path: the recorded samples (interpolated between them). More than ``far`` s after
        ``t0``: the goal at rest, without stepping.
        """
        t = float(t)
        if not math.isfinite(t):
            raise InvalidInputError(f"DMPTarget.sample: expected a finite time, received {t}")
        if t <= self.t0 + _TIME_TOL:
            return self._y[0].copy(), np.zeros(3) if t < self.t0 - _TIME_TOL else self._yd[0].copy()
        if t - self.t0 > self.far:
            return self.goal, np.zeros(3)
        last = self._t[-1]
        if t > last + _TIME_TOL:
            while t - self._t[-1] > self.max_step + _TIME_TOL:
                self.advance(self.max_step)
            self.advance(t - self._t[-1])
            return self._y[-1].copy(), self._yd[-1].copy()
        if t >= last - _TIME_TOL:
            return self._y[-1].copy(), self._yd[-1].copy()
        return self._lookup(t)

    def _lookup(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        times = self._t
        k = int(np.searchsorted(times, t))
        k = min(max(k, 1), len(times) - 1)
        if abs(times[k] - t) <= _TIME_TOL:
            return self._y[k].copy(), self._yd[k].copy()
        if abs(times[k - 1] - t) <= _TIME_TOL:
            return self._y[k - 1].copy(), self._yd[k - 1].copy()
        u = (t - times[k - 1]) / (times[k] - times[k - 1])
        return ((1.0 - u) * self._y[k - 1] + u * self._y[k], (1.0 - u) * self._yd[k - 1] + u * self._yd[k])

    def feed(self, task: Any, dt: float, t: float | None = None) -> np.ndarray:
        """Set ``task``'s target to the DMP at ``t`` (s) and its feed-forward to the DMP's motion over the step.

        ``task`` is a ``PositionTask`` or ``FrameTask`` (anything with ``set_target(position, velocity)``;
        a frame task keeps its target orientation). The feed-forward ``(y(t + dt) - y(t)) / dt`` (m/s) is the
        target's exact motion over the control step (the same discrete feed-forward ``simulate`` uses), which
        is also the DMP velocity at ``t + dt`` of the semi-implicit Euler step (45). ``t`` defaults to an
        internal clock that starts at 0 and advances by ``dt`` per call. Returns the target position (m).
        """
        dt = positive(dt, "DMPTarget.feed dt")
        if t is None:
            t = self._feed_t
        position, _ = self.sample(t)
        nxt, _ = self.sample(t + dt)
        velocity = (nxt - position) / dt
        rows = getattr(task, "_allowed", ("x", "y", "z"))
        if len(rows) == 6:
            velocity = np.concatenate([velocity, np.zeros(3)])
        task.set_target(position, velocity=velocity)
        self._feed_t = t + dt
        return position

    def __repr__(self) -> str:
        kind = "no coupling" if self.obstacles is None else f"coupling, margin {self.margin} m"
        return (f"DMPTarget(tau={self.tau:.3g} s, t0={self.t0:g} s, {kind}, "
                f"{len(self._t)} samples up to {self._t[-1]:.3f} s)")


def _is_single(source: Any) -> bool:
    """True for one obstacle (an object with ``.position`` or ``.points``, or one 3-vector), not a collection."""
    if hasattr(source, "position") or hasattr(source, "points"):
        return True
    if isinstance(source, np.ndarray):
        return source.ndim == 1
    return isinstance(source, (list, tuple)) and len(source) == 3 and all(
        isinstance(e, (int, float, np.number)) and not isinstance(e, bool) for e in source)


def _iterate(source: Any) -> Iterable[Any]:
    if isinstance(source, np.ndarray) and source.ndim == 2:
        return list(source)
    return source
