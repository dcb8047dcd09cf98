"""retarget: human functional grasps to dexterous robot hands. The front door: the few calls a planner needs.

    import retarget
    hand = retarget.load_hand("shadow")
    keypoints = retarget.load_keypoints("capture.npz")                  # (T,21,3) metres, validated
    obj = retarget.load_object("bottle.obj")
    mapped = retarget.map_keypoints(hand, keypoints, obj, T_world_object)
    refined = retarget.refine(hand, mapped, obj, T_world_object)
    report = retarget.validate(hand, q, T_world_wrist, obj, T_world_object)

The calls live in :mod:`retarget.api`; every name loads on first use, so ``import retarget`` (and the command
line) starts without NumPy, Pinocchio, CasADi or MuJoCo.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from hands.lazy import lazy_attributes

from .errors import RetargetError

if TYPE_CHECKING:  # the static types of the names _LAZY loads on first use (never run; ruff cannot see __all__)
    from hands.human import HumanKeypoints  # noqa: F401
    from hands.robot import Hand  # noqa: F401
    from transfer.objects import ToolObject  # noqa: F401
    from transfer.transport import BaseHand, TransferOptions, TransferResult, transfer_grasp  # noqa: F401

    from .api import load_hand, load_keypoints, load_object, map_keypoints, read_poses, refine, transfer, validate  # noqa: F401
    from .mapping import ContactOptions, ConvexParts, MappingOptions, MappingResult, SequenceResult  # noqa: F401
    from .refinement import RefinedGrasp, RefinementResult, RefineOptions  # noqa: F401
    from .validation import GraspReport, MujocoOptions, ValidationOptions  # noqa: F401
    from .validation.force_closure import force_closure  # noqa: F401

_LAZY = {
    # the calls (retarget/api.py)
    "load_hand": "retarget.api", "load_keypoints": "retarget.api", "load_object": "retarget.api",
    "read_poses": "retarget.api", "map_keypoints": "retarget.api", "refine": "retarget.api",
    "validate": "retarget.api", "transfer": "retarget.api",
    # the result and option types they take and give
    "Hand": "hands.robot", "HumanKeypoints": "hands.human", "ToolObject": "transfer.objects",
    "ConvexParts": "retarget.mapping", "MappingResult": "retarget.mapping", "SequenceResult": "retarget.mapping",
    "RefineOptions": "retarget.refinement", "RefinedGrasp": "retarget.refinement",
    "RefinementResult": "retarget.refinement", "GraspReport": "retarget.validation",
    "ValidationOptions": "retarget.validation", "MujocoOptions": "retarget.validation",
    "MappingOptions": "retarget.mapping", "ContactOptions": "retarget.mapping",
    "BaseHand": "transfer.transport", "TransferOptions": "transfer.transport", "TransferResult": "transfer.transport",
    # older names of the front door, kept
    "force_closure": "retarget.validation.force_closure", "transfer_grasp": "transfer.transport",
}

__all__ = ["RetargetError", *_LAZY]
__version__ = "0.1.0"


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
