"""Input checks shared by the core modules; they raise :class:`InvalidInputError`."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import InvalidInputError


def as_finite_array(
    value: ArrayLike, name: str, shape: tuple[int | None, ...]
) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array, checking its shape and finiteness.

    Args:
        value: Anything numpy can turn into an array.
        name: The argument's name, used in the error message.
        shape: Expected shape; ``None`` in a position accepts any length there.

    Raises:
        InvalidInputError: If the shape differs or any entry is NaN or infinite.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"{name}: expected numbers of shape {_fmt(shape)}, got {value!r}"
        ) from exc
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        raise InvalidInputError(f"{name}: expected shape {_fmt(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: all entries must be finite, got NaN or inf")
    return arr


def check_range(value: float, name: str, low: float, high: float) -> float:
    """Return ``value`` as float if ``low <= value <= high`` and finite, else raise."""
    v = float(value)
    if not np.isfinite(v) or v < low or v > high:
        raise InvalidInputError(f"{name} = {value!r} is out of range; valid: [{low}, {high}]")
    return v


def _fmt(shape: tuple[int | None, ...]) -> str:
    return (
        "("
        + ", ".join("N" if s is None else str(s) for s in shape)
        + ("," if len(shape) == 1 else "")
        + ")"
    )
