"""Input checks shared by the numerical core: one clear ``ValueError`` per problem."""

from __future__ import annotations

import numpy as np


def as_finite_array(value: object, name: str, *, ndim: int | None = None) -> np.ndarray:
    """Convert ``value`` to a float64 array, checking its rank and finiteness.

    Raises
    ------
    ValueError
        If the value is not numeric, has the wrong number of dimensions, or
        holds NaN or infinity; the message names ``name``.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric: {exc}") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinity")
    return arr
