"""Refinement: from a mapped pose to a grasp that holds (contact intent, contact optimisation, closed-loop MuJoCo
execution). The planner's call is :func:`refine_grasps`."""
from .errors import RefinementInputError
from .execute import ExecuteOptions, ExecutionOutcome, execute_refined
from .intent import (
    GRASP_TYPES,
    ContactIntent,
    intent_for_grasp_type,
    intent_from_capture,
    intent_from_contact_map,
)
from .optimise import OptimiseOptions, OptimiseResult, refine_contacts
from .refine import STATUSES, RefinedGrasp, RefinementResult, RefineOptions, refine_grasps, refine_one

__all__ = [
    "GRASP_TYPES", "STATUSES", "ContactIntent", "ExecuteOptions", "ExecutionOutcome", "OptimiseOptions",
    "OptimiseResult", "RefineOptions", "RefinedGrasp", "RefinementInputError", "RefinementResult",
    "execute_refined", "intent_for_grasp_type", "intent_from_capture", "intent_from_contact_map", "refine_contacts",
    "refine_grasps", "refine_one",
]
