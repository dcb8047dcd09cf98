"""The one exception base of the ``retarget`` package (mapping, validation, pipelines, CLI)."""
from __future__ import annotations


class RetargetError(Exception):
    """Base of every deliberate error in ``retarget``; messages name the bad value and the valid choices."""
