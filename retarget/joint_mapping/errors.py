"""Errors of the joint-space mapping and actuation (all derive from :class:`retarget.errors.RetargetError`)."""
from __future__ import annotations

from ..errors import RetargetError


class JointMappingError(RetargetError):
    """Base of the errors of :mod:`retarget.joint_mapping`."""


class MappingFileError(JointMappingError):
    """A mapping TOML that cannot be read or does not fit its hand (names the key and the valid choices)."""


class MappingShapeError(JointMappingError, ValueError):
    """An array of the wrong shape, with NaN, or in the wrong unit (degrees for radians)."""


class CalibrationError(JointMappingError):
    """Calibration data that cannot determine the mapping (too few frames, mismatched pairs)."""


class SingularCalibrationError(CalibrationError):
    """A human angle that is constant (or a set of angles that is collinear) over the calibration frames."""

    def __init__(self, message: str, angles: tuple[str, ...]):
        super().__init__(message)
        self.angles = angles


class CalibrationWarning(UserWarning):
    """Calibration went ahead but part of the mapping stayed at its prior (regularised singular data)."""


class ActuatorRangeError(JointMappingError, ValueError):
    """Actuator commands outside their range (names the actuators, values and ranges)."""
