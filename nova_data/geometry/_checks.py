"""Input checks shared by the geometry modules (internal)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import GeometryError

FloatArray = NDArray[np.float64]


def as_float64(name: str, value: Any, shape: tuple[int | None, ...]) -> FloatArray:
    """Return ``value`` as a new float64 array of ``shape`` (None = any size), all finite.

    Raises:
        GeometryError: wrong shape or non-finite entries; the message names ``name``.
    """
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{name}: cannot convert to a float64 array ({exc})") from exc
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape)
    ):
        want_text = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise GeometryError(f"{name}: expected shape {want_text}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise GeometryError(f"{name}: contains NaN or infinite values")
    return array
