"""Joint-space mapping and actuation (UniFucGrasp): q_R = M·θ_H + b, then actuators u = C·q.

- :mod:`.matrix`: the mapping matrix M (fingerwise blocks), its TOML file, the shipped defaults;
- :mod:`.linear`: the batched linear map θ_H -> q (clipped to the joint limits, through the coupling);
- :mod:`.calibrate`: ridge least-squares fit of M from pairs or by self-calibration with the rule-C mapping;
- :mod:`.evaluate`: angle prediction error and keypoint error against the keypoint mapping;
- :mod:`.actuation`: the coupling matrix C, joints <-> actuators, ranges;
- :mod:`.sequence`: a keypoint sequence through the linear map as a SequenceResult (`retarget map --method linear`).
"""
from .actuation import Actuation, ActuatorCommand
from .calibrate import (
    DEFAULT_LAMBDA,
    CalibrationPairs,
    CalibrationResult,
    calibrate,
    fit_mapping,
    holdout_mask,
    self_calibration_pairs,
)
from .errors import (
    ActuatorRangeError,
    CalibrationError,
    CalibrationWarning,
    JointMappingError,
    MappingFileError,
    MappingShapeError,
    SingularCalibrationError,
)
from .evaluate import AngleError, angle_prediction_error, keypoint_errors
from .linear import LinearMap, LinearMapResult
from .matrix import ANGLE_NAMES, JointMapping, Row, default_mapping, load_mapping, mapping_names, resolve_rows
from .sequence import map_linear_cli, map_sequence_linear

__all__ = [
    "JointMapping", "Row", "ANGLE_NAMES", "load_mapping", "default_mapping", "mapping_names", "resolve_rows",
    "LinearMap", "LinearMapResult", "map_sequence_linear", "map_linear_cli",
    "CalibrationPairs", "CalibrationResult", "self_calibration_pairs", "fit_mapping", "calibrate", "holdout_mask",
    "DEFAULT_LAMBDA", "AngleError", "angle_prediction_error", "keypoint_errors", "Actuation", "ActuatorCommand",
    "JointMappingError", "MappingFileError", "MappingShapeError", "CalibrationError", "SingularCalibrationError",
    "CalibrationWarning", "ActuatorRangeError",
]
