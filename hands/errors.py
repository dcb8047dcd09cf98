"""The one exception base of the ``hands`` package.

Every error raised on purpose by ``hands`` derives from :class:`HandsError`, so callers can catch the
package's failures with one ``except``. Messages name the bad value and list the valid choices.
"""
from __future__ import annotations

from collections.abc import Iterable


class HandsError(Exception):
    """Base of every deliberate error in ``hands``."""


class UnknownNameError(HandsError, KeyError):
    """A name (frame, joint, hand, keypoint, order ...) that does not exist; lists the valid ones."""

    def __init__(self, kind: str, name: object, valid: Iterable[object], where: str = ""):
        valid = list(valid)
        shown = ", ".join(map(str, valid[:60])) + (" ..." if len(valid) > 60 else "")
        loc = f" in {where}" if where else ""
        self.kind, self.name, self.valid = kind, name, valid
        super().__init__(f"unknown {kind} {name!r}{loc}; valid {kind}s: {shown}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return self.args[0]


class ModelError(HandsError):
    """A robot model (URDF/MJCF) that cannot be used: missing meshes, unsupported joints, bad XML."""


class DescriptionError(HandsError):
    """A hand description (TOML) that does not fit its hand."""


class CouplingError(HandsError):
    """A joint coupling (mimic, tendon, actuator map) that is inconsistent or names missing joints."""


class InputError(HandsError, ValueError):
    """Array input of the wrong shape, units, or with NaN."""
