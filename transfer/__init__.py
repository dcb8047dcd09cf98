"""transfer: carry a human grasp from a base tool to a new tool of the same class (human side only).

Public API (details in each module):
    load_object, ToolObject, SdfGrid                  objects          meshes in metres, signed distance, poses
    synthesize_grasp, HumanGrasp                      grasp_synthesis  human power/precision grasps on a tool
    align, Alignment                                  alignment        PCA/SVD alignment (+ ICP, scale), Chamfer
    HandObjectProblem, FitWeights                     hand_fit         the hand-on-object least squares
"""
from .alignment import Alignment, AlignmentWarning, align
from .errors import ObjectError, TransferError
from .grasp_synthesis import GRASP_TYPES, HumanGrasp, synthesize_grasp
from .hand_fit import FitWeights, HandObjectFit, HandObjectProblem
from .objects import SdfGrid, ToolObject, load_object

__all__ = ["Alignment", "AlignmentWarning", "align", "ObjectError", "TransferError", "GRASP_TYPES", "HumanGrasp",
           "synthesize_grasp", "FitWeights", "HandObjectFit", "HandObjectProblem", "SdfGrid", "ToolObject",
           "load_object"]
