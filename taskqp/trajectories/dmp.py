"""Discrete dynamic movement primitives with an obstacle-avoidance coupling term (paper section 6).

Equations (the paper's numbers; errata in docs/equations.md):

- (44) ``tau zdot = alpha_z (beta_z (g - y) - z) + f(x) + C_t``   (``+ C_t``: (54), corrected)
- (45) ``tau ydot = z``
- (46) ``f(x) = sum_i w_i Psi_i(x) x / sum_i Psi_i(x)``  (optionally times a goal scaling, see ``DMP``)
- (47) ``Psi_i(x) = exp(-h_i (x - c_i)^2)``
- (48) ``tau xdot = -alpha_x x``, ``x(0) = 1``; one canonical system drives every degree of freedom.
- (49)-(53) ``C_t = gamma sig(||o - y||) R ydot (pi - phi) exp(-beta phi)``, see ``ObstacleCoupling`` (in
  ``coupling.py``).

Units: time in s, positions in m (or rad for joint-space DMPs), velocities in m/s. ``z = tau ydot`` is the
"phase velocity" (m): it does not change when the same motion is played at another ``tau``.

Typical use::

    dmp = DMP(n_basis=30).fit(t, y)                       # t (T,), y (T, 3): a demonstration
    roll = dmp.rollout(dt=0.002, goal=g, obstacles=[Sphere(0.08, position=o)])
    dmp.reset(); y, yd, ydd = dmp.step(0.002, obstacles=scene)   # every control step
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError, ShapeError, TaskqpError
from .coupling import ObstacleCoupling, obstacle_points, parse_obstacles, shift_obstacles

__all__ = ["DMP", "DMPRollout", "DMPState", "NotFittedError", "ObstacleCoupling"]

ROLLOUT_MARGIN = 1.2  # rollout() runs until ROLLOUT_MARGIN * tau unless a duration is given


class NotFittedError(TaskqpError):
    """The DMP was used (rollout, reset, step) before ``fit`` gave it a demonstration."""


# ------------------------------------------------------------------------------------------------------------
# DMP
# ------------------------------------------------------------------------------------------------------------
@dataclass
class DMPState:
    """State of a running DMP (live: ``DMP.step`` updates it in place).

    ``t`` time since reset (s); ``x`` phase (48); ``y`` position (dofs, m); ``z = tau ydot`` (dofs, m);
    ``start``, ``goal`` (dofs, m); ``tau`` (s).
    """

    t: float
    x: float
    y: np.ndarray
    z: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    tau: float
    scale: np.ndarray = field(repr=False)   # per-DOF forcing-term scale (1 unless goal_scaling)

    @property
    def yd(self) -> np.ndarray:
        """Velocity ``z / tau`` (m/s)."""
        return self.z / self.tau


@dataclass
class DMPRollout:
    """Result of ``DMP.rollout``: samples at ``t`` (T',) s.

    ``y``, ``yd``, ``ydd``: (T', dofs) position (m), velocity (m/s), acceleration (m/s^2, the one applied
    from sample k to k+1; the last row is evaluated at the final state); ``x`` (T',) the phase (48);
    ``coupling`` (T', dofs) the coupling term ``C_t`` (m, zero without obstacles) applied at each sample.
    """

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray
    x: np.ndarray
    coupling: np.ndarray


class _FitParameter:
    """A DMP parameter the basis (47) or the fitted weights depend on: validated on every write, and fixed once
    ``fit`` has used it (the weights would no longer reproduce the demonstration)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.private = name, f"_{name}"

    def __get__(self, dmp: Any, owner: type | None = None) -> Any:
        return self if dmp is None else getattr(dmp, self.private)

    def __set__(self, dmp: Any, value: Any) -> None:
        checked = _check_n_basis(value) if self.name == "n_basis" else positive(value, f"DMP.{self.name}")
        if dmp.weights is not None:
            raise InvalidInputError(f"DMP.{self.name}: the weights were fitted with {self.name} = "
                                    f"{getattr(dmp, self.private)}; build a DMP with {self.name}={checked!r} "
                                    "and fit it")
        setattr(dmp, self.private, checked)
        dmp._build_basis()


def _check_n_basis(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
        raise InvalidInputError(f"DMP.n_basis: expected an integer >= 2, received {value!r}")
    return int(value)


class DMP:
    """Discrete dynamic movement primitive, (44)-(48), any number of DOFs sharing one phase (48).

    Parameters
    ----------
    n_basis:
        Number ``N`` of radial basis functions (47), >= 2. Centres ``c_i`` are spaced evenly in *time* over
        ``[0, tau]`` (``c_i = exp(-alpha_x i / (N - 1))``), widths ``h_i = 1 / (c_{i+1} - c_i)^2`` (the last
        copies its neighbour), so neighbours overlap at ``exp(-1)``.
    alpha_z:
        ``alpha_z`` of (44), dimensionless. Default 25.
    beta_z:
        ``beta_z`` of (44); default ``alpha_z / 4`` (critically damped, unique attractor ``y = g, z = 0``).
    alpha_x:
        ``alpha_x`` of (48); default 4.6 so that ``x(tau) = exp(-4.6) = 0.01``: the forcing term has faded
        when the demonstrated duration is over.
    coupling:
        The coupling term used when obstacles are given (a 3-D DMP only): an ``ObstacleCoupling`` (None:
        ``ObstacleCoupling()`` with its documented defaults) or any callable
        ``(y, yd, obstacles, tau) -> (3,)`` (m), called with obstacles that have ``.position``, ``.radius``
        and ``.velocity``.
    goal_scaling:
        False (default): the forcing term is the paper's (46), ``f(x)`` with no goal factor; a new goal moves
        the attractor and the learned shape is added unchanged. True: the common variant of Ijspeert et al.,
        ``f`` times ``(g - y0) / (g_demo - y0_demo)`` per DOF, which stretches the learned shape to the new
        start-goal vector (a DOF whose demonstrated displacement is below ``1e-6`` of the motion's extent keeps
        scale 1, so a flat DOF neither divides by zero nor loses its shape).
    phase_stop:
        ``alpha_px`` (1/m^2) of phase stopping: with ``actual`` given to ``step``, the phase runs as
        ``tau xdot = -alpha_x x / (1 + alpha_px ||actual - y||^2)``, so the motion waits for a robot that lags.
        Default 0 (off; plain (48)).
    """

    def __init__(self, n_basis: int = 30, alpha_z: float = 25.0, beta_z: float | None = None,
                 alpha_x: float | None = None, coupling: ObstacleCoupling | Callable[..., Any] | None = None,
                 goal_scaling: bool = False, phase_stop: float = 0.0) -> None:
        self.weights: np.ndarray | None = None     # (dofs, N), w_i of (46)
        self._n_basis = _check_n_basis(n_basis)
        self._alpha_z = positive(alpha_z, "DMP.alpha_z")
        self._beta_z = self._alpha_z / 4.0 if beta_z is None else positive(beta_z, "DMP.beta_z")
        self._alpha_x = 4.6 if alpha_x is None else positive(alpha_x, "DMP.alpha_x")
        self._build_basis()
        self.coupling = coupling
        self.goal_scaling = bool(goal_scaling)
        self.phase_stop = phase_stop
        self.tau: float | None = None              # demonstrated duration, s
        self.start: np.ndarray | None = None       # y0 of the demonstration
        self.goal: np.ndarray | None = None        # g of the demonstration (its last sample)
        self.dofs: int | None = None
        self._z0: np.ndarray | None = None
        self._demo_disp: np.ndarray | None = None
        self._flat: np.ndarray | None = None
        self._state: DMPState | None = None

    # -- parameters (validated on every write) ----------------------------------------------------------
    n_basis = _FitParameter()   # number of basis functions (47), an integer >= 2
    alpha_z = _FitParameter()   # gain alpha_z of (44), > 0
    beta_z = _FitParameter()    # gain beta_z of (44), > 0
    alpha_x = _FitParameter()   # decay alpha_x of the phase (48), > 0

    def _build_basis(self) -> None:
        """Centres c_i and widths h_i of the basis functions (47) for ``n_basis`` and ``alpha_x``."""
        i = np.arange(self._n_basis)
        self.centers = np.exp(-self._alpha_x * i / (self._n_basis - 1))                # c_i of (47)
        spacing = np.abs(np.diff(self.centers))
        self.widths = 1.0 / np.append(spacing, spacing[-1]) ** 2                       # h_i of (47)
        self._psi = np.empty(self._n_basis)

    @property
    def coupling(self) -> ObstacleCoupling | Callable[..., Any]:
        """The coupling term used with obstacles: an ObstacleCoupling or a callable (None: the default one)."""
        return self._coupling

    @coupling.setter
    def coupling(self, value: ObstacleCoupling | Callable[..., Any] | None) -> None:
        if value is not None and not callable(value):
            raise InvalidInputError(f"DMP.coupling: expected an ObstacleCoupling or a callable, "
                                    f"received {value!r}")
        self._coupling = ObstacleCoupling() if value is None else value

    @property
    def phase_stop(self) -> float:
        """Phase-stopping gain, 1/m^2 (>= 0; 0: off)."""
        return self._phase_stop

    @phase_stop.setter
    def phase_stop(self, value: float) -> None:
        self._phase_stop = positive(value, "DMP.phase_stop", allow_zero=True)

    def __repr__(self) -> str:
        fitted = f"dofs={self.dofs}, tau={self.tau:.3g} s" if self.is_fitted else "not fitted"
        return f"DMP(n_basis={self.n_basis}, alpha_z={self.alpha_z}, alpha_x={self.alpha_x}, {fitted})"

    @property
    def is_fitted(self) -> bool:
        """True once ``fit`` has learned weights."""
        return self.weights is not None

    # -- learning ------------------------------------------------------------------------------------
    def basis(self, x: float | np.ndarray) -> np.ndarray:
        """The basis functions eq. (47) ``Psi_i(x)`` at phase(s) ``x``: (N,) for a scalar, (T, N) for (T,)."""
        xa = np.asarray(x, dtype=float)
        return np.exp(-self.widths * (xa[..., None] - self.centers) ** 2)

    def fit(self, t: ArrayLike, y: ArrayLike,
            method: Literal["lstsq", "lwr"] = "lstsq") -> DMP:
        """Learn the weights eq. (46) from a demonstration; returns ``self``.

        ``t`` (T,) s, strictly increasing, T >= 2; ``y`` (T, dofs) m (or (T,) for one DOF). ``tau`` is the
        duration ``t[-1] - t[0]``, ``y0 = y[0]``, ``g = y[-1]``. Velocities and accelerations come from
        ``np.gradient`` on the (possibly non-uniform) time stamps; the target of the forcing term is
        ``f_target = tau^2 ydd - alpha_z (beta_z (g - y) - tau yd)`` from (44)-(45).

        ``method="lstsq"`` (default): one global least-squares fit of all weights of (46) (with a tiny ridge,
        1e-10 of the mean diagonal), each sample weighted by its time step ``s`` so non-uniform sampling is
        weighted as an integral over time. ``"lwr"``: locally weighted regression, one weighted fit per basis
        function (refs [58], [62] of the paper), ``w_i = sum s Psi_i x f / sum s Psi_i x^2``; it smooths
        between neighbouring basis functions, so it reproduces a 1 s minimum-jerk demonstration about 10
        times less accurately (0.5 % of the extent with 30 basis functions, 0.06 % for "lstsq") and ends
        about 1 mm from the goal at ``1.2 tau`` (0.04 mm for "lstsq").
        """
        t_arr = as_vector(t, None, "DMP.fit t")
        y_arr = np.asarray(y, dtype=float)
        if y_arr.ndim == 1:
            y_arr = y_arr[:, None]
        if y_arr.ndim != 2:
            raise ShapeError("DMP.fit y", "(T, dofs) or (T,)", y_arr.shape)
        if y_arr.shape[0] != t_arr.shape[0]:
            raise ShapeError("DMP.fit y (one row per time stamp)", (t_arr.shape[0], "dofs"), y_arr.shape)
        if y_arr.shape[1] == 0:
            raise ShapeError("DMP.fit y", "(T, dofs >= 1)", y_arr.shape)
        if t_arr.shape[0] < 2:
            raise InvalidInputError(f"DMP.fit: a demonstration needs at least two samples, "
                                    f"received {t_arr.shape[0]}")
        if not np.all(np.isfinite(y_arr)):
            raise InvalidInputError("DMP.fit y: contains NaN or inf")
        if not np.all(np.diff(t_arr) > 0):
            k = int(np.argmin(np.diff(t_arr)))
            raise InvalidInputError(f"DMP.fit t: time stamps must be strictly increasing (t[{k}] = "
                                    f"{t_arr[k]}, t[{k + 1}] = {t_arr[k + 1]})")
        if method not in ("lwr", "lstsq"):
            raise InvalidInputError(f"DMP.fit method: expected 'lwr' or 'lstsq', received {method!r}")
        ts = t_arr - t_arr[0]
        tau = float(ts[-1])
        edge: Literal[1, 2] = 2 if ts.shape[0] >= 3 else 1
        yd = np.gradient(y_arr, ts, axis=0, edge_order=edge)
        ydd = np.gradient(yd, ts, axis=0, edge_order=edge)
        y0, g = y_arr[0].copy(), y_arr[-1].copy()
        f_target = tau * tau * ydd - self.alpha_z * (self.beta_z * (g - y_arr) - tau * yd)   # (T, dofs)
        x = np.exp(-self.alpha_x * ts / tau)                                                # (48)
        psi = self.basis(x)                                                                 # (T, N)
        s = np.gradient(ts)                                                                 # time weights
        if method == "lwr":
            num = (psi * (s * x)[:, None]).T @ f_target                                     # (N, dofs)
            den = (psi * (s * x * x)[:, None]).sum(axis=0)                                  # (N,)
            w = num / np.maximum(den, 1e-300)[:, None]
        else:
            A = psi * (x / psi.sum(axis=1))[:, None]                                        # (T, N)
            sq = np.sqrt(s)[:, None]
            Aw = A * sq
            lam = 1e-10 * np.trace(Aw.T @ Aw) / self.n_basis
            w = np.linalg.solve(Aw.T @ Aw + lam * np.eye(self.n_basis), Aw.T @ (f_target * sq))
        self.weights = np.ascontiguousarray(w.T)
        self.tau, self.start, self.goal, self.dofs = tau, y0, g, y_arr.shape[1]
        self._z0 = tau * yd[0]
        extent = float(np.max(np.ptp(y_arr, axis=0)))
        self._demo_disp = g - y0
        self._flat = np.abs(self._demo_disp) <= 1e-6 * max(extent, 1e-300)
        self._state = None
        return self

    def forcing(self, x: float) -> np.ndarray:
        """The forcing term eq. (46) ``f(x)`` (dofs,) at phase ``x`` (without goal scaling)."""
        self._require_fit()
        psi = self.basis(float(x))
        return self.weights @ psi * (float(x) / psi.sum())

    # -- online stepping -------------------------------------------------------------------------------
    def reset(self, start: ArrayLike | None = None, goal: ArrayLike | None = None,
              tau: float | None = None) -> DMPState:
        """Start a new motion for ``step``: phase ``x = 1`` eq. (48), ``y = start``, ``z`` = demonstrated start.

        ``start``, ``goal`` (dofs,) m default to the demonstration's first and last samples; ``tau`` (s)
        defaults to the demonstrated duration (``2 tau`` plays the motion at half speed). The initial
        velocity is the demonstration's (``z0 = tau_demo yd_demo(0)``, zero for a demonstration from rest).
        Returns the live ``DMPState``.
        """
        self._state = self._new_state(start, goal, tau)
        return self._state

    @property
    def state(self) -> DMPState:
        """The live state of the online DMP (``reset()`` with the defaults is implied if it was not called)."""
        if self._state is None:
            self.reset()
        return self._state  # type: ignore[return-value]

    @property
    def y(self) -> np.ndarray:
        """Current position of the online DMP (dofs,) m; assign to perturb it."""
        return self.state.y

    @y.setter
    def y(self, value: ArrayLike) -> None:
        st = self.state
        st.y[:] = as_vector(value, self.dofs, "DMP.y")

    def push(self, dy: ArrayLike, dyd: ArrayLike | None = None) -> None:
        """Perturb the online DMP: ``y += dy`` (m) and optionally ``ydot += dyd`` (m/s).

        The attractor (44)-(45) is critically damped and ``f`` depends on the phase only, so the state returns
        to the learned motion with the time constant ``2 tau / alpha_z`` (perturbation rejection).
        """
        st = self.state
        st.y += as_vector(dy, self.dofs, "DMP.push dy")
        if dyd is not None:
            st.z += st.tau * as_vector(dyd, self.dofs, "DMP.push dyd")

    def step(self, dt: float, obstacles: Iterable[Any] | None = None,
             external: ArrayLike | None = None,
             actual: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the online DMP by ``dt`` (s) and return ``(y, yd, ydd)``, each (dofs,) (copies).

        ``y`` (m) and ``yd`` (m/s) are the new state; ``ydd`` (m/s^2) the acceleration applied over the step,
        ``(yd_new - yd_old) / dt``. Integration: semi-implicit Euler for eq. (44)-(45) (``z`` first, then ``y``
        with the new ``z``), exact exponential for eq. (48). ``obstacles`` (3-D DMP only) as in
        ``ObstacleCoupling.__call__``: their *current* ``.position`` is read at every call, so moving them
        between calls is how moving obstacles are handled. ``external`` (dofs,) m: any further coupling term
        added to (44) next to ``C_t``. ``actual`` (dofs,) m: the measured robot position, for phase stopping
        (``phase_stop > 0``).
        """
        st = self.state
        dt = positive(dt, "DMP.step dt")
        parsed = self._obstacles(obstacles, velocities=getattr(self.coupling, "relative_velocity", True))
        ext = None if external is None else as_vector(external, self.dofs, "DMP.step external")
        err2 = 0.0
        if actual is not None and self.phase_stop > 0.0:
            diff = as_vector(actual, self.dofs, "DMP.step actual") - st.y
            err2 = float(diff @ diff)
        acc, _ = self._advance(st, dt, parsed, ext, err2)
        return st.y.copy(), st.z / st.tau, acc

    # -- batch ---------------------------------------------------------------------------------------
    def rollout(self, dt: float = 0.002, goal: ArrayLike | None = None,
                tau: float | None = None, start: ArrayLike | None = None,
                obstacles: Iterable[Any] | None = None, duration: float | None = None) -> DMPRollout:
        """Integrate the DMP eq. (44)-(48), with the coupling term (49)-(53) added by eq. (54) when ``obstacles``
        are given.

        ``dt`` (s) step; ``goal``, ``start`` (dofs,) m default to the demonstration's; ``tau`` (s) defaults
        to the demonstrated duration; runs until ``duration`` (s), default ``1.2 tau``. ``obstacles`` (3-D
        DMP only): objects with ``.position`` (and optionally ``.radius``, ``.velocity``), point clouds with
        ``.points``, or plain 3-vectors; an obstacle with a ``.velocity`` is moved at that constant velocity
        during the rollout (the objects themselves are not modified). Same integrator as ``step``: stepping
        the online DMP with the same arguments gives the same samples. Does not touch the online state.
        """
        dt = positive(dt, "DMP.rollout dt")
        st = self._new_state(start, goal, tau)
        T = ROLLOUT_MARGIN * st.tau if duration is None else positive(duration, "DMP.rollout duration")
        parsed = self._obstacles(obstacles)
        moving = bool(parsed) and any(item[3] is not None and np.any(np.asarray(item[3]) != 0)
                                      for item in parsed)  # type: ignore[union-attr]
        n = math.floor(T / dt + 1e-9) + 1
        dofs = st.y.shape[0]
        ts = np.empty(n)
        Y = np.empty((n, dofs))
        YD = np.empty((n, dofs))
        YDD = np.empty((n, dofs))
        X = np.empty(n)
        CT = np.zeros((n, dofs))
        for k in range(n):
            ts[k], X[k] = st.t, st.x
            Y[k] = st.y
            YD[k] = st.z / st.tau
            now = shift_obstacles(parsed, st.t) if moving else parsed   # type: ignore[arg-type]
            if k == n - 1:
                zdot, ct = self._derivative(st, now)
                YDD[k] = zdot / st.tau
            else:
                YDD[k], ct = self._advance(st, dt, now, None, 0.0)
            if ct is not None:
                CT[k] = ct
        return DMPRollout(t=ts, y=Y, yd=YD, ydd=YDD, x=X, coupling=CT)

    # -- internals -----------------------------------------------------------------------------------
    def _not_fitted(self) -> NotFittedError:
        return NotFittedError("DMP: call fit(t, y) with a demonstration first")

    def _require_fit(self) -> None:
        if self.weights is None:
            raise self._not_fitted()

    def _obstacles(self, obstacles: Iterable[Any] | None,
                   velocities: bool = True) -> list[tuple[Any, ...]] | None:
        """Parsed obstacles (None without any); the coupling term needs a 3-D DMP."""
        if obstacles is None:
            return None
        if self.dofs != 3:
            try:
                empty = len(obstacles) == 0  # type: ignore[arg-type]
            except TypeError:
                empty = False
            if not empty:
                self._check_coupling_dofs()
        return parse_obstacles(obstacles, velocities) or None

    def _check_coupling_dofs(self) -> None:
        if self.dofs != 3:
            raise InvalidInputError(f"DMP: the obstacle coupling term (49)-(54) needs a 3-D (Cartesian "
                                    f"position) DMP, this one has {self.dofs} DOFs")

    def _new_state(self, start: Any, goal: Any, tau: Any) -> DMPState:
        if (self.weights is None or self.start is None or self.goal is None or self.dofs is None or self.tau is None
                or self._z0 is None or self._flat is None or self._demo_disp is None):  # all set together by fit
            raise self._not_fitted()
        y0 = self.start.copy() if start is None else as_vector(start, self.dofs, "DMP start")
        g = self.goal.copy() if goal is None else as_vector(goal, self.dofs, "DMP goal")
        tau_v = self.tau if tau is None else positive(tau, "DMP tau")
        scale = np.ones(self.dofs)
        if self.goal_scaling:
            scale = np.where(self._flat, 1.0, (g - y0) / np.where(self._flat, 1.0, self._demo_disp))
        return DMPState(t=0.0, x=1.0, y=y0.copy(), z=self._z0.copy(), start=y0, goal=g, tau=float(tau_v),
                        scale=scale)

    def _derivative(self, st: DMPState, parsed: list[tuple[Any, ...]] | None,
                    ext: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """``zdot`` of (44)/(54) (dofs,) m/s and the coupling term (or None) at the state ``st``."""
        x = st.x
        psi = self._psi
        np.subtract(x, self.centers, out=psi)
        np.multiply(psi, psi, out=psi)
        np.multiply(psi, self.widths, out=psi)
        np.negative(psi, out=psi)
        np.exp(psi, out=psi)
        f = self.weights @ psi  # type: ignore[operator]
        f *= x / psi.sum()                                                        # (46)
        if self.goal_scaling:
            f *= st.scale
        acc = self._alpha_z * (self._beta_z * (st.goal - st.y) - st.z)            # (44)
        acc += f
        ct = None
        if parsed:
            ct = np.zeros(3)
            coupling = self.coupling
            if isinstance(coupling, ObstacleCoupling):
                coupling.accumulate(ct, st.y, st.z, st.tau, parsed)
            else:
                ct = as_vector(coupling(st.y, st.z / st.tau, obstacle_points(parsed), st.tau), 3, "coupling term")
            if getattr(coupling, "add_to", "z") == "z":
                acc += ct                                                         # (54)
        if ext is not None:
            acc += ext
        acc /= st.tau
        return acc, ct

    def _advance(self, st: DMPState, dt: float, parsed: list[tuple[Any, ...]] | None,
                 ext: np.ndarray | None, err2: float) -> tuple[np.ndarray, np.ndarray | None]:
        """One semi-implicit Euler step of (44), (45) and an exact step of (48); returns (ydd, C_t)."""
        zdot, ct = self._derivative(st, parsed, ext)
        tau = st.tau
        st.z += zdot * dt
        if ct is not None and getattr(self.coupling, "add_to", "z") == "y":
            st.y += (st.z + ct) * (dt / tau)                                      # printed (45) + C_t
        else:
            st.y += st.z * (dt / tau)                                             # (45)
        rate = self._alpha_x / tau
        if err2 > 0.0:
            rate /= 1.0 + self._phase_stop * err2                                 # phase stopping
        st.x *= math.exp(-rate * dt)                                              # (48), exact
        st.t += dt
        return zdot / tau, ct
