"""Poses of the human hand model that need no capture: a closed hand and a closing motion (demo, tests, benches)."""
from __future__ import annotations

import numpy as np

from .angles import K2J_ANGLE_NAMES
from .model import HandParams, HumanHandModel


def _flexion_angles(closure: float, thumb_closure: float) -> tuple[np.ndarray, np.ndarray]:
    """(open, closed) angle vectors: open = every angle at 0 (clipped to its range), closed = every flexion at
    ``closure`` (the thumb's at ``thumb_closure``) of its range."""
    lo, hi = HumanHandModel().angle_limits.T
    open_pose = np.clip(np.zeros(len(K2J_ANGLE_NAMES)), lo, hi)
    closed = open_pose.copy()
    for i, name in enumerate(K2J_ANGLE_NAMES):
        if "flexion" in name:
            f = thumb_closure if name.startswith("thumb") else closure
            closed[i] = lo[i] + f * (hi[i] - lo[i])
    return open_pose, closed


def closed_hand(closure: float = 0.6, thumb_closure: float = 0.5) -> np.ndarray:
    """(21,3) keypoints (m, canonical wrist frame) of the model with every flexion at that fraction of its range."""
    return np.asarray(HumanHandModel().keypoints(HandParams(_flexion_angles(closure, thumb_closure)[1])))


def closing_motion(frames: int, closure: float = 0.6, thumb_closure: float = 0.5) -> np.ndarray:
    """(T,21,3) keypoints of the model closing from an open hand into :func:`closed_hand` (cosine schedule)."""
    open_pose, closed = _flexion_angles(closure, thumb_closure)
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, frames))
    return np.asarray(HumanHandModel().keypoints(HandParams(open_pose + s[:, None] * (closed - open_pose))))
