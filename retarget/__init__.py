"""retarget: human functional grasps to dexterous robot hands."""
from .errors import RetargetError

__all__ = ["RetargetError"]
__version__ = "0.1.0"
