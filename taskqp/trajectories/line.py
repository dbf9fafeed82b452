"""Cartesian reference trajectories: the paper's straight line with a trapezoidal speed profile, general
time-parametrised poses (cubic spline in position, C1 interpolation on SO(3) in orientation), and a circle.

Every trajectory has ``duration`` (s) and ``sample(t)``, which returns the reference and its exact time
derivative. Positions are in m, linear velocities in m/s, angular velocities in rad/s (world frame, the
convention of ``FrameTask.set_target``: ``R_d(t+dt) ≈ exp3(ω dt) R_d(t)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._checks import as_matrix, as_vector, positive
from ..exceptions import InvalidInputError, ShapeError

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

__all__ = ["CartesianPath", "CircleTrajectory", "LineTrajectory", "TrapezoidalProfile"]

V_MAX = 0.4
"""The paper's top speed of the end-effector line, m/s."""
A_MAX = 4.0
"""The paper's acceleration of the end-effector line, m/s²."""


def _times(t: ArrayLike, what: str = "t") -> tuple[Array, bool]:
    """``t`` as a finite float array and whether it was a scalar."""
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    if arr.ndim > 1:
        raise ShapeError(what, "() or (n,)", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{what}: contains NaN or inf")
    return arr, arr.ndim == 0


def _rotation(R: object, what: str) -> Array:
    """A rotation matrix (3 x 3, orthonormal, det +1 within 1e-6) from an array or a pinocchio SE3."""
    if isinstance(R, pin.SE3):
        R = R.rotation
    M = as_matrix(R, (3, 3), what)
    if np.abs(M.T @ M - np.eye(3)).max() > 1e-6 or np.linalg.det(M) < 0:
        raise InvalidInputError(f"{what}: not a rotation matrix (R^T R != I or det R < 0)")
    return M


class TrapezoidalProfile:
    """Arc length ``s(t)`` over ``distance`` (m) at most ``v_max`` (m/s) and ``a_max`` (m/s²), from rest to rest.

    Accelerates at ``a_max``, cruises at ``v_max``, decelerates at ``a_max``; when ``distance < v_max²/a_max``
    the top speed is never reached and the profile is a triangle with peak speed ``sqrt(distance a_max)``.
    ``duration = distance/v_max + v_max/a_max`` (trapezoid) or ``2 sqrt(distance/a_max)`` (triangle), s.
    ``s``, ``sdot`` and ``sddot`` take a time in s (scalar or array) and hold s = 0 before 0, s = distance after.
    """

    def __init__(self, distance: float, v_max: float = V_MAX, a_max: float = A_MAX) -> None:
        self.distance = positive(distance, "TrapezoidalProfile.distance", allow_zero=True)
        self.v_max = positive(v_max, "TrapezoidalProfile.v_max")
        self.a_max = positive(a_max, "TrapezoidalProfile.a_max")
        if self.distance >= self.v_max**2 / self.a_max:
            self.v_peak = self.v_max
            self.t_accel = self.v_max / self.a_max
            self.t_cruise = self.distance / self.v_max - self.t_accel
        else:
            self.v_peak = float(np.sqrt(self.distance * self.a_max))
            self.t_accel = self.v_peak / self.a_max
            self.t_cruise = 0.0
        self.duration = 2.0 * self.t_accel + self.t_cruise
        self.triangular = self.v_peak < self.v_max

    def _phases(self, t: ArrayLike) -> tuple[Array, bool, Mask, Mask, Mask, Array]:
        arr, scalar = _times(t)
        tc = np.clip(arr, 0.0, self.duration)
        t1, t2 = self.t_accel, self.t_accel + self.t_cruise
        return tc, scalar, tc < t1, (tc >= t1) & (tc <= t2), tc > t2, self.duration - tc

    @staticmethod
    def _out(value: Array, scalar: bool) -> float | Array:
        return float(value) if scalar else value

    def scalar(self, t: float) -> tuple[float, float]:
        """(s, ṡ) at one time ``t`` (s) with float arithmetic only (same values as ``s`` and ``sdot``)."""
        a, t1, t2 = self.a_max, self.t_accel, self.t_accel + self.t_cruise
        if t <= 0.0:
            return 0.0, 0.0
        if t >= self.duration:
            return self.distance, 0.0
        if t < t1:
            return 0.5 * a * t * t, a * t
        if t <= t2:
            return 0.5 * a * t1 * t1 + self.v_peak * (t - t1), self.v_peak
        rest = self.duration - t
        return self.distance - 0.5 * a * rest * rest, a * rest

    def s(self, t: ArrayLike) -> float | Array:
        """Arc length at time ``t`` (s), m."""
        tc, scalar, acc, cruise, dec, rest = self._phases(t)
        a, t1 = self.a_max, self.t_accel
        out = np.select([acc, cruise, dec], [0.5 * a * tc**2, 0.5 * a * t1**2 + self.v_peak * (tc - t1),
                                             self.distance - 0.5 * a * rest**2])
        return self._out(out, scalar)

    def sdot(self, t: ArrayLike) -> float | Array:
        """Speed at time ``t`` (s), m/s (zero outside [0, duration])."""
        tc, scalar, acc, cruise, dec, rest = self._phases(t)
        out = np.select([acc, cruise, dec], [self.a_max * tc, np.full_like(tc, self.v_peak), self.a_max * rest])
        return self._out(out, scalar)

    def sddot(self, t: ArrayLike) -> float | Array:
        """Acceleration at time ``t`` (s), m/s² (zero outside the motion; one-sided at the switching times)."""
        arr, scalar = _times(t)
        t1, t2 = self.t_accel, self.t_accel + self.t_cruise
        inside = (arr >= 0.0) & (arr <= self.duration)
        out = np.where(inside & (arr < t1), self.a_max, np.where(inside & (arr > t2), -self.a_max, 0.0))
        return self._out(out.astype(float), scalar)

    def __repr__(self) -> str:
        kind = "triangle" if self.triangular else "trapezoid"
        return (f"TrapezoidalProfile({self.distance:g} m, v_max={self.v_max:g} m/s, a_max={self.a_max:g} m/s², "
                f"{kind}, {self.duration:.4g} s)")


class _PointTrajectory:
    """Shared part of the position-only trajectories (line, circle)."""

    duration: float

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:  # pragma: no cover - interface
        raise NotImplementedError

    def sample_pose(self, t: float, rotation: object = None) -> tuple[pin.SE3, Array]:
        """Pose with a constant ``rotation`` (identity by default) and 6-vector velocity [v (m/s); ω = 0]."""
        position, velocity = self.sample(float(t))
        R = np.eye(3) if rotation is None else _rotation(rotation, "rotation")
        return pin.SE3(R, position), np.concatenate([velocity, np.zeros(3)])


class LineTrajectory(_PointTrajectory):
    """Straight line from ``p1`` to ``p2`` (m) starting at ``t0`` (s) with a :class:`TrapezoidalProfile`.

    ``sample(t)`` gives (position m, velocity m/s): (3,) each for a scalar ``t``, (n, 3) for n times; ``p1``
    before ``t0``, ``p2`` after ``t_end = t0 + duration``, with zero velocity. ``p1 == p2`` is a line of length
    zero (duration 0).
    """

    def __init__(self, p1: ArrayLike, p2: ArrayLike, v_max: float = V_MAX, a_max: float = A_MAX,
                 t0: float = 0.0) -> None:
        self.p1 = as_vector(p1, 3, "LineTrajectory.p1")
        self.p2 = as_vector(p2, 3, "LineTrajectory.p2")
        t0_arr, scalar = _times(t0, "LineTrajectory.t0")
        if not scalar:
            raise ShapeError("LineTrajectory.t0", "()", t0_arr.shape)
        self.t0 = float(t0_arr)
        self.length = float(np.linalg.norm(self.p2 - self.p1))
        self.direction = (self.p2 - self.p1) / self.length if self.length > 0 else np.zeros(3)
        self.profile = TrapezoidalProfile(self.length, v_max, a_max)
        self.duration = self.profile.duration
        self.t_end = self.t0 + self.duration

    @property
    def start(self) -> Array:
        """P1, m."""
        return self.p1.copy()

    @property
    def goal(self) -> Array:
        """P2, m."""
        return self.p2.copy()

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """Position (m) and velocity (m/s) at time ``t`` (s); (3,) each, or (n, 3) for an array of n times."""
        if isinstance(t, float | int) and math.isfinite(t):  # the control-loop path: plain float arithmetic
            s, sd = self.profile.scalar(float(t) - self.t0)
            return self.p1 + s * self.direction, sd * self.direction
        arr, _ = _times(t)
        tau = arr - self.t0
        s = np.asarray(self.profile.s(tau))
        sd = np.asarray(self.profile.sdot(tau))
        position = self.p1 + s[..., None] * self.direction
        velocity = sd[..., None] * self.direction
        return position, velocity

    def __repr__(self) -> str:
        return f"LineTrajectory({self.p1.tolist()} -> {self.p2.tolist()}, {self.length:.4g} m, {self.duration:.4g} s)"


class CircleTrajectory(_PointTrajectory):
    """A point moving at constant speed on a circle: ``center`` (m), ``radius`` (m), plane normal ``normal``
    (counter-clockwise about it), one revolution per ``period`` (s), starting at angle ``phase`` (rad) at t = 0.

    The in-plane axes are ``e1`` (the world x axis projected on the plane, or y when x is nearly normal to it)
    and ``e2 = n × e1``; position ``c + r (cos θ e1 + sin θ e2)`` with ``θ = phase + 2π t / period``. ``sample``
    is periodic for all t; ``duration`` is one period.
    """

    def __init__(self, center: ArrayLike, radius: float, normal: ArrayLike = (0.0, 0.0, 1.0), period: float = 4.0,
                 phase: float = 0.0) -> None:
        self.center = as_vector(center, 3, "CircleTrajectory.center")
        self.radius = positive(radius, "CircleTrajectory.radius")
        n = as_vector(normal, 3, "CircleTrajectory.normal")
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            raise InvalidInputError("CircleTrajectory.normal: must be a non-zero vector")
        self.normal = n / norm
        self.period = positive(period, "CircleTrajectory.period")
        self.phase = float(as_vector(phase, 1, "CircleTrajectory.phase")[0])
        axis = np.eye(3)[0] if abs(self.normal[0]) < 0.9 else np.eye(3)[1]
        e1 = axis - (axis @ self.normal) * self.normal
        self.e1 = e1 / np.linalg.norm(e1)
        self.e2 = np.cross(self.normal, self.e1)
        self.omega = 2.0 * np.pi / self.period
        self.duration = self.period

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """Position (m) and velocity (m/s) at time ``t`` (s); (3,) each, or (n, 3) for an array of n times."""
        arr, _ = _times(t)
        theta = (self.phase + self.omega * arr)[..., None]
        c, s = np.cos(theta), np.sin(theta)
        position = self.center + self.radius * (c * self.e1 + s * self.e2)
        velocity = self.radius * self.omega * (-s * self.e1 + c * self.e2)
        return position, velocity

    def __repr__(self) -> str:
        return (f"CircleTrajectory(center={self.center.tolist()}, radius={self.radius:g} m, "
                f"normal={self.normal.round(4).tolist()}, period={self.period:g} s)")


class CartesianPath:
    """A pose trajectory through key poses at key ``times`` (s, strictly increasing, at least two).

    Position: cubic spline through ``positions`` (K x 3, m), C2; ``rest_at_ends=True`` (default) starts and ends
    at zero velocity (clamped spline), ``False`` uses the natural spline (zero second derivative at the ends).
    Orientation: between key rotations ``R_k`` (K x 3 x 3, rotation matrices or pinocchio SE3; identity when
    None), ``R(t) = R_k exp3(r(τ))`` with ``r`` the cubic Hermite curve from 0 to ``log3(R_k^T R_{k+1})`` whose end
    tangents match the key angular velocities (weighted finite differences of the neighbouring segments,
    zero at the ends with ``rest_at_ends``): C1 on SO(3), and SLERP when all key angular velocities agree.
    Before the first and after the last key time the path holds its end pose with zero velocity.
    """

    def __init__(self, times: ArrayLike, positions: ArrayLike, rotations: Sequence[object] | ArrayLike | None = None,
                 rest_at_ends: bool = True) -> None:
        self.times = as_vector(times, None, "CartesianPath.times")
        K = self.times.shape[0]
        if K < 2:
            raise InvalidInputError(f"CartesianPath.times: at least two key times are needed, received {K}")
        h = np.diff(self.times)
        if np.any(h <= 0):
            k = int(np.flatnonzero(h <= 0)[0])
            raise InvalidInputError(f"CartesianPath.times: must be strictly increasing, but times[{k + 1}] = "
                                    f"{self.times[k + 1]} <= times[{k}] = {self.times[k]}")
        self.positions = as_matrix(positions, (K, 3), "CartesianPath.positions")
        if rotations is None:
            self.rotations = np.tile(np.eye(3), (K, 1, 1))
        else:
            items = list(rotations)  # type: ignore[arg-type]
            if len(items) != K:
                raise ShapeError("CartesianPath.rotations", (K, 3, 3), (len(items), "..."))
            self.rotations = np.array([_rotation(R, f"CartesianPath.rotations[{k}]") for k, R in enumerate(items)])
        self.rest_at_ends = bool(rest_at_ends)
        self._h = h
        self._M = self._spline_second_derivatives()
        self._setup_rotations()
        self.t0 = float(self.times[0])
        self.t_end = float(self.times[-1])
        self.duration = self.t_end - self.t0

    @classmethod
    def from_poses(cls, times: ArrayLike, poses: Sequence[pin.SE3], rest_at_ends: bool = True) -> CartesianPath:
        """Path through pinocchio SE3 key poses."""
        poses = list(poses)
        for k, pose in enumerate(poses):
            if not isinstance(pose, pin.SE3):
                raise InvalidInputError(f"CartesianPath.from_poses: poses[{k}] is a {type(pose).__name__}, "
                                        "expected pinocchio.SE3")
        return cls(times, [p.translation for p in poses], [p.rotation for p in poses], rest_at_ends)

    # -- construction -------------------------------------------------------------------------------------
    def _spline_second_derivatives(self) -> Array:
        """Second derivatives M_k (K x 3) of the cubic spline at the key times (clamped or natural)."""
        y, h = self.positions, self._h
        K = y.shape[0]
        slope = np.diff(y, axis=0) / h[:, None]
        A = np.zeros((K, K))
        b = np.zeros((K, 3))
        for i in range(1, K - 1):
            A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
            b[i] = 6.0 * (slope[i] - slope[i - 1])
        if self.rest_at_ends:  # S'(t_0) = S'(t_K-1) = 0
            A[0, 0], A[0, 1], b[0] = 2.0 * h[0], h[0], 6.0 * slope[0]
            A[-1, -2], A[-1, -1], b[-1] = h[-1], 2.0 * h[-1], -6.0 * slope[-1]
        else:  # natural: S''(t_0) = S''(t_K-1) = 0
            A[0, 0] = A[-1, -1] = 1.0
        return np.asarray(np.linalg.solve(A, b), dtype=np.float64)

    def _setup_rotations(self) -> None:
        R, h = self.rotations, self._h
        K = R.shape[0]
        self._w = np.array([pin.log3(R[k].T @ R[k + 1]) for k in range(K - 1)])  # segment rotation vectors
        seg = np.einsum("kij,kj->ki", R[:-1], self._w) / h[:, None]               # world angular velocities
        omega = np.zeros((K, 3))  # world angular velocity at the key times
        for k in range(1, K - 1):
            omega[k] = (h[k] * seg[k - 1] + h[k - 1] * seg[k]) / (h[k - 1] + h[k])
        if not self.rest_at_ends:
            omega[0], omega[-1] = seg[0], seg[-1]
        self.key_angular_velocities = omega
        # Hermite tangents of r(τ), τ in [0, 1]: r'(0) = h ω_body(t_k), r'(1) = h Jexp3(w)^-1 ω_body(t_k+1)
        self._m0 = np.array([h[k] * R[k].T @ omega[k] for k in range(K - 1)])
        self._m1 = np.array([h[k] * np.linalg.solve(pin.Jexp3(self._w[k]), R[k + 1].T @ omega[k + 1])
                             for k in range(K - 1)])

    # -- evaluation ---------------------------------------------------------------------------------------
    def _segment(self, t: float) -> tuple[int, float, bool]:
        """Segment index, local time from its start (s), and whether ``t`` lies outside the key times."""
        if t <= self.times[0]:
            return 0, 0.0, t < self.times[0]
        if t >= self.times[-1]:
            k = self.times.shape[0] - 2
            return k, float(self._h[k]), t > self.times[-1]
        k = int(np.searchsorted(self.times, t, side="right") - 1)
        return k, t - float(self.times[k]), False

    def _position(self, k: int, u: float) -> tuple[Array, Array]:
        h = float(self._h[k])
        a, b = h - u, u
        M0, M1, y0, y1 = self._M[k], self._M[k + 1], self.positions[k], self.positions[k + 1]
        c0, c1 = y0 / h - M0 * h / 6.0, y1 / h - M1 * h / 6.0
        p = M0 * a**3 / (6 * h) + M1 * b**3 / (6 * h) + c0 * a + c1 * b
        v = -M0 * a**2 / (2 * h) + M1 * b**2 / (2 * h) - c0 + c1
        return p, v

    def _orientation(self, k: int, u: float) -> tuple[Array, Array]:
        h = float(self._h[k])
        s = u / h
        h10, h01, h11 = s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d10, d01, d11 = 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        r = h10 * self._m0[k] + h01 * self._w[k] + h11 * self._m1[k]
        rdot = (d10 * self._m0[k] + d01 * self._w[k] + d11 * self._m1[k]) / h
        Rt = self.rotations[k] @ pin.exp3(r)
        omega = Rt @ (pin.Jexp3(r) @ rdot)
        return Rt, omega

    def sample(self, t: float) -> tuple[pin.SE3, Array]:
        """Pose (pinocchio SE3, m) and velocity [v (m/s); ω (rad/s, world frame)] at time ``t`` (s)."""
        arr, scalar = _times(t)
        if not scalar:
            raise ShapeError("CartesianPath.sample t", "()", arr.shape)
        k, u, outside = self._segment(float(arr))
        p, v = self._position(k, u)
        R, omega = self._orientation(k, u)
        if outside:
            v, omega = np.zeros(3), np.zeros(3)
        if u == float(self._h[k]) and k == self.times.shape[0] - 2:  # exact key pose at the end
            R, p = self.rotations[-1].copy(), self.positions[-1].copy()
        return pin.SE3(R, p), np.concatenate([v, omega])

    def sample_position(self, t: ArrayLike) -> tuple[Array, Array]:
        """Position (m) and linear velocity (m/s) only: (3,) each, or (n, 3) for an array of n times (s)."""
        arr, scalar = _times(t)
        flat = np.atleast_1d(arr)
        pos = np.empty((flat.shape[0], 3))
        vel = np.empty((flat.shape[0], 3))
        for i, ti in enumerate(flat):
            k, u, outside = self._segment(float(ti))
            pos[i], vel[i] = self._position(k, u)
            if outside:
                vel[i] = 0.0
        return (pos[0], vel[0]) if scalar else (pos, vel)

    def __repr__(self) -> str:
        return f"CartesianPath({self.times.shape[0]} key poses, {self.t0:g} s to {self.t_end:g} s)"
