"""The read-only array helper's former home: it lives in :mod:`hands.arrays` (one helper for every layer).

Kept as a re-export so that code written against the old path (refinement work in flight) still imports."""
from hands.arrays import read_only

__all__ = ["read_only"]
