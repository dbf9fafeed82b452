"""The Task interface: at a State every task gives a Jacobian, a desired task velocity and an error.

A task asks for ``J q̇ = ẋ`` with ``ẋ = ẋ_d + K e`` (eq. 4, 12, 13): ``ẋ_d`` the feed-forward velocity of the
target, ``e`` the error and ``K`` a positive gain (1/s). ``weight`` ranks tasks inside one priority level
(larger = more important; the weighted QP and PWDLS use it, PWDLS as p = 1/weight, eq. (40) in docs/equations.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._checks import Checked, changed, frozen, gain_vector, positive
from ..exceptions import InvalidInputError
from ._row_kernels import velocity_rows

if TYPE_CHECKING:
    from ..state import State


@dataclass
class TaskTerms:
    """A task evaluated at one state: ``J q̇ = xdot`` wanted, with per-row ``weights``."""

    jacobian: np.ndarray   # (m, nv)
    velocity: np.ndarray   # (m,) desired task velocity ẋ
    error: np.ndarray      # (m,) task error e
    weights: np.ndarray    # (m,) row weights (the task weight repeated)
    names: Sequence[str]   # (m,) row labels for reports and infeasibility messages


class Task:
    """Base class of every task. Subclasses implement ``compute_jacobian`` and ``compute_error``; a subclass may
    also override ``row_count`` and ``write_rows`` (the built-in tasks do, with compiled kernels) so that the QP
    methods write its rows straight into their buffers."""

    unit = ""  # unit of the error, for status lines
    #: Parameter version: bumped by every accepted write of a parameter (``Checked`` attributes, ``gain``,
    #: ``set_target``); the fused step's packed copy of the parameters is current while its version equals it.
    _version = 0

    #: Rank inside one priority level (> 0, finite); checked on every write.
    weight = Checked(lambda task, value: positive(value, f"{task.name}.weight"))
    #: Cap on ‖K e‖ (task units/s): a far target does not command an absurd velocity. None: no cap.
    max_feedback = Checked(lambda task, value: None if value is None else positive(value, f"{task.name}.max_feedback"))

    def __init__(self, name: str, gain: float | np.ndarray = 1.0, weight: float = 1.0,
                 max_feedback: float | None = None) -> None:
        self.name = name
        self.max_feedback = max_feedback
        self.weight = weight
        self.gain = gain
        self._row_cache: tuple[int, float, np.ndarray, list[str]] | None = None
        self._gain_cache: tuple[float | None, np.ndarray] | None = None
        self.last_error: np.ndarray | None = None

    # -- to implement ---------------------------------------------------------------------------------------
    def compute_jacobian(self, state: State) -> np.ndarray:
        """Task Jacobian at ``state``, m x nv."""
        raise NotImplementedError

    def compute_error(self, state: State) -> np.ndarray:
        """Task error e = x_d − x at ``state`` (m,)."""
        raise NotImplementedError

    def feedforward(self, state: State) -> np.ndarray | float:
        """Feed-forward task velocity ẋ_d (zero unless the target moves)."""
        return 0.0

    def row_names(self, m: int) -> list[str]:
        return [f"{self.name}[{i}]" for i in range(m)]

    # -- rows: what the solvers read -------------------------------------------------------------------------
    def row_count(self, state: State) -> int | None:
        """Number of rows m at ``state`` when known without computing them (None: the solvers call
        :meth:`evaluate`). Override together with :meth:`write_rows` to give the solvers a fast path."""
        return None

    def write_rows(self, state: State, J_out: np.ndarray, v_out: np.ndarray, w_out: np.ndarray) -> None:
        """Write the task's rows at ``state`` into preallocated views: J (m x nv), ẋ = ẋ_d + K e (m,) and the row
        weights (m,), m = :meth:`row_count`. The default uses ``compute_jacobian``, ``compute_error`` and
        ``feedforward``; sets ``last_error``. Raises InvalidInputError when their shapes do not fit."""
        J = self.compute_jacobian(state)
        error = self.compute_error(state)
        m = J_out.shape[0]
        self._check_rows(J, error, m, J_out.shape[1])
        J_out[...] = J
        self._fill_velocity(state, error, v_out)
        w_out[...] = self.weight
        self.last_error = error

    # -- shared ---------------------------------------------------------------------------------------------
    def _check_rows(self, J: np.ndarray, error: np.ndarray, m: int | None, nv: int) -> None:
        if (np.ndim(J) != 2 or np.shape(J)[1] != nv or (m is not None and np.shape(J)[0] != m)
                or np.shape(error) != (np.shape(J)[0],)):
            raise InvalidInputError(f"task {self.name!r}: Jacobian {np.shape(J)} and error {np.shape(error)} do not "
                                    f"fit: expected an m x {nv} Jacobian and an error of m values"
                                    + ("" if m is None else f" with m = {m}"))

    def gain_for(self, m: int) -> np.ndarray | float:
        """The gain K as a scalar or a vector of the task's m rows."""
        gain = self._gain
        if type(gain) is float:
            return gain
        if np.ndim(gain) == 0:
            return float(gain)
        return gain_vector(gain, m, f"{self.name}.gain (one per task row)")

    def gain_rows(self, m: int) -> np.ndarray:
        """The gain K as one value per row (m,), read-only; recomputed when the gain or m changes."""
        gain = self._gain
        cache = self._gain_cache
        if type(gain) is float and cache is not None and cache[0] == gain and cache[1].shape[0] == m:
            return cache[1]
        value = self.gain_for(m)
        rows = np.full(m, value) if np.ndim(value) == 0 else np.array(value, dtype=float)
        rows.flags.writeable = False
        self._gain_cache = (gain if type(gain) is float else None, rows)
        return rows

    @property
    def gain(self) -> float | np.ndarray:
        return self._gain

    @gain.setter
    def gain(self, value: float | np.ndarray) -> None:
        """K (1/s): a finite scalar >= 0 or one finite value >= 0 per task row (stored read-only)."""
        checked: float | np.ndarray
        if np.ndim(value) == 0:
            checked = positive(value, f"{self.name}.gain", allow_zero=True)
        else:
            checked = frozen(gain_vector(value, np.size(value), f"{self.name}.gain"))
        self._gain = checked
        changed(self)

    def _feedforward_rows(self, state: State, m: int) -> np.ndarray:
        """ẋ_d as m float values (a scalar 0 gives shared read-only zeros)."""
        ff = self.feedforward(state)
        if type(ff) is np.ndarray and ff.shape == (m,) and ff.dtype == np.float64:
            return ff
        if type(ff) is float and ff == 0.0:
            return _zeros(m)
        return np.ascontiguousarray(np.broadcast_to(np.asarray(ff, dtype=float), (m,)))

    def _cap(self) -> float:
        return math.inf if self.max_feedback is None else float(self.max_feedback)

    def _fill_velocity(self, state: State, error: np.ndarray, v_out: np.ndarray) -> None:
        """v_out = ẋ_d + K e, ‖K e‖ capped at ``max_feedback`` (one compiled call)."""
        m = error.shape[0]
        if not (type(error) is np.ndarray and error.dtype == np.float64 and error.flags.c_contiguous):
            error = np.ascontiguousarray(error, dtype=float)
        velocity_rows(error, self._feedforward_rows(state, m), self.gain_rows(m), self._cap(), v_out)

    def compute_velocity(self, state: State) -> np.ndarray:
        """Desired task velocity ẋ = ẋ_d + K e (eq. (4), eq. (12), eq. (13)), K e capped at ``max_feedback``."""
        error = np.asarray(self.compute_error(state), dtype=float)
        out = np.empty(error.shape[0])
        self._fill_velocity(state, error, out)
        return out

    def evaluate(self, state: State) -> TaskTerms:
        """Jacobian, desired velocity, error and row weights at ``state`` (through :meth:`write_rows`)."""
        nv = state.robot.nv
        m = self.row_count(state)
        if m is None:
            J = self.compute_jacobian(state)
            error = self.compute_error(state)
            self._check_rows(J, error, None, nv)
            velocity = np.empty(np.shape(J)[0])
            self._fill_velocity(state, error, velocity)
            self.last_error = error
            weights, names = self._rows_meta(velocity.shape[0])
            return TaskTerms(J, velocity, error, weights, names)
        J = np.empty((m, nv))
        velocity = np.empty(m)
        w = np.empty(m)
        self.write_rows(state, J, velocity, w)
        weights, names = self._rows_meta(m)
        error = self.last_error if self.last_error is not None else np.zeros(m)
        return TaskTerms(J, velocity, error, weights, names)

    def _rows_meta(self, m: int) -> tuple[np.ndarray, list[str]]:
        """Row weights (read-only) and row names for m rows, cached while m and the weight stay the same."""
        cache = self._row_cache
        if cache is None or cache[0] != m or cache[1] != self.weight:
            weights = np.full(m, self.weight)
            weights.flags.writeable = False
            cache = self._row_cache = (m, self.weight, weights, self.row_names(m))
        return cache[2], cache[3]

    def status(self, state: State) -> str:
        """One readable line: name, error norm with unit, weight."""
        error = self.compute_error(state)
        return f"{self.name:<24s} |e| = {np.linalg.norm(error):.3e} {self.unit:<6s} weight {self.weight:g}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, gain={self._gain}, weight={self.weight})"


_ZEROS: dict[int, np.ndarray] = {}


def _zeros(m: int) -> np.ndarray:
    """m zeros, shared and read-only."""
    z = _ZEROS.get(m)
    if z is None:
        z = _ZEROS[m] = np.zeros(m)
        z.flags.writeable = False
    return z


AXES = ("x", "y", "z", "rx", "ry", "rz")


def parse_axes(axes: str | list[str] | None, allowed: tuple[str, ...], what: str) -> np.ndarray:
    """Row indices (into ``allowed``) selected by an axes string such as ``"xy"`` or ``["x", "rz"]``."""
    if axes is None:
        return np.arange(len(allowed))
    tokens: list[str] = []
    if isinstance(axes, str):
        i = 0
        text = axes.replace(" ", "").replace(",", "")
        while i < len(text):
            step = 2 if text[i] == "r" else 1
            tokens.append(text[i:i + step])
            i += step
    else:
        tokens = list(axes)
    bad = [t for t in tokens if t not in allowed]
    if bad or not tokens or len(set(tokens)) != len(tokens):
        raise InvalidInputError(f"{what}: axes {axes!r} invalid; choose distinct axes among {', '.join(allowed)}")
    return np.array([allowed.index(t) for t in tokens])
