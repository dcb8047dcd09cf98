"""Left robot hands: the human keypoints a left hand is asked to match.

Human keypoints reach the mapping in the right-hand form (:mod:`hands.human.keypoints_io` mirrors a left human
hand with its ``mirror`` reflection). A left robot hand is the mirror image of a right one (its description's
wrist pose T_left = S_h T_right S_r, :mod:`hands.robot.description`), so it is matched to a left human hand:

- the user's own left keypoints when the input was a left hand (its ``mirror`` undone: results are in the
  user's frame, where an object pose given with them also is);
- otherwise the right hand reflected as the loader reflects left hands (x -> -x in the keypoints' frame: results
  are in that reflected frame). A reflection about a coordinate plane is exact in floating point; one about
  each frame's own wrist plane is not, and the rounding alone made a warm-started free-wrist sequence take other
  local minima (LEAP: 83 % instead of 88 % converged).

Either way the left hand's canonical wrist frame is T_wh_left = M T_wh S_h (x palmar, y ulnar, z distal), and
T_world_root = T_wh_left · T_humanwrist_root gives every keypoint of the left robot the mirror image of the
right robot's at the same q, so a left hand converges exactly as its right twin does.
"""
from __future__ import annotations

import numpy as np

from ..errors import RetargetError

S_HUMAN = np.diag([1.0, -1.0, 1.0])
# wrist_frame() of mirrored keypoints is [-Mx, My, Mz]; the left frame [Mx, -My, Mz] is it turned by pi about z
RZ_PI = np.diag([-1.0, -1.0, 1.0, 1.0])


def left_keypoints(k: np.ndarray, input_mirror: np.ndarray | None = None) -> np.ndarray:
    """(T,21,3) left-hand keypoints from right-form ones: ``input_mirror`` (3,3) undone, else reflected by the
    loader's own mirror (x -> -x in the keypoints' frame). Frames with NaN stay NaN."""
    from hands.human.keypoints_io import MIRROR  # deferred: casadi, scipy, tqdm

    M = np.asarray(MIRROR if input_mirror is None else input_mirror, float)
    if M.shape != (3, 3) or abs(abs(np.linalg.det(M)) - 1) > 1e-9:
        raise RetargetError(f"input_mirror must be a (3,3) reflection, got shape {M.shape}")
    if np.linalg.det(M) > 0:
        raise RetargetError("input_mirror is a rotation (det +1), not a reflection: the input was a right hand")
    return np.asarray(k, float) @ M.T  # a reflection is its own inverse


def left_wrist_frames(T_wh_of_left_keypoints: np.ndarray) -> np.ndarray:
    """The left hand's canonical wrist frames (x palmar, y ulnar, z distal) from ``wrist_frame`` of its
    keypoints (which assumes a right hand and comes out turned by pi about z)."""
    return np.asarray(T_wh_of_left_keypoints) @ RZ_PI
