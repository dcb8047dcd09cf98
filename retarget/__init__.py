"""retarget: human functional grasps to dexterous robot hands."""
from transfer.transport import transfer_grasp  # the human side of intra-class transfer (transfer/transport.py)

from .errors import RetargetError
from .validation.force_closure import force_closure

__all__ = ["RetargetError", "force_closure", "transfer_grasp"]
__version__ = "0.1.0"
