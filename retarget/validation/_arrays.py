"""The read-only array copy every validation result stores (results handed to users must not be mutable)."""
from __future__ import annotations

import numpy as np


def read_only(a, dtype=float) -> np.ndarray:
    """A read-only copy of ``a`` as ``dtype`` (None: keep ``a``'s dtype, e.g. for bool/int result arrays)."""
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a
