"""transfer: carry a human grasp from a base tool to a new tool of the same class (human side only).

Public API (details in each module):
    load_object, ToolObject, SdfGrid                  objects          the one object type: mesh in metres, signed
                                                                       distance, convex parts, poses
    convex_decomposition, ConvexDecomposition         parts            convex parts and mass properties
    synthesize_grasp, HumanGrasp                      grasp_synthesis  human power/precision grasps on a tool
    align, Alignment                                  alignment        PCA/SVD alignment (+ ICP, scale), Chamfer
    HandObjectProblem, FitWeights                     hand_fit         the hand-on-object least squares
"""
from .alignment import Alignment, AlignmentWarning, align
from .errors import ObjectError, TransferError
from .grasp_synthesis import GRASP_TYPES, HumanGrasp, synthesize_grasp
from .hand_fit import FitWeights, HandObjectFit, HandObjectProblem
from .objects import SdfGrid, ToolObject, load_object
from .parts import ConvexDecomposition, convex_decomposition

__all__ = ["Alignment", "AlignmentWarning", "align", "ObjectError", "TransferError", "GRASP_TYPES", "HumanGrasp",
           "synthesize_grasp", "FitWeights", "HandObjectFit", "HandObjectProblem", "SdfGrid", "ToolObject",
           "load_object", "ConvexDecomposition", "convex_decomposition"]
