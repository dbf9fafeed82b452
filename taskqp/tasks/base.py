"""The Task interface: at a State every task gives a Jacobian, a desired task velocity and an error.

A task asks for ``J q̇ = ẋ`` with ``ẋ = ẋ_d + K e`` (eq. 4, 12, 13): ``ẋ_d`` the feed-forward velocity of the
target, ``e`` the error and ``K`` a positive gain (1/s). ``weight`` ranks tasks inside one priority level
(larger = more important; the weighted QP and PWDLS use it, PWDLS as p = 1/weight, EQUATIONS.md (40)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._checks import gain_vector, positive
from ..exceptions import InvalidInputError

if TYPE_CHECKING:
    from ..state import State


@dataclass
class TaskTerms:
    """A task evaluated at one state: ``J q̇ = xdot`` wanted, with per-row ``weights``."""

    jacobian: np.ndarray   # (m, nv)
    velocity: np.ndarray   # (m,) desired task velocity ẋ
    error: np.ndarray      # (m,) task error e
    weights: np.ndarray    # (m,) row weights (the task weight repeated)
    names: list[str]       # (m,) row labels for reports and infeasibility messages


class Task:
    """Base class of every task. Subclasses implement ``compute_jacobian`` and ``compute_error``."""

    unit = ""  # unit of the error, for status lines

    def __init__(self, name: str, gain: float | np.ndarray = 1.0, weight: float = 1.0,
                 max_feedback: float | None = None) -> None:
        self.name = name
        #: Cap on ‖K e‖ (task units/s): a far target does not command an absurd velocity. None: no cap.
        self.max_feedback = None if max_feedback is None else positive(max_feedback, f"{name}.max_feedback")
        self.weight = positive(weight, f"{name}.weight")
        if np.ndim(gain) == 0:
            gain = positive(float(gain), f"{name}.gain", allow_zero=True)
        else:
            gain_vector(gain, np.size(gain), f"{name}.gain")
        self._gain = gain
        self._row_cache: tuple[int, float, np.ndarray, list[str]] | None = None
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

    # -- shared ---------------------------------------------------------------------------------------------
    def gain_for(self, m: int) -> np.ndarray | float:
        """The gain K as a scalar or a vector of the task's m rows."""
        gain = self._gain
        if type(gain) is float:
            return gain
        if np.ndim(gain) == 0:
            return float(gain)
        return gain_vector(gain, m, f"{self.name}.gain (one per task row)")

    @property
    def gain(self) -> float | np.ndarray:
        return self._gain

    @gain.setter
    def gain(self, value: float | np.ndarray) -> None:
        if np.ndim(value) == 0:
            value = positive(float(value), f"{self.name}.gain", allow_zero=True)
        self._gain = value

    def _velocity(self, state: State, error: np.ndarray) -> np.ndarray:
        feedback = self.gain_for(error.shape[0]) * error
        if self.max_feedback is not None:
            norm = float(np.linalg.norm(feedback))
            if norm > self.max_feedback:
                feedback = feedback * (self.max_feedback / norm)
        return self.feedforward(state) + feedback

    def compute_velocity(self, state: State) -> np.ndarray:
        """Desired task velocity ẋ = ẋ_d + K e (eq. 4, 12, 13), K e capped at ``max_feedback``."""
        return self._velocity(state, self.compute_error(state))

    def evaluate(self, state: State) -> TaskTerms:
        """Jacobian, desired velocity, error and row weights at ``state``."""
        J = self.compute_jacobian(state)
        error = self.compute_error(state)
        self.last_error = error
        velocity = self._velocity(state, error)
        m = J.shape[0]
        weights, names = self._rows_meta(m)
        return TaskTerms(J, np.asarray(velocity, dtype=float).reshape(m), error, weights, names)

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
