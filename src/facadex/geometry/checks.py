"""Shape checks at public boundaries, with messages that name what arrived."""

from __future__ import annotations

import numpy as np

from facadex.errors import InputError


def as_points(a, dim: int, name: str) -> np.ndarray:
    """Return ``a`` as a float64 array whose last axis has length ``dim``.

    >>> as_points([1, 2, 3], 3, "p").shape
    (3,)
    """
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise InputError(f"{name} must have shape (..., {dim}); got {arr.shape}")
    return arr
