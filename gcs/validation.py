"""Input checks shared by the numerical core: one clear ``ValueError`` per problem."""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

import numpy as np


def as_finite_array(
    value: object, name: str, *, ndim: int | None = None, shape: tuple[int, ...] | None = None
) -> np.ndarray:
    """Convert ``value`` to a float64 array, checking its rank, shape and finiteness.

    Raises
    ------
    ValueError
        If the value is not numeric, has the wrong number of dimensions or the wrong
        shape, or holds NaN or infinity; the message names ``name``.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric: {exc}") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinity")
    return arr


def require_positive(obj: object, names: Iterable[str], *, allow_zero: bool = False) -> None:
    """Check that the named attributes of ``obj`` are finite real numbers > 0 (>= 0).

    Raises
    ------
    ValueError
        Naming ``Type.attribute`` and the value, for the first one that is not (booleans
        are not numbers here).
    """
    owner = type(obj).__name__
    bound = ">= 0" if allow_zero else "> 0"
    for name in names:
        value = getattr(obj, name)
        ok = False
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            v = float(value)
            ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
        if not ok:
            raise ValueError(f"{owner}.{name} must be finite and {bound}, got {value!r}")
