"""Setup shared by tests/test_mapping*.py (not a test module): rule correspondences, problems, FK targets."""
from __future__ import annotations

import numpy as np

from retarget.mapping import ProblemOptions, build_problem, resolve_rule
from retarget.mapping.retargeter import mapping_spec


def rule_correspondences(hand, rule):
    """The resolved correspondences of a built-in rule ("A", "B", "C") on ``hand``."""
    spec = mapping_spec(hand)
    return resolve_rule(rule, spec.keypoint_frames, list(spec.fingers))[1]


def rule_problem(hand, rule, **options):
    """(correspondences, keypoint-mapping problem) for ``rule`` on ``hand``; ``options`` go to ProblemOptions."""
    corr = rule_correspondences(hand, rule)
    return corr, build_problem(hand, corr, ProblemOptions(**options))


def fk_targets(hand, corr, q, T_world_root):
    """The robot's own keypoints at q, flattened (3K,): targets a perfect mapping reaches exactly."""
    pts = []
    for c in corr:
        T = hand.fk(q, c.frame, T_world_root)[0]
        pts.append(T[:3, :3] @ np.asarray(c.offset) + T[:3, 3])
    return np.ravel(pts)


def solver_bounds(prob):
    """The problem's bounds with infinities replaced by ±1e30, as the solvers take them."""
    lo = np.where(np.isfinite(prob.lower), prob.lower, -1e30)
    hi = np.where(np.isfinite(prob.upper), prob.upper, 1e30)
    return lo, hi
