"""Kinematic mapping: human keypoints -> robot joint angles (keypoint optimisation, rules A/B/C)."""
from .contact import ContactOptions
from .costs import KeypointCost
from .geometry import Sphere
from .problem import ConvexParts, MappingProblem, ProblemOptions, build_problem
from .result import STATUS_NAMES, MappingResult, SequenceResult
from .retargeter import MappingOptions, Retargeter
from .rules import BUILTIN_RULES, Correspondence, Rule, RuleError, builtin_rule, custom_rule, resolve_rule
from .solvers import SolverOptions

__all__ = [
    "Retargeter", "MappingOptions", "ContactOptions", "Rule", "RuleError", "builtin_rule", "custom_rule", "resolve_rule", "Correspondence",
    "BUILTIN_RULES", "MappingProblem", "ProblemOptions", "build_problem", "ConvexParts", "Sphere", "KeypointCost",
    "SolverOptions", "MappingResult", "SequenceResult", "STATUS_NAMES",
]
