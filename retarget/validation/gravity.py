"""The direction gravity pulls in: one check for the validation report, the MuJoCo scenes and their callers.

NumPy only (no MuJoCo), so the geometric checks can take a gravity direction where MuJoCo is not installed.
"""
from __future__ import annotations

import numpy as np

from .errors import ValidationInputError


def unit_gravity_dir(g, name: str = "gravity_dir",
                     error: type[Exception] = ValidationInputError) -> tuple[float, float, float]:
    """g / |g| as a tuple of floats; raises ``error`` for a wrong shape, NaN/inf or a (near) zero vector."""
    try:
        v = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be a 3-vector (gx, gy, gz), got {g!r}") from None
    if v.shape != (3,):
        raise error(f"{name} must be a 3-vector (gx, gy, gz), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise error(f"{name} contains NaN or inf: {v.tolist()}")
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise error(f"{name} must be non-zero (the direction gravity pulls in), got {v.tolist()}")
    return tuple(float(x) for x in v / n)
