"""Discrete dynamic movement primitives with an obstacle-avoidance coupling term (paper section 6).

Equations (numbers of ``reference/000_e61d96bb8680190d.txt``, errata in ``reference/EQUATIONS.md``):

- (44) ``tau zdot = alpha_z (beta_z (g - y) - z) + f(x) + C_t``   (``+ C_t``: (54), corrected)
- (45) ``tau ydot = z``
- (46) ``f(x) = sum_i w_i Psi_i(x) x / sum_i Psi_i(x)``  (optionally times a goal scaling, see ``DMP``)
- (47) ``Psi_i(x) = exp(-h_i (x - c_i)^2)``
- (48) ``tau xdot = -alpha_x x``, ``x(0) = 1``; one canonical system drives every degree of freedom.
- (49)-(53) ``C_t = gamma sig(||o - y||) R ydot (pi - phi) exp(-beta phi)``, see ``ObstacleCoupling``.

Units: time in s, positions in m (or rad for joint-space DMPs), velocities in m/s. ``z = tau ydot`` is the
"phase velocity" (m): it does not change when the same motion is played at another ``tau``.

Typical use::

    dmp = DMP(n_basis=30).fit(t, y)                       # t (T,), y (T, 3): a demonstration
    roll = dmp.rollout(dt=0.002, goal=g, obstacles=[Sphere(0.08, position=o)])
    dmp.reset(); y, yd, ydd = dmp.step(0.002, obstacles=scene)   # every control step
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError, ShapeError, TaskqpError

__all__ = ["DMP", "DMPRollout", "DMPState", "NotFittedError", "ObstacleCoupling"]

_PI = math.pi
_EPS_AXIS = 1e-9      # ||u x v|| below this: o - y is treated as parallel to ydot (degenerate axis)
_EPS_SPEED = 1e-12    # |v| below this (m, phase velocity): ydot = 0, C_t = 0
ROLLOUT_MARGIN = 1.2  # rollout() runs until ROLLOUT_MARGIN * tau unless a duration is given


class NotFittedError(TaskqpError):
    """The DMP was used (rollout, reset, step) before ``fit`` gave it a demonstration."""


# ------------------------------------------------------------------------------------------------------------
# obstacle coupling (49)-(53)
# ------------------------------------------------------------------------------------------------------------
class ObstacleCoupling:
    """Obstacle-avoidance coupling term ``C_t`` of (49)-(53), corrected as in EQUATIONS.md, added to (44) by (54).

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
        self.gamma = positive(gamma, "ObstacleCoupling.gamma", allow_zero=True)
        self.beta = positive(beta, "ObstacleCoupling.beta", allow_zero=True)
        self.eta = positive(eta, "ObstacleCoupling.eta")
        self.d = positive(d, "ObstacleCoupling.d", allow_zero=True)
        self.only_approaching = bool(only_approaching)
        self.fade = positive(fade, "ObstacleCoupling.fade", allow_zero=True)
        self._fade_cos = math.sin(min(self.fade, 0.5 * _PI))  # cos(phi) where the fade starts
        self.relative_velocity = bool(relative_velocity)
        self.printed_axis = bool(printed_axis)
        if add_to not in ("z", "y"):
            raise InvalidInputError(f"ObstacleCoupling.add_to: expected 'z' or 'y', received {add_to!r}")
        self.add_to = add_to

    def __repr__(self) -> str:
        return (f"ObstacleCoupling(gamma={self.gamma}, beta={self.beta:.4g}, eta={self.eta}, d={self.d}, "
                f"only_approaching={self.only_approaching}, relative_velocity={self.relative_velocity}, "
                f"printed_axis={self.printed_axis}, add_to={self.add_to!r})")

    # -- public evaluation -----------------------------------------------------------------------------
    def sig(self, x: float) -> float:
        """The sigmoid (51), ``1 / (1 + exp(eta (x - d)))``, of a distance ``x`` (m); overflow-safe."""
        a = self.eta * (x - self.d)
        if a > 700.0:
            return 0.0
        return 1.0 / (1.0 + math.exp(a))

    def term(self, y: Sequence[float], v: Sequence[float], o: Sequence[float],
             radius: float = 0.0) -> np.ndarray:
        """``C_t`` of (49)-(53) for one obstacle at ``o`` (m, a sphere of ``radius`` m), DMP at ``y`` (m).

        ``v`` is the velocity entering (49)/(50) as it is (the DMP passes ``z = tau ydot``, m). Returns a
        3-vector (m).
        """
        y = as_vector(y, 3, "coupling y")
        v = as_vector(v, 3, "coupling velocity")
        o = as_vector(o, 3, "obstacle position")
        r = positive(radius, "obstacle radius", allow_zero=True)
        return np.array(self._term(y[0], y[1], y[2], v[0], v[1], v[2], o[0], o[1], o[2], r))

    def __call__(self, y: Sequence[float], yd: Sequence[float], obstacles: Iterable[Any],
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
        self._accumulate(out, y, tau * yd, tau, _parse_obstacles(obstacles))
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
        mag = self.gamma * s * (_PI - phi) * math.exp(-self.beta * phi) * fade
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

    def _accumulate(self, out: np.ndarray, y: np.ndarray, v: np.ndarray, tau: float,
                    parsed: list[tuple[Any, ...]]) -> None:
        """Add the terms of parsed obstacles to ``out`` (y in m, v = tau ydot in m)."""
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
        a = self.eta * (dist - radius - self.d)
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
        mag = self.gamma * s * (_PI - phi) * np.exp(-self.beta * phi)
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


def _parse_obstacles(obstacles: Iterable[Any] | None, velocities: bool = True) -> list[tuple[Any, ...]]:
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


def _shift(parsed: list[tuple[Any, ...]], dt: float) -> list[tuple[Any, ...]]:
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
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise InvalidInputError(f"DMP.n_basis: expected an integer >= 2, received {n_basis!r}")
        self.n_basis = int(n_basis)
        self.alpha_z = positive(alpha_z, "DMP.alpha_z")
        self.beta_z = self.alpha_z / 4.0 if beta_z is None else positive(beta_z, "DMP.beta_z")
        self.alpha_x = 4.6 if alpha_x is None else positive(alpha_x, "DMP.alpha_x")
        if coupling is not None and not callable(coupling):
            raise InvalidInputError(f"DMP.coupling: expected an ObstacleCoupling or a callable, "
                                    f"received {coupling!r}")
        self.coupling: ObstacleCoupling | Callable[..., Any] = (
            ObstacleCoupling() if coupling is None else coupling)
        self.goal_scaling = bool(goal_scaling)
        self.phase_stop = positive(phase_stop, "DMP.phase_stop", allow_zero=True)
        i = np.arange(self.n_basis)
        self.centers = np.exp(-self.alpha_x * i / (self.n_basis - 1))                  # c_i of (47)
        spacing = np.abs(np.diff(self.centers))
        self.widths = 1.0 / np.append(spacing, spacing[-1]) ** 2                       # h_i of (47)
        self.weights: np.ndarray | None = None     # (dofs, N), w_i of (46)
        self.tau: float | None = None              # demonstrated duration, s
        self.start: np.ndarray | None = None       # y0 of the demonstration
        self.goal: np.ndarray | None = None        # g of the demonstration (its last sample)
        self.dofs: int | None = None
        self._z0: np.ndarray | None = None
        self._demo_disp: np.ndarray | None = None
        self._flat: np.ndarray | None = None
        self._psi = np.empty(self.n_basis)
        self._state: DMPState | None = None

    def __repr__(self) -> str:
        fitted = f"dofs={self.dofs}, tau={self.tau:.3g} s" if self.is_fitted else "not fitted"
        return f"DMP(n_basis={self.n_basis}, alpha_z={self.alpha_z}, alpha_x={self.alpha_x}, {fitted})"

    @property
    def is_fitted(self) -> bool:
        """True once ``fit`` has learned weights."""
        return self.weights is not None

    # -- learning ------------------------------------------------------------------------------------
    def basis(self, x: float | np.ndarray) -> np.ndarray:
        """The basis functions (47) ``Psi_i(x)`` at phase(s) ``x``: (N,) for a scalar, (T, N) for (T,)."""
        xa = np.asarray(x, dtype=float)
        return np.exp(-self.widths * (xa[..., None] - self.centers) ** 2)

    def fit(self, t: Sequence[float], y: Sequence[float] | np.ndarray,
            method: Literal["lstsq", "lwr"] = "lstsq") -> DMP:
        """Learn the weights (46) from a demonstration; returns ``self``.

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
        edge = 2 if ts.shape[0] >= 3 else 1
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
        """The forcing term (46) ``f(x)`` (dofs,) at phase ``x`` (without goal scaling)."""
        self._require_fit()
        psi = self.basis(float(x))
        return self.weights @ psi * (float(x) / psi.sum())  # type: ignore[operator]

    # -- online stepping -------------------------------------------------------------------------------
    def reset(self, start: Sequence[float] | float | None = None, goal: Sequence[float] | float | None = None,
              tau: float | None = None) -> DMPState:
        """Start a new motion for ``step``: phase ``x = 1`` (48), ``y = start``, ``z`` = demonstrated start.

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
    def y(self, value: Sequence[float] | float) -> None:
        st = self.state
        st.y[:] = as_vector(value, self.dofs, "DMP.y")

    def push(self, dy: Sequence[float] | float, dyd: Sequence[float] | float | None = None) -> None:
        """Perturb the online DMP: ``y += dy`` (m) and optionally ``ydot += dyd`` (m/s).

        The attractor (44)-(45) is critically damped and ``f`` depends on the phase only, so the state returns
        to the learned motion with the time constant ``2 tau / alpha_z`` (perturbation rejection).
        """
        st = self.state
        st.y += as_vector(dy, self.dofs, "DMP.push dy")
        if dyd is not None:
            st.z += st.tau * as_vector(dyd, self.dofs, "DMP.push dyd")

    def step(self, dt: float, obstacles: Iterable[Any] | None = None,
             external: Sequence[float] | None = None,
             actual: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the online DMP by ``dt`` (s) and return ``(y, yd, ydd)``, each (dofs,) (copies).

        ``y`` (m) and ``yd`` (m/s) are the new state; ``ydd`` (m/s^2) the acceleration applied over the step,
        ``(yd_new - yd_old) / dt``. Integration: semi-implicit Euler for (44)-(45) (``z`` first, then ``y``
        with the new ``z``), exact exponential for (48). ``obstacles`` (3-D DMP only) as in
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
    def rollout(self, dt: float = 0.002, goal: Sequence[float] | float | None = None,
                tau: float | None = None, start: Sequence[float] | float | None = None,
                obstacles: Iterable[Any] | None = None, duration: float | None = None) -> DMPRollout:
        """Integrate the DMP (44)-(48), with the coupling term (49)-(54) when ``obstacles`` are given.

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
        dofs = self.dofs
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
            now = _shift(parsed, st.t) if moving else parsed   # type: ignore[arg-type]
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
        return _parse_obstacles(obstacles, velocities) or None

    def _check_coupling_dofs(self) -> None:
        if self.dofs != 3:
            raise InvalidInputError(f"DMP: the obstacle coupling term (49)-(54) needs a 3-D (Cartesian "
                                    f"position) DMP, this one has {self.dofs} DOFs")

    def _new_state(self, start: Any, goal: Any, tau: Any) -> DMPState:
        self._require_fit()
        y0 = self.start.copy() if start is None else as_vector(start, self.dofs, "DMP start")  # type: ignore[union-attr]
        g = self.goal.copy() if goal is None else as_vector(goal, self.dofs, "DMP goal")  # type: ignore[union-attr]
        tau_v = self.tau if tau is None else positive(tau, "DMP tau")
        scale = np.ones(self.dofs)  # type: ignore[arg-type]
        if self.goal_scaling:
            disp = self._demo_disp
            scale = np.where(self._flat, 1.0, (g - y0) / np.where(self._flat, 1.0, disp))
        return DMPState(t=0.0, x=1.0, y=y0.copy(), z=self._z0.copy(), start=y0, goal=g,  # type: ignore[union-attr]
                        tau=float(tau_v), scale=scale)  # type: ignore[arg-type]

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
        acc = self.alpha_z * (self.beta_z * (st.goal - st.y) - st.z)              # (44)
        acc += f
        ct = None
        if parsed:
            ct = np.zeros(3)
            coupling = self.coupling
            if isinstance(coupling, ObstacleCoupling):
                coupling._accumulate(ct, st.y, st.z, st.tau, parsed)
            else:
                ct = as_vector(coupling(st.y, st.z / st.tau, _unparse(parsed), st.tau), 3, "coupling term")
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
        rate = self.alpha_x / tau
        if err2 > 0.0:
            rate /= 1.0 + self.phase_stop * err2                                  # phase stopping
        st.x *= math.exp(-rate * dt)                                              # (48), exact
        st.t += dt
        return zdot / tau, ct


class _Point:
    """A parsed obstacle handed back to a user-defined coupling callable."""

    __slots__ = ("position", "radius", "velocity")

    def __init__(self, position: np.ndarray, radius: float, velocity: np.ndarray | None) -> None:
        self.position, self.radius, self.velocity = position, radius, velocity


def _unparse(parsed: list[tuple[Any, ...]]) -> list[_Point]:
    out: list[_Point] = []
    for item in parsed:
        if item[0] == "cloud":
            vel = item[3]
            out.extend(_Point(p, item[2], None if vel is None else vel[i]) for i, p in enumerate(item[1]))
        else:
            out.append(_Point(np.array(item[1]), item[2], None if item[3] is None else np.array(item[3])))
    return out
