"""The obstacle-avoidance coupling term of a DMP (paper section 6, eq. 49-53; added to eq. 44 by eq. 54), and
the reading of obstacles (objects with ``.position``/``.points``, or plain 3-vectors) it is evaluated on.

Units: positions in m, velocities in m/s; ``v = tau ydot`` is the DMP's phase velocity (m).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError, ShapeError

__all__ = ["ObstacleCoupling", "ParsedPoint", "obstacle_points", "parse_obstacles", "shift_obstacles"]

_PI = math.pi
_EPS_AXIS = 1e-9      # ||u x v|| below this: o - y is treated as parallel to ydot (degenerate axis)
_EPS_SPEED = 1e-12    # |v| below this (m, phase velocity): ydot = 0, C_t = 0


class ObstacleCoupling:
    """Obstacle-avoidance coupling term ``C_t`` of eq. (49)-(53), corrected as in docs/equations.md, added to
    (44) by (54).

    For one obstacle at ``o`` (m) and the DMP at ``y`` (m) moving with ``v``::

        C_t = gamma * sig(dist) * R v * (pi - phi) * exp(-beta * phi)                         (49)
        phi = angle between o - y and v, in [0, pi]                                            (50)
        sig(x) = 1 / (1 + exp(eta (x - d)))                                                    (51)
        R = rotation about the unit axis a = (o - y) x v / ||(o - y) x v|| by pi/2 - phi        (52), (53)

    With that sign (a right-handed rotation about ``(o - y) x v``, which turns ``o - y`` towards ``v``), ``R v``
    is ``|v|`` times the unit vector of ``v``'s component orthogonal to ``o - y``: it is orthogonal to
    ``o - y``, lies in the plane of ``o - y`` and ``v``, and points to the side of the obstacle the motion
    already leans to, so the term bends the path around the obstacle (checked in the tests). The printed (53)
    ``n = (o - y) x y / (||o - y|| ||ydot||)`` (position ``y`` instead of ``ydot``, not unit) is reachable with
    ``printed_axis=True``; it does not give an ``R v`` orthogonal to ``o - y``.

    Choices of taskqp (the paper leaves them open):

    - ``v`` is the phase velocity ``z = tau ydot`` (m), as in the DMP formulation the paper builds on (its
      ref. [57]); with it ``gamma`` is dimensionless and the avoiding *path* is the same at any ``tau``. For
      the paper's ``tau = 1 s`` this is ``ydot`` in m/s. With ``relative_velocity=True`` a moving obstacle
      uses ``tau (ydot - v_o)`` instead (its ``.velocity``, m/s); default False (the paper's ``ydot``).
    - ``dist`` is the distance to the obstacle's *surface*, ``||o - y|| - radius`` (m); for a point obstacle
      (radius 0) this is the paper's ``||o - y||``. Every obstacle is treated as a sphere of ``.radius``
      centred at ``.position``; a point cloud (anything with ``.points``) as one such sphere per point.
    - ``only_approaching=True`` (default, Fig. 19's caption): the term acts only while ``v`` points towards
      the obstacle, ``phi < pi/2``, faded out by a smoothstep over the last ``fade`` rad before pi/2 (so C_t
      stays continuous where (49) is still ~3 % of its peak); False keeps the printed (49) for every angle.
    - degenerate cases give no NaN: ``v = 0`` gives ``C_t = 0``; ``o - y`` parallel to ``v`` (obstacle exactly
      on the line of motion) uses the deterministic axis ``unit((o - y) x e_z)``, or ``unit((o - y) x e_x)``
      when ``o - y`` is parallel to ``e_z``; ``y = o`` gives ``C_t = 0``.
    - several obstacles: the terms are summed.

    Parameters
    ----------
    gamma:
        Gain ``gamma`` of (49), dimensionless (``C_t`` has the unit of ``tau zdot``, m). Default 1000.
    beta:
        Angular decay ``beta`` of (49), 1/rad: the term fades as the velocity turns away from the obstacle.
        Default 2.5/rad (the term at 30 deg is 23 % of its value at 0 deg, at 90 deg 1 %).
    eta:
        Steepness ``eta`` of the sigmoid (51), 1/m. Default 100/m: ``sig`` goes from 0.88 to 0.12 within
        +-2 cm of ``d``.
    d:
        Distance ``d`` of (51), m from the obstacle's surface, at which the obstacle starts to affect the
        motion (``sig(d) = 0.5``). Default 0.05 m (``sig`` = 0.99 at the surface, 0.007 at 0.1 m).
    only_approaching:
        Active only while moving towards the obstacle (``phi < pi/2``), default True.
    fade:
        Width (rad) of the smooth fade-out before ``phi = pi/2`` with ``only_approaching``; default 0.1 rad,
        0 gives the hard cut.
    relative_velocity:
        Use the velocity relative to a moving obstacle, ``ydot - v_o``, default False.
    printed_axis:
        Use the printed (53) (axis from ``y``, not unit) instead of the corrected unit axis. Default False.
    add_to:
        ``"z"`` (default): add ``C_t`` to the ``zdot`` equation (44) as (54) prints it; ``"y"``: add it to
        (45), as the sentence before (54) says (``tau ydot = z + C_t``), kept for comparison only (the
        ``yd`` a DMP reports is then still ``z / tau``).

    The defaults suit a reach of about 0.3-0.7 m in 0.6-1.5 s past a sphere of radius 0.03-0.1 m placed on
    (or up to 2/3 of its radius off) the path, as in the paper's Fig. 17: in a randomised sweep of such
    cases the path kept 9 mm or more from the surface and, unless the goal itself lay within a few cm of
    the sphere, ended within 1 mm of the goal at ``1.2 tau``; the tests check clearance, goal and return.
    ``beta = 20/pi`` (the value of the paper's ref. [57], whose term has ``phi`` where (49) has
    ``pi - phi``) lets the velocity turn only about 20 deg before the term fades: with (49) the path then
    grazes a 0.05-0.1 m sphere on the line of motion. The term is strong: it turns *and* speeds up the
    motion (``R v`` has the length of ``v``), so while avoiding, speeds of 2-3 times the demonstrated peak
    and accelerations of tens of m/s^2 are normal; lower ``gamma``/``eta`` and a larger ``d`` give gentler
    but wider detours.
    """

    def __init__(self, gamma: float = 1000.0, beta: float = 2.5, eta: float = 100.0,
                 d: float = 0.05, only_approaching: bool = True, relative_velocity: bool = False,
                 printed_axis: bool = False, add_to: Literal["z", "y"] = "z", fade: float = 0.1) -> None:
        self.gamma = gamma
        self.beta = beta
        self.eta = eta
        self.d = d
        self.only_approaching = bool(only_approaching)
        self.fade = fade
        self.relative_velocity = bool(relative_velocity)
        self.printed_axis = bool(printed_axis)
        self.add_to = add_to

    # -- parameters (validated on every write) -----------------------------------------------------------
    @property
    def gamma(self) -> float:
        """Gain of (49), dimensionless, >= 0."""
        return self._gamma

    @gamma.setter
    def gamma(self, value: float) -> None:
        self._gamma = positive(value, "ObstacleCoupling.gamma", allow_zero=True)

    @property
    def beta(self) -> float:
        """Angular decay of (49), 1/rad, >= 0."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = positive(value, "ObstacleCoupling.beta", allow_zero=True)

    @property
    def eta(self) -> float:
        """Steepness of the sigmoid (51), 1/m, > 0."""
        return self._eta

    @eta.setter
    def eta(self, value: float) -> None:
        self._eta = positive(value, "ObstacleCoupling.eta")

    @property
    def d(self) -> float:
        """Distance of (51) from the obstacle's surface where ``sig = 0.5``, m, >= 0."""
        return self._d

    @d.setter
    def d(self, value: float) -> None:
        self._d = positive(value, "ObstacleCoupling.d", allow_zero=True)

    @property
    def fade(self) -> float:
        """Width of the fade-out before phi = pi/2 with ``only_approaching``, rad, >= 0."""
        return self._fade

    @fade.setter
    def fade(self, value: float) -> None:
        self._fade = positive(value, "ObstacleCoupling.fade", allow_zero=True)
        self._fade_cos = math.sin(min(self._fade, 0.5 * _PI))  # cos(phi) where the fade starts

    @property
    def add_to(self) -> Literal["z", "y"]:
        """``"z"``: C_t is added to (44) as (54) prints it; ``"y"``: to (45)."""
        return self._add_to

    @add_to.setter
    def add_to(self, value: Literal["z", "y"]) -> None:
        if value not in ("z", "y"):
            raise InvalidInputError(f"ObstacleCoupling.add_to: expected 'z' or 'y', received {value!r}")
        self._add_to = value

    def __repr__(self) -> str:
        return (f"ObstacleCoupling(gamma={self.gamma}, beta={self.beta:.4g}, eta={self.eta}, d={self.d}, "
                f"only_approaching={self.only_approaching}, relative_velocity={self.relative_velocity}, "
                f"printed_axis={self.printed_axis}, add_to={self.add_to!r})")

    # -- public evaluation -----------------------------------------------------------------------------
    def sig(self, x: float) -> float:
        """The sigmoid eq. (51), ``1 / (1 + exp(eta (x - d)))``, of a distance ``x`` (m); overflow-safe."""
        a = self._eta * (x - self._d)
        if a > 700.0:
            return 0.0
        return 1.0 / (1.0 + math.exp(a))

    def term(self, y: ArrayLike, v: ArrayLike, o: ArrayLike,
             radius: float = 0.0) -> np.ndarray:
        """``C_t`` of eq. (49)-(53) for one obstacle at ``o`` (m, a sphere of ``radius`` m), DMP at ``y`` (m).

        ``v`` is the velocity entering (49)/(50) as it is (the DMP passes ``z = tau ydot``, m). Returns a
        3-vector (m).
        """
        y = as_vector(y, 3, "coupling y")
        v = as_vector(v, 3, "coupling velocity")
        o = as_vector(o, 3, "obstacle position")
        r = positive(radius, "obstacle radius", allow_zero=True)
        return np.array(self._term(y[0], y[1], y[2], v[0], v[1], v[2], o[0], o[1], o[2], r))

    def __call__(self, y: ArrayLike, yd: ArrayLike, obstacles: Iterable[Any],
                 tau: float = 1.0) -> np.ndarray:
        """Sum of ``C_t`` (49) over ``obstacles`` for the DMP at ``y`` (m) moving with ``yd`` (m/s).

        ``obstacles``: objects with ``.position`` (3, m) and optionally ``.radius`` (m) and ``.velocity``
        (m/s), objects with ``.points`` (P x 3, a point cloud), or plain 3-vectors. ``tau`` (s) scales the
        velocity to the phase velocity ``z = tau yd`` used in (49). Returns a 3-vector (m).
        """
        y = as_vector(y, 3, "coupling y")
        yd = as_vector(yd, 3, "coupling velocity")
        tau = positive(tau, "tau")
        out = np.zeros(3)
        self.accumulate(out, y, tau * yd, tau, parse_obstacles(obstacles))
        return out

    # -- fast internals (plain floats: a few hundred ns per obstacle) -----------------------------------
    def _term(self, yx: float, yy: float, yz: float, vx: float, vy: float, vz: float,
              ox: float, oy: float, oz: float, radius: float) -> tuple[float, float, float]:
        ux, uy, uz = ox - yx, oy - yy, oz - yz                    # o - y
        dist = math.sqrt(ux * ux + uy * uy + uz * uz)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if dist == 0.0 or speed < _EPS_SPEED:
            return 0.0, 0.0, 0.0
        s = self.sig(dist - radius)
        if s == 0.0:
            return 0.0, 0.0, 0.0
        ux, uy, uz = ux / dist, uy / dist, uz / dist
        wx, wy, wz = vx / speed, vy / speed, vz / speed
        cos_phi = ux * wx + uy * wy + uz * wz
        if self.only_approaching and cos_phi <= 0.0:
            return 0.0, 0.0, 0.0
        fade = 1.0
        if self.only_approaching and cos_phi < self._fade_cos:  # smoothstep from 0 at pi/2 to 1
            x = cos_phi / self._fade_cos
            fade = x * x * (3.0 - 2.0 * x)
        # u x w: |u x w| = sin(phi)
        nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        sin_phi = math.sqrt(nx * nx + ny * ny + nz * nz)
        phi = math.atan2(sin_phi, cos_phi)                        # (50), accurate near 0 and pi
        mag = self._gamma * s * (_PI - phi) * math.exp(-self._beta * phi) * fade
        if mag == 0.0:
            return 0.0, 0.0, 0.0
        theta = 0.5 * _PI - phi
        if self.printed_axis:
            # printed (53): n = (o - y) x y / (||o - y|| ||ydot||), R = exp(theta [n]x)
            px, py, pz = uy * yz - uz * yy, uz * yx - ux * yz, ux * yy - uy * yx
            norm_n = math.sqrt(px * px + py * py + pz * pz) / speed
            if norm_n == 0.0:
                return mag * vx, mag * vy, mag * vz
            scale = 1.0 / (norm_n * speed)
            ax, ay, az = px * scale, py * scale, pz * scale
            theta *= norm_n
        elif sin_phi > _EPS_AXIS:
            ax, ay, az = nx / sin_phi, ny / sin_phi, nz / sin_phi   # corrected (53): unit axis
        else:
            # o - y parallel to ydot: deterministic perpendicular axis, u x e_z, or u x e_x if u || e_z
            ax, ay, az = uy, -ux, 0.0
            na = math.sqrt(ax * ax + ay * ay)
            if na < 1e-6:
                ax, ay, az = 0.0, uz, -uy
                na = math.sqrt(ay * ay + az * az)
            ax, ay, az = ax / na, ay / na, az / na
        # Rodrigues: R v = v cos(t) + (a x v) sin(t) + a (a . v)(1 - cos(t))                       (52)
        ct, st = math.cos(theta), math.sin(theta)
        cx, cy, cz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
        k = (ax * vx + ay * vy + az * vz) * (1.0 - ct)
        return (mag * (vx * ct + cx * st + ax * k),
                mag * (vy * ct + cy * st + ay * k),
                mag * (vz * ct + cz * st + az * k))

    def accumulate(self, out: np.ndarray, y: np.ndarray, v: np.ndarray, tau: float,
                   parsed: list[tuple[Any, ...]]) -> None:
        """Add the terms of obstacles read by ``parse_obstacles`` to ``out`` (y in m, v = tau ydot in m): the
        DMP's per-step call, without the checks of ``__call__``."""
        yx, yy, yz = float(y[0]), float(y[1]), float(y[2])
        vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
        cx = cy = cz = 0.0
        for item in parsed:
            if item[0] == "cloud":
                out += self._cloud(y, v, tau, item[1], item[2], item[3])
                continue
            _, o, r, vo = item
            wx, wy, wz = vx, vy, vz
            if self.relative_velocity and vo is not None:
                wx, wy, wz = vx - tau * vo[0], vy - tau * vo[1], vz - tau * vo[2]
            tx, ty, tz = self._term(yx, yy, yz, wx, wy, wz, o[0], o[1], o[2], r)
            cx += tx
            cy += ty
            cz += tz
        out[0] += cx
        out[1] += cy
        out[2] += cz

    def _cloud(self, y: np.ndarray, v: np.ndarray, tau: float, points: np.ndarray, radius: float,
               velocities: np.ndarray | None) -> np.ndarray:
        """Vectorised sum of (49) over a point cloud (P x 3, m), each point a sphere of ``radius`` (m)."""
        U = points - y                                            # P x 3, o - y
        dist = np.sqrt(np.einsum("ij,ij->i", U, U))
        a = self._eta * (dist - radius - self._d)
        # points whose sigmoid (51) is below exp(-40) ~ 4e-18 contribute nothing: drop them first
        ok = (dist > 0.0) & (a < 40.0)
        if not np.any(ok):
            return np.zeros(3)
        U, dist, a = U[ok], dist[ok], a[ok]
        if self.relative_velocity and velocities is not None:
            V = v - tau * velocities[ok]
        else:
            V = np.broadcast_to(v, U.shape)
        speed = np.sqrt(np.einsum("ij,ij->i", V, V))
        ok = speed >= _EPS_SPEED
        if not np.any(ok):
            return np.zeros(3)
        if not np.all(ok):
            U, V, dist, speed, a = U[ok], V[ok], dist[ok], speed[ok], a[ok]
        s = 1.0 / (1.0 + np.exp(a))
        u = U / dist[:, None]
        w = V / speed[:, None]
        cos_phi = np.einsum("ij,ij->i", u, w)
        n = np.cross(u, w)
        sin_phi = np.linalg.norm(n, axis=1)
        phi = np.arctan2(sin_phi, cos_phi)
        mag = self._gamma * s * (_PI - phi) * np.exp(-self._beta * phi)
        if self.only_approaching:
            x = np.clip(cos_phi / self._fade_cos, 0.0, 1.0) if self._fade_cos > 0 else (cos_phi > 0.0) * 1.0
            mag = np.where(cos_phi > 0.0, mag * x * x * (3.0 - 2.0 * x), 0.0)
        theta = 0.5 * _PI - phi
        if self.printed_axis:
            n = np.cross(u, y)
            norm_n = np.linalg.norm(n, axis=1) / speed
            axis = np.divide(n, (norm_n * speed)[:, None], out=np.zeros_like(n), where=norm_n[:, None] > 0)
            theta = theta * norm_n
        else:
            fallback = np.cross(u, np.array([0.0, 0.0, 1.0]))
            small = np.linalg.norm(fallback, axis=1) < 1e-6
            fallback[small] = np.cross(u[small], np.array([1.0, 0.0, 0.0]))
            fallback /= np.linalg.norm(fallback, axis=1)[:, None]
            degenerate = sin_phi <= _EPS_AXIS
            axis = np.where(degenerate[:, None], fallback, n / np.maximum(sin_phi, _EPS_AXIS)[:, None])
        ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
        Rv = V * ct + np.cross(axis, V) * st + axis * (np.einsum("ij,ij->i", axis, V)[:, None] * (1.0 - ct))
        return (mag[:, None] * Rv).sum(axis=0)


def _vec3(value: Any, what: str) -> tuple[float, float, float]:
    """A finite 3-vector as three floats (fast path for the control loop; TaskqpError otherwise)."""
    try:
        a, b, c = value
        out = (float(a), float(b), float(c))
    except (TypeError, ValueError):
        v = as_vector(value, 3, what)          # raises the informative ShapeError / InvalidInputError
        out = (float(v[0]), float(v[1]), float(v[2]))
    if not (math.isfinite(out[0]) and math.isfinite(out[1]) and math.isfinite(out[2])):
        raise InvalidInputError(f"{what}: contains NaN or inf: {out}")
    return out


def _radius(ob: Any) -> float:
    r = getattr(ob, "radius", None)
    if r is None:
        return 0.0
    if type(r) is float and r >= 0.0 and r != math.inf:
        return r
    return positive(r, "obstacle radius", allow_zero=True)


def parse_obstacles(obstacles: Iterable[Any] | None, velocities: bool = True) -> list[tuple[Any, ...]]:
    """Read obstacles once: ("point", (ox, oy, oz), radius, velocity-or-None) or ("cloud", P, r, V).

    ``velocities=False`` skips reading ``.velocity`` (the step of a coupling that does not use it).
    """
    parsed: list[tuple[Any, ...]] = []
    if obstacles is None:
        return parsed
    if hasattr(obstacles, "position") or hasattr(obstacles, "points"):
        obstacles = [obstacles]                                   # one obstacle object
    elif isinstance(obstacles, np.ndarray):
        obstacles = [obstacles] if obstacles.ndim == 1 else list(obstacles)   # one 3-vector or P x 3
    elif isinstance(obstacles, (list, tuple)) and len(obstacles) == 3 and all(
            isinstance(e, (int, float, np.number)) and not isinstance(e, bool) for e in obstacles):
        obstacles = [obstacles]                                   # one plain 3-vector
    for ob in obstacles:
        if hasattr(ob, "points"):
            pts = np.asarray(ob.points, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise ShapeError("obstacle points", "(P, 3)", pts.shape)
            if not np.all(np.isfinite(pts)):
                raise InvalidInputError("obstacle points: contain NaN or inf")
            vel = None
            if velocities:
                vel = getattr(ob, "point_velocities", None)
                if vel is None:
                    vel = getattr(ob, "velocity", None)
                if vel is not None:
                    vel = np.broadcast_to(np.asarray(vel, dtype=float), pts.shape)
                    if not np.any(vel):
                        vel = None
            parsed.append(("cloud", pts, _radius(ob), vel))
            continue
        if hasattr(ob, "position"):
            p = _vec3(ob.position, "obstacle position")
            vel = getattr(ob, "velocity", None) if velocities else None
            v = None if vel is None else _vec3(vel, "obstacle velocity")
            parsed.append(("point", p, _radius(ob), v))
        else:
            parsed.append(("point", _vec3(ob, "obstacle position"), 0.0, None))
    return parsed


def shift_obstacles(parsed: list[tuple[Any, ...]], dt: float) -> list[tuple[Any, ...]]:
    """Obstacles after ``dt`` s at constant velocity (used by ``rollout`` for moving obstacles)."""
    out: list[tuple[Any, ...]] = []
    for item in parsed:
        if item[0] == "point" and item[3] is not None:
            (ox, oy, oz), v = item[1], item[3]
            out.append(("point", (ox + v[0] * dt, oy + v[1] * dt, oz + v[2] * dt), item[2], v))
        elif item[0] == "cloud" and item[3] is not None:
            out.append(("cloud", item[1] + item[3] * dt, item[2], item[3]))
        else:
            out.append(item)
    return out


class ParsedPoint:
    """A parsed obstacle handed back to a user-defined coupling callable."""

    __slots__ = ("position", "radius", "velocity")

    def __init__(self, position: np.ndarray, radius: float, velocity: np.ndarray | None) -> None:
        self.position, self.radius, self.velocity = position, radius, velocity


def obstacle_points(parsed: list[tuple[Any, ...]]) -> list[ParsedPoint]:
    """Obstacles read by ``parse_obstacles`` as one sphere per point (a cloud gives one per point), as a
    user-defined coupling callable receives them."""
    out: list[ParsedPoint] = []
    for item in parsed:
        if item[0] == "cloud":
            vel = item[3]
            out.extend(ParsedPoint(p, item[2], None if vel is None else vel[i]) for i, p in enumerate(item[1]))
        else:
            out.append(ParsedPoint(np.array(item[1]), item[2], None if item[3] is None else np.array(item[3])))
    return out
