"""The linear map of a keypoint sequence as a :class:`~retarget.mapping.SequenceResult` (what `retarget map` prints).

Per frame: K2J angles -> q = A clip(M θ + b) + b_c -> actuators u = C q; the wrist is placed from the keypoints
exactly as the fixed-wrist keypoint mapping places it (T_world_root = T_world_humanwrist · T_humanwrist_root),
and the keypoint error is the keypoint mapping's own (same rule, same scale), so the two methods' summaries
compare directly.

A closed-form map has no solver status: a frame counts as converged when its keypoints are finite and its
mean keypoint error is within the keypoint mapping's tolerance (status ``converged_step``, 0 iterations),
``error_above_tolerance`` otherwise, ``skipped_nonfinite_input`` for frames with NaN keypoints.
"""
from __future__ import annotations

import time

import numpy as np

from hands.human.k2j import k2j

from ..errors import RetargetError
from .evaluate import keypoint_errors
from .linear import LinearMap


def map_sequence_linear(hand, keypoints, *, mapping=None, rule="C", scale="auto", thumb_pip: str | None = None,
                        retargeter=None):
    """SequenceResult of the linear map of (T, 21, 3) keypoints (metres, any frame); see the module docstring."""
    from ..mapping import MappingOptions, Retargeter  # deferred: trimesh, coal, scipy
    from ..mapping.result import STATUS_NAMES, SequenceResult  # deferred: trimesh, coal, scipy

    lmap = LinearMap(hand, mapping)
    options = MappingOptions() if thumb_pip is None else MappingOptions(thumb_pip=thumb_pip)
    rt = retargeter or Retargeter(hand, rule, wrist="fixed", scale=scale, options=options)
    if rt.problem_options.wrist != "fixed":
        raise RetargetError("the linear map places the wrist from the keypoints: use a fixed-wrist retargeter")
    k = rt.check_keypoints(keypoints)
    T = k.shape[0]
    finite = np.isfinite(k).all(axis=(1, 2))
    tic = time.perf_counter()
    q_ind = np.full((T, hand.n_independent), np.nan)
    q = np.full((T, hand.n_joints), np.nan)
    clipped = np.zeros((T, hand.n_independent), bool)
    if finite.any():
        res = lmap.map_angles(k2j(k[finite]).angles)
        q_ind[finite], q[finite], clipped[finite] = res.q_independent, res.q, res.clipped
    t_map = time.perf_counter() - tic

    tic = time.perf_counter()
    s = rt.resolve_scale(k) if finite.any() else float("nan")
    k_side = rt.side_keypoints(keypoints)  # a left hand is placed on the left hand's keypoints (angles: the same)
    T_world_root = rt.frame_params(k_side, s).T_world_root
    err = keypoint_errors(rt, q_ind, k_side, s)
    mean_err = np.full(T, np.nan)
    rows = np.isfinite(err).all(axis=1)
    mean_err[rows] = err[rows].mean(axis=1)
    t_eval = time.perf_counter() - tic
    tol = rt.problem_options.error_tolerance
    converged = rows & (mean_err <= tol)
    status = np.full(T, STATUS_NAMES.index("converged_step"), np.int32)
    status[finite & ~converged] = STATUS_NAMES.index("error_above_tolerance")
    status[~finite] = STATUS_NAMES.index("skipped_nonfinite_input")
    C = rt.spec.actuator_matrix
    act = None if C is None else q @ C.T
    cost = _keypoint_cost(rt, err)
    return SequenceResult(
        hand=hand.name, rule=rt.rule.name, joint_names=hand.joint_names, keypoint_names=rt.problem.keypoint_names,
        q=q, q_independent=q_ind, actuators=act, T_world_wrist=T_world_root, keypoint_error=err, converged=converged,
        status=status, iterations=np.zeros(T, np.int32), cost=cost, seconds=np.full(T, t_map / max(T, 1)), scale=s,
        info={
            "method": "linear", "wrist": "fixed",
            "mapping": str(lmap.mapping.source) if lmap.mapping.source else "given",
            "clip_fraction": float(clipped[finite].mean()) if finite.any() else 0.0,
            "frames_clipped_fraction": float(clipped[finite].any(axis=1).mean()) if finite.any() else 0.0,
            "error_tolerance_mm": tol * 1e3,
            "evaluation_seconds": t_eval,
            "status_note": "closed-form map: converged_step = within the error tolerance, 0 iterations",
        },
    )


def _keypoint_cost(rt, err: np.ndarray) -> np.ndarray:
    """Σ_i w_i ρ(e_i) per frame: the keypoint part of the keypoint mapping's objective, for the same errors."""
    from ..mapping.costs import kernel_value  # deferred: trimesh, coal, scipy

    groups = [g for g in rt.problem.groups if g.name.startswith("keypoint:")]
    out = np.zeros(err.shape[0])
    for i, g in enumerate(groups):
        out += g.weight * kernel_value(g.kernel, err[:, i] ** 2, g.param)
    return out


def map_linear_cli(hand, keypoints, args):
    """`retarget map --method linear`: reads --mapping, --rule, --wrist, --scale, --thumb-pip from ``args``."""
    for flag, attr in (("--object", "object"), ("--self-collision", "self_collision")):
        if getattr(args, attr, None):
            raise RetargetError(f"{flag} is not supported with --method linear: the linear map does not see the "
                                "object or collisions; use --method optimise")
    if getattr(args, "wrist", "fixed") == "free":  # "auto" is fixed here
        raise RetargetError("--method linear places the wrist from the keypoints: use --wrist fixed (the default)")
    try:
        scale = float(args.scale)
    except (TypeError, ValueError):
        scale = getattr(args, "scale", "auto")
    return map_sequence_linear(hand, keypoints, mapping=getattr(args, "mapping", None), rule=getattr(args, "rule", "C"),
                               scale=scale, thumb_pip=getattr(args, "thumb_pip", None))
