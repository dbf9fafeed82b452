"""Validation helpers for user input: every failure is a TaskqpError with an actionable message."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Generic, TypeVar, overload

import numpy as np

from .exceptions import InvalidInputError, ShapeError

_T = TypeVar("_T")


def as_vector(value: object, size: int | None, what: str, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` (any length when None); with ``allow_inf``,
    ±inf entries are kept (a limit that does not bound) and only NaN is refused."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: cannot be read as numbers ({exc})") from None
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        raise ShapeError(what, (size,) if size is not None else "(n,)", arr.shape)
    if allow_inf:
        if np.isnan(arr).any():
            raise InvalidInputError(f"{what}: contains NaN (use ±inf for no bound): {arr}")
    elif not np.all(np.isfinite(arr)):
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


def positive(value: object, what: str, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, checking that it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        x = float(value)  # type: ignore[arg-type]  # number-like values; the rest is reported below
    except (TypeError, ValueError):
        raise InvalidInputError(f"{what}: expected a number, received {value!r}") from None
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{what}: must be finite and {bound}, received {value!r}")
    return x


def gain_vector(value: object, size: int, what: str) -> np.ndarray:
    """A scalar or per-axis gain as a non-negative vector of length ``size``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    arr = as_vector(arr, size, what)
    if np.any(arr < 0):
        raise InvalidInputError(f"{what}: gains must be >= 0, received {arr}")
    return arr


class LazyList(Sequence[Any]):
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


class Checked(Generic[_T]):
    """A public attribute validated on every write: ``check(instance, value)`` returns the value to store or
    raises the TaskqpError the constructor raises (constructors assign through it too, so the messages are the
    same). A refused value leaves the attribute as it was. The descriptor has no ``__get__`` at run time: reads
    are plain instance-dictionary reads, so the control loop pays nothing for the check (type checkers see the
    stored type through the ``__get__`` declared for them only). Every accepted write bumps the instance's
    parameter version (:func:`changed`), which the caches of the fused step compare."""

    __slots__ = ("check", "name")

    def __init__(self, check: Callable[[Any, Any], _T]) -> None:
        self.check = check
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    if TYPE_CHECKING:
        @overload
        def __get__(self, instance: None, owner: type) -> Checked[_T]: ...

        @overload
        def __get__(self, instance: object, owner: type) -> _T: ...

        def __get__(self, instance: object, owner: type) -> Checked[_T] | _T: ...

    def __set__(self, instance: Any, value: Any) -> None:
        stored = self.check(instance, value)
        attributes = instance.__dict__
        attributes[self.name] = stored
        attributes["_version"] = attributes.get("_version", 0) + 1


def changed(instance: Any) -> int:
    """Bump and return ``instance``'s parameter version: a setter that writes an attribute past ``Checked`` calls
    this, so a cache holding the parameters (``solvers.fused.FusedRows``) sees the change at its next step."""
    attributes = instance.__dict__
    version = attributes["_version"] = attributes.get("_version", 0) + 1
    return version


def frozen(array: np.ndarray) -> np.ndarray:
    """``array`` as a read-only C-ordered float array of its own (a copy): stored parameters cannot change in
    place, past the setters that bump the version, and reach the compiled kernels in one memory layout (a
    pinocchio matrix is column-major; each layout would compile its own specialisation)."""
    out = np.array(array, dtype=float, order="C")
    out.setflags(write=False)
    return out


#: Largest |RᵀR − I| entry and |det R − 1| accepted for a rotation matrix (float64 products of rotations stay
#: near 1e-15; values typed with 6 decimals stay near 1e-6).
ROTATION_TOLERANCE = 1e-5


def rotation(value: object, what: str) -> np.ndarray:
    """Return ``value`` as a finite 3 x 3 rotation matrix: orthonormal (RᵀR = I) and det R = +1 to
    ``ROTATION_TOLERANCE``, else InvalidInputError saying which property fails."""
    if type(value) is np.ndarray and value.shape == (3, 3) and value.dtype == np.float64 and math.isfinite(
            value.sum()):
        R = value  # the common case, without as_matrix's conversions
    else:
        R = as_matrix(value, (3, 3), what)
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()  # 9 floats: cheaper than a BLAS call on a 3 x 3
    deviation = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
                    abs(c * c + f * f + i * i - 1.0), abs(a * b + d * e + g * h), abs(a * c + d * f + g * i),
                    abs(b * c + e * f + h * i))  # the entries of RᵀR − I
    if deviation > ROTATION_TOLERANCE:
        raise InvalidInputError(f"{what}: not a rotation matrix, its columns are not orthonormal (largest entry of "
                                f"R^T R - I is {deviation:.3g}, at most {ROTATION_TOLERANCE:g} allowed); give an "
                                f"orthonormal R with det R = +1")
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if abs(det - 1.0) > ROTATION_TOLERANCE:
        raise InvalidInputError(f"{what}: not a rotation matrix, det R = {det:.6g} (a reflection); give an "
                                f"orthonormal R with det R = +1")
    return R
