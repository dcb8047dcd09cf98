"""The one exception base of the ``transfer`` package (tools/objects, alignment, contact transport)."""
from __future__ import annotations


class TransferError(Exception):
    """Base of every deliberate error in ``transfer``; messages name the bad value and the valid choices."""


class ObjectError(TransferError, ValueError):
    """An object mesh or pose that cannot be used: missing file, no faces, no volume, wrong units, bad pose."""
