"""The self-collision loss over the 21 keypoints (knowledge-infused functional grasp synthesis).

    L_self = sum_i sum_{j != i} k_ij * max(delta_ij - dis(h_i, h_j), 0)

over ordered pairs (so a symmetric pair counts twice, as in the paper's double sum), h the keypoint
positions, dis the Euclidean distance. Defaults:

pairs  (k_ij = 1, else 0) keypoints on *different* digits, at least one of them beyond the palm (not the
       wrist, thumb CMC or an MCP, whose distances the rigid palm fixes): the paper's "non-adjacent
       finger segments"; 150 unordered pairs.
delta  delta_ij = r_i + r_j, the distance at which the two keypoints' finger surfaces touch, r being
       the radius of the finger capsules at each keypoint (:func:`collision_radii`: 6.5-12.5 mm on the
       template, scaled by ``scale``). Touching fingers cost nothing, interpenetration costs linearly.

The gradient is dL/dh_i = -sum_{j} (k_ij + k_ji) [delta - dis > 0] (h_i - h_j) / dis (0 at dis = 0 and
at the kink). Everything is vectorised over leading batch dimensions (T, 21, 3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.errors import InputError

from .model import CAPSULES

_DIGIT = np.array([-1, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4])
_PALM_LEVEL = np.zeros(21, dtype=bool)
_PALM_LEVEL[[0, 1, 5, 9, 13, 17]] = True


def collision_radii(scale: float = 1.0) -> np.ndarray:
    """(21,) m: at each keypoint the largest radius of the digit capsules (not the palm's) meeting there."""
    r = np.zeros(21)
    for name, a, b, radius in CAPSULES:
        if name.startswith("palm") or a == 0:  # palm-level capsules: wrist to CMC/MCPs, between MCPs
            continue
        for k in (a, b):
            r[k] = max(r[k], radius)
    r[0] = max(c[3] for c in CAPSULES if c[1] == 0)  # the wrist has only palm capsules
    return r * float(scale)


def default_pair_weights() -> np.ndarray:
    """(21, 21) k_ij: 1 for the default pairs (module docstring), 0 elsewhere; symmetric."""
    d = _DIGIT
    k = (d[:, None] >= 0) & (d[None, :] >= 0) & (d[:, None] != d[None, :]) & \
        ~(_PALM_LEVEL[:, None] & _PALM_LEVEL[None, :])
    return k.astype(float)


def default_thresholds(scale: float = 1.0) -> np.ndarray:
    """(21, 21) delta_ij = r_i + r_j (m) with r = :func:`collision_radii`."""
    r = collision_radii(scale)
    return r[:, None] + r[None, :]


@dataclass(frozen=True)
class SelfCollisionLoss:
    """value (...,) L_self; gradient (..., 21, 3) dL/dh; n_active (...,) ordered pairs with a positive
    term; max_penetration (...,) m, the largest delta_ij - dis over active pairs (0 when none)."""

    value: np.ndarray
    gradient: np.ndarray
    n_active: np.ndarray
    max_penetration: np.ndarray


def self_collision_loss(keypoints, delta=None, weights=None, scale: float = 1.0) -> SelfCollisionLoss:
    """L_self and its gradient for (21, 3) or (..., 21, 3) keypoints (metres).

    ``delta`` (21, 21) or scalar (m) and ``weights`` (21, 21) default to :func:`default_thresholds`
    (times ``scale``) and :func:`default_pair_weights`; the diagonal is ignored.
    """
    h = np.asarray(getattr(keypoints, "positions", keypoints), dtype=float)
    if h.ndim < 2 or h.shape[-2:] != (21, 3):
        raise InputError(f"keypoints must have shape (..., 21, 3), got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise InputError("keypoints contain NaN or infinite values")
    D = default_thresholds(scale) if delta is None else np.broadcast_to(np.asarray(delta, float), (21, 21))
    K = default_pair_weights() if weights is None else np.asarray(weights, float)
    if K.shape != (21, 21) or D.shape != (21, 21):
        raise InputError(f"delta and weights must be (21, 21) (delta may be a scalar), got {D.shape}, {K.shape}")
    iu, ju = np.triu_indices(21, 1)
    kij, kji = K[iu, ju], K[ju, iu]
    keep = (kij != 0) | (kji != 0)
    iu, ju, kij, kji = iu[keep], ju[keep], kij[keep], kji[keep]
    dij, dji = D[iu, ju], D[ju, iu]

    diff = h[..., iu, :] - h[..., ju, :]  # (..., P, 3)
    dist = np.linalg.norm(diff, axis=-1)  # (..., P)
    pen_ij, pen_ji = dij - dist, dji - dist
    act_ij, act_ji = pen_ij > 0, pen_ji > 0
    value = np.sum(kij * np.where(act_ij, pen_ij, 0.0) + kji * np.where(act_ji, pen_ji, 0.0), axis=-1)
    # d/dh_i of k max(delta - |h_i - h_j|, 0) = -k (h_i - h_j) / |h_i - h_j| where active.
    coef = kij * act_ij + kji * act_ji
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dist[..., None] > 0, diff / dist[..., None], 0.0)
    g_pair = -coef[..., None] * u  # gradient w.r.t. h_i; w.r.t. h_j it is the opposite
    # Scatter-add over the pair list with an incidence matrix: +1 on h_i, -1 on h_j.
    onehot_i = np.zeros((21, len(iu)))
    onehot_i[iu, np.arange(len(iu))] = 1.0
    onehot_j = np.zeros((21, len(iu)))
    onehot_j[ju, np.arange(len(iu))] = 1.0
    grad = np.einsum("kp,...pc->...kc", onehot_i - onehot_j, g_pair)
    n_active = np.sum(((kij != 0) & act_ij).astype(int) + ((kji != 0) & act_ji).astype(int), axis=-1)
    pen = np.maximum(np.where(act_ij, pen_ij, 0.0), np.where(act_ji, pen_ji, 0.0))
    max_pen = np.max(pen, axis=-1) if pen.shape[-1] else np.zeros(h.shape[:-2])
    for a in (value, grad, n_active, max_pen):
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return SelfCollisionLoss(np.asarray(value), grad, np.asarray(n_active), np.asarray(max_pen))
