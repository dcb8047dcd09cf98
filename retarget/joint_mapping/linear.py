"""The linear joint-space map: human angles θ_H (K2J) -> robot joints, batched and vectorised.

    q_ind = clip(M · θ_H + b, q_lower, q_upper)          (independent joints, clipped to their limits)
    q     = A · q_ind + b_c                              (every joint, through the hand's coupling)

Only the independent joints are clipped: coupled joints follow them exactly (as in the keypoint mapping), so
the result always satisfies the coupling. How often clipping happens is part of the result.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from hands.arrays import read_only
from hands.human.k2j import k2j

from .errors import MappingShapeError
from .matrix import ANGLE_NAMES, N_ANGLES, JointMapping, load_mapping

MAX_ANGLE_RAD = 2 * math.pi  # larger human angles are degrees


@dataclass(frozen=True)
class LinearMapResult:
    """The linear map of T frames; arrays read-only."""

    joint_names: tuple[str, ...]
    independent_names: tuple[str, ...]
    theta: np.ndarray  # (T, 21) rad, the human angles that were mapped
    q_independent: np.ndarray  # (T, m) rad, clipped to the independent joints' limits
    q: np.ndarray  # (T, n) rad, all joints (hand.joint_names order)
    clipped: np.ndarray  # (T, m) bool: M·θ + b was outside the joint's limits and was clipped
    seconds: float  # wall time of the map (K2J included when mapped from keypoints)

    def __post_init__(self) -> None:
        for name in ("theta", "q_independent", "q", "clipped"):
            a = getattr(self, name)
            # θ may be the caller's own array: freeze a copy, never the caller's
            object.__setattr__(self, name, read_only(a, None))

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def clip_fraction(self) -> float:
        """Fraction of (frame, independent joint) entries that were clipped."""
        return float(self.clipped.mean()) if self.clipped.size else 0.0

    @property
    def frames_clipped_fraction(self) -> float:
        """Fraction of frames with at least one clipped joint."""
        return float(self.clipped.any(axis=1).mean()) if len(self) else 0.0

    def per_joint_clip_fraction(self) -> dict[str, float]:
        return {j: float(f) for j, f in zip(self.independent_names, self.clipped.mean(axis=0))}


def check_angles(theta) -> np.ndarray:
    """θ_H as a (T, 21) float array; one clear error for the wrong shape, NaN or degrees."""
    th = np.asarray(getattr(theta, "angles", theta), dtype=float)
    if th.ndim == 1:
        th = th[None]
    if th.ndim != 2 or th.shape[1] != N_ANGLES:
        raise MappingShapeError(
            f"human angles must have shape (21,) or (T, 21) (K2J angles {', '.join(ANGLE_NAMES)}), "
            f"got {np.shape(theta)}"
        )
    if not th.size:
        return th
    # two reductions without temporaries: NaN propagates through min/max, so this also finds NaN/inf
    lo, hi = float(th.min()), float(th.max())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        bad = np.flatnonzero(~np.isfinite(th).all(axis=1))
        raise MappingShapeError(f"human angles contain NaN or inf in {bad.size} frame(s) (first: {bad[:5].tolist()})")
    if max(-lo, hi) > MAX_ANGLE_RAD:
        k = int(np.argmax(np.abs(th).max(axis=0)))
        raise MappingShapeError(
            f"human angle {ANGLE_NAMES[k]} reaches {np.abs(th[:, k]).max():.4g}: angles must be radians (degrees "
            "given? multiply by π/180)"
        )
    return th


class LinearMap:
    """The linear map of one hand. Build once (``mapping``: a JointMapping, a TOML path, a shipped name or None
    for the hand's default), then map any number of frames."""

    def __init__(self, hand, mapping: JointMapping | str | None = None):
        self.hand = hand
        self.mapping = load_mapping(mapping, hand)
        self.mapping.check_hand(hand)
        # contiguous transposed copies: θ (T,21) @ Mᵀ (21,m) is one BLAS call
        self._Mt = np.ascontiguousarray(self.mapping.M.T)
        self._b = np.array(self.mapping.b)
        self._At = np.ascontiguousarray(np.asarray(hand.coupling.A, float).T)
        self._bc = np.array(hand.coupling.b, float)
        self.lower_independent = np.asarray(hand.lower_independent, float)
        self.upper_independent = np.asarray(hand.upper_independent, float)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.hand.joint_names)

    @property
    def independent_names(self) -> tuple[str, ...]:
        return tuple(self.hand.independent_names)

    def apply(self, theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The kernel, unchecked: clip(θ Mᵀ + b) for (T, 21) float64 θ -> (T, m) independent joints (writable)."""
        q = np.matmul(theta, self._Mt, out=out)
        q += self._b
        return np.clip(q, self.lower_independent, self.upper_independent, out=q)

    def expand(self, q_independent: np.ndarray) -> np.ndarray:
        """All joints q = A q_ind + b_c, (T, m) -> (T, n)."""
        q = q_independent @ self._At
        q += self._bc
        return q

    def map_angles(self, theta) -> LinearMapResult:
        """Map human angles (21,) or (T, 21) rad (or a K2J JointAngles) to robot joints, with clip flags."""
        tic = time.perf_counter()
        th = check_angles(theta)
        raw = th @ self._Mt
        raw += self._b
        clipped = (raw < self.lower_independent) | (raw > self.upper_independent)
        q_ind = np.clip(raw, self.lower_independent, self.upper_independent, out=raw)
        q = self.expand(q_ind)
        return LinearMapResult(self.joint_names, self.independent_names, th, q_ind, q, clipped,
                               time.perf_counter() - tic)

    def map_keypoints(self, keypoints, palm_centre=None) -> LinearMapResult:
        """K2J then the map: keypoints (21, 3) or (T, 21, 3) in metres, any rigid frame."""
        tic = time.perf_counter()
        k = np.asarray(getattr(keypoints, "positions", keypoints), dtype=float)
        theta = k2j(k if k.ndim == 3 else k[None], palm_centre).angles
        res = self.map_angles(theta)
        return LinearMapResult(res.joint_names, res.independent_names, res.theta, res.q_independent, res.q,
                               res.clipped, time.perf_counter() - tic)
