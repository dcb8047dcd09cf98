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


def freeze_arrays(obj, names) -> None:
    """Each named field of the frozen dataclass ``obj`` that is not None as :func:`read_only` of it, its own dtype
    kept (for ``__post_init__``: the result holds copies its caller cannot change)."""
    for name in names:
        v = getattr(obj, name)
        if v is not None:
            object.__setattr__(obj, name, read_only(v, None))
