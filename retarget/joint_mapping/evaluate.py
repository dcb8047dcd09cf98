"""How far the linear map is from the keypoint mapping: angle prediction error and keypoint error.

Both use the keypoint mapping's own definitions, so the numbers compare like with like:
- angle prediction error (UniFucGrasp): e_j = (1/T) Σ_t |θ_pred,t,j − θ_true,t,j| per robot joint j, and the mean
  over joints, in degrees; θ_true is what the rule-C keypoint mapping gives for the same frames;
- keypoint error: ‖v_R,i(q) − v̂_H,i‖ per correspondence i, the first 3K rows of the keypoint mapping problem's
  residual ``problem.residual_fn(x, p)`` with x = q_independent (fixed wrist) and p from ``frame_params``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.arrays import read_only

from .errors import MappingShapeError


@dataclass(frozen=True)
class AngleError:
    """Angle prediction error over ``frames`` frames: per joint and overall, degrees."""

    joint_names: tuple[str, ...]
    per_joint_deg: np.ndarray  # (m,)
    overall_deg: float
    frames: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "per_joint_deg", read_only(self.per_joint_deg))

    def as_dict(self) -> dict:
        return {"overall_deg": self.overall_deg, "frames": self.frames,
                "per_joint_deg": {j: float(e) for j, e in zip(self.joint_names, self.per_joint_deg)}}


def angle_prediction_error(q_pred, q_true, joint_names) -> AngleError:
    """e_j = mean_t |θ_pred − θ_true| per joint (deg) and the mean over joints; frames with NaN are left out."""
    p, t = np.asarray(q_pred, float), np.asarray(q_true, float)
    if p.shape != t.shape or p.ndim != 2 or p.shape[1] != len(joint_names):
        raise MappingShapeError(
            f"predicted and true joint angles must both be (T, {len(joint_names)}), got {p.shape} and {t.shape}"
        )
    ok = np.isfinite(p).all(axis=1) & np.isfinite(t).all(axis=1)
    if not ok.any():
        raise MappingShapeError("no frame with finite predicted and true joint angles to compare")
    e = np.rad2deg(np.abs(p[ok] - t[ok])).mean(axis=0)
    return AngleError(tuple(joint_names), e, float(e.mean()), int(ok.sum()))


def keypoint_errors(retargeter, q_independent, keypoints, scale: float) -> np.ndarray:
    """(T, K) m: the keypoint mapping's per-correspondence error of q_independent for these keypoints.

    ``retargeter`` must have a fixed wrist (its variables are then exactly the independent joints). Frames
    with non-finite q or keypoints give NaN.
    """
    prob = retargeter.problem
    if prob.n_var != retargeter.hand.n_independent:
        raise MappingShapeError(
            "keypoint errors of a joint vector need a fixed-wrist retargeter (wrist='fixed'); this one has "
            f"{prob.n_var - retargeter.hand.n_independent} wrist variables"
        )
    x = np.asarray(q_independent, float)
    fp = retargeter.frame_params(keypoints, scale)
    params, finite = fp.params, fp.finite
    T = params.shape[0]
    if x.shape != (T, prob.n_var):
        raise MappingShapeError(f"q_independent must be ({T}, {prob.n_var}), got {x.shape}")
    ok = finite & np.isfinite(x).all(axis=1) & np.isfinite(params).all(axis=1)
    K = len(prob.correspondences)
    out = np.full((T, K), np.nan)
    if ok.any():
        n = int(ok.sum())
        r = np.asarray(prob.residual_fn.map(n)(x[ok].T, params[ok].T))  # (n_res, n)
        out[ok] = np.linalg.norm(r[:3 * K].T.reshape(n, K, 3), axis=2)
    return out
