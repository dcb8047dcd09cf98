"""hands: robot hands (URDF/MJCF, couplings, descriptions, built-ins), the human hand, kinematics."""
from .errors import CouplingError, DescriptionError, HandsError, InputError, ModelError, UnknownNameError

__all__ = ["HandsError", "UnknownNameError", "ModelError", "DescriptionError", "CouplingError", "InputError"]
