"""Errors of the validation checks (all derive from :class:`retarget.errors.RetargetError`)."""
from __future__ import annotations

from ..errors import RetargetError


class ValidationInputError(RetargetError, ValueError):
    """Input of a validation check with the wrong shape, NaN, an empty contact set, out-of-range values."""


class SolverError(RetargetError):
    """A solver that cannot be used (unknown name, not installed); lists the available ones."""
