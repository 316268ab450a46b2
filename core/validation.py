"""Input checks shared by the core: shapes, finiteness and signs, with the field named."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.exceptions import InvalidParameterError, NonFiniteError, ShapeError

FloatArray = NDArray[np.float64]


def as_array(value: ArrayLike, field: str, shape: Sequence[int | None] | None = None) -> FloatArray:
    """Return ``value`` as a finite float64 array of the given shape.

    Args:
        value: anything numpy can turn into an array.
        field: name used in error messages.
        shape: expected shape; ``None`` entries match any length.

    Raises:
        ShapeError: when the shape differs.
        NonFiniteError: when any entry is NaN or infinite.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{field}: not a numeric array ({exc})") from None
    if shape is not None:
        got = arr.shape
        ok = len(got) == len(shape) and all(
            want is None or g == want for g, want in zip(got, shape, strict=True)
        )
        if not ok:
            want_txt = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(f"{field}: expected shape {want_txt}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{field}: must be finite, got {arr.tolist()}")
    return arr


def as_vector(value: ArrayLike, field: str, size: int) -> FloatArray:
    """``as_array(value, field, (size,))``, quicker for a float64 array of that shape.

    The per-period check of an observation: a copy, finite, of the expected length.
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        arr = value.copy()
        if not np.isfinite(arr).all():
            raise NonFiniteError(f"{field}: must be finite, got {arr.tolist()}")
        return arr
    return as_array(value, field, (size,))


def positive_scalar(value: float, field: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float that is > 0 (or ≥ 0 with ``allow_zero``)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{field}: must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise NonFiniteError(f"{field}: must be finite, got {x}")
    if x < 0 or (x == 0 and not allow_zero):
        sign = "≥ 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{field}: must be {sign}, got {x}")
    return x


def frozen(arr: FloatArray) -> FloatArray:
    """Return ``arr`` marked read-only (a copy is not made)."""
    arr.setflags(write=False)
    return arr
