"""Validation helpers for user input: every failure is a TaskqpError with an actionable message."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from .exceptions import InvalidInputError, ShapeError


def as_vector(value: object, size: int | None, what: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` (any length when None)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        raise ShapeError(what, (size,) if size is not None else "(n,)", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{what}: contains NaN or inf: {arr}")
    return arr


def as_matrix(value: object, shape: tuple[int | None, int | None], what: str) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array; None in ``shape`` accepts any size."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    ok = arr.ndim == 2 and all(e is None or e == r for e, r in zip(shape, arr.shape, strict=True))
    if not ok:
        raise ShapeError(what, tuple("any" if e is None else e for e in shape), arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{what}: contains NaN or inf")
    return arr


def positive(value: float, what: str, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, checking that it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{what}: expected a number, received {value!r}") from None
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{what}: must be finite and {bound}, received {value!r}")
    return x


def gain_vector(value: float | Sequence[float], size: int, what: str) -> np.ndarray:
    """A scalar or per-axis gain as a non-negative vector of length ``size``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    arr = as_vector(arr, size, what)
    if np.any(arr < 0):
        raise InvalidInputError(f"{what}: gains must be >= 0, received {arr}")
    return arr


class LazyList(Sequence):
    """A list built on first use by ``make()`` (row names read only when something is reported, critical
    points made only when iterated). ``length``, when known, answers ``len()`` without building the list."""

    __slots__ = ("_items", "_length", "_make")

    def __init__(self, make: Callable[[], Iterable[Any]], length: int | None = None) -> None:
        self._make: Callable[[], Iterable[Any]] | None = make
        self._items: list[Any] | None = None
        self._length = length

    def _list(self) -> list[Any]:
        if self._items is None:
            self._items = list(self._make())  # type: ignore[misc]
            self._make = None
        return self._items

    def __getitem__(self, index: Any) -> Any:
        return self._list()[index]

    def __len__(self) -> int:
        return self._length if self._length is not None else len(self._list())

    def __iter__(self) -> Iterator[Any]:
        return iter(self._list())

    def __eq__(self, other: object) -> bool:
        return self._list() == (list(other) if isinstance(other, Sequence) else other)

    def __add__(self, other: Sequence[Any]) -> list[Any]:
        return self._list() + list(other)

    def __radd__(self, other: Sequence[Any]) -> list[Any]:
        return list(other) + self._list()

    def __repr__(self) -> str:
        return repr(self._list())
