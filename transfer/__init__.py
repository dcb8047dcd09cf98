"""transfer: carry a human grasp from a base tool to a new tool of the same class (human side only).

Public API (details in each module):
    load_object, ToolObject, SdfGrid                  objects          the one object type: mesh in metres, signed
                                                                       distance, convex parts, poses
    convex_decomposition, ConvexDecomposition         parts            convex parts and mass properties
    synthesize_grasp, HumanGrasp                      grasp_synthesis  human power/precision grasps on a tool
    align, Alignment                                  alignment        PCA/SVD alignment (+ ICP, scale), Chamfer
    HandObjectProblem, FitWeights                     hand_fit         the hand-on-object least squares
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from hands.lazy import lazy_attributes

if TYPE_CHECKING:  # the static types of the lazily loaded names
    from .alignment import Alignment, AlignmentWarning, align  # noqa: F401
    from .errors import ObjectError, TransferError  # noqa: F401
    from .grasp_synthesis import GRASP_TYPES, HumanGrasp, synthesize_grasp  # noqa: F401
    from .hand_fit import FitWeights, HandObjectFit, HandObjectProblem  # noqa: F401
    from .objects import SdfGrid, ToolObject, load_object  # noqa: F401
    from .parts import ConvexDecomposition, convex_decomposition  # noqa: F401

# Loaded on first use, so importing one light module (transfer.errors, transfer.objects: what `retarget map`
# needs) does not import the alignment, synthesis and fitting stack with it.
_LAZY = {
    **dict.fromkeys(("Alignment", "AlignmentWarning", "align"), "transfer.alignment"),
    **dict.fromkeys(("ObjectError", "TransferError"), "transfer.errors"),
    **dict.fromkeys(("GRASP_TYPES", "HumanGrasp", "synthesize_grasp"), "transfer.grasp_synthesis"),
    **dict.fromkeys(("FitWeights", "HandObjectFit", "HandObjectProblem"), "transfer.hand_fit"),
    **dict.fromkeys(("SdfGrid", "ToolObject", "load_object"), "transfer.objects"),
    **dict.fromkeys(("ConvexDecomposition", "convex_decomposition"), "transfer.parts"),
}
__all__ = list(_LAZY)
__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
