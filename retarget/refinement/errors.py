"""Errors of the refinement stage (all derive from :class:`retarget.errors.RetargetError`)."""
from __future__ import annotations

from ..errors import RetargetError


class RefinementInputError(RetargetError, ValueError):
    """Input of the refinement with the wrong shape, an unknown name, an object without volume."""
