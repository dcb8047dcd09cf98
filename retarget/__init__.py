"""retarget: human functional grasps to dexterous robot hands."""
from .errors import RetargetError
from .validation.force_closure import force_closure

__all__ = ["RetargetError", "force_closure"]
__version__ = "0.1.0"
