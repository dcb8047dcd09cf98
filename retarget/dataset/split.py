"""Train/test split by object (UniFucGrasp's UFG: 8.5 : 1.5), so no test object is seen in training."""
from __future__ import annotations

import hashlib

from ..errors import RetargetError

TEST_FRACTION = 0.15


def split_objects(objects, test_fraction: float = TEST_FRACTION, seed: str = "retarget") -> dict[str, str]:
    """object -> "train" | "test". Objects are ordered by a seeded hash of their name (the same split on every
    machine and for every order of the manifest); the first round(test_fraction · n) are test, at least one when
    there are two or more objects. One object: train."""
    if not 0.0 <= test_fraction < 1.0:
        raise RetargetError(f"test_fraction must be in [0, 1), got {test_fraction}")
    names = sorted(set(objects))
    order = sorted(names, key=lambda o: hashlib.sha1(f"{seed}:{o}".encode()).hexdigest())
    n_test = round(test_fraction * len(names))
    if len(names) >= 2 and test_fraction > 0:
        n_test = max(n_test, 1)
    test = set(order[:n_test])
    return {o: "test" if o in test else "train" for o in names}
