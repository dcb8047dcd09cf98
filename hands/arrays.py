"""Read-only arrays: what every frozen result of every layer holds (one helper, used by hands, transfer, retarget)."""
from __future__ import annotations

import numpy as np


def read_only(a, dtype=float, *, copy: bool = True) -> np.ndarray:
    """``a`` as a read-only C-ordered array of ``dtype`` (None: keep ``a``'s dtype, e.g. bool or int arrays).

    ``copy=True`` (the default) returns a new array and leaves ``a`` as it was; ``copy=False`` is for an array the
    caller has just made and owns (a hot path's fresh output): it is frozen in place when no conversion is needed.
    """
    a = np.array(a, dtype=dtype, order="C") if copy else np.asarray(a, dtype=dtype, order="C")
    a.setflags(write=False)
    return a
