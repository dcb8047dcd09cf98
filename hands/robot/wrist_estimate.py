"""The wrist pose of a hand description that omits it, estimated from the hand's own model.

:func:`estimate_wrist_pose` applies the human wrist frame's rule (:mod:`hands.keypoints`: x palmar, y radial,
z distal) to the robot's points at its open pose; :meth:`hands.robot.description.HandDescription.bind` calls it.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from ..errors import DescriptionError
from ..keypoints import FINGERS, TIP_KEYPOINTS


def point_at(hand, q: np.ndarray, frame: str, offset: np.ndarray) -> np.ndarray:
    """The point ``offset`` (in ``frame``) of ``hand`` at ``q``, in the root frame."""
    T = hand.fk(q, [frame])[0]
    return T[:3, :3] @ offset + T[:3, 3]


def _snap_rotation(R: np.ndarray, max_deg: float) -> np.ndarray:
    """The nearest signed-permutation rotation if within ``max_deg`` of R, else R."""
    best, best_ang = R, np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            for i, (j, s) in enumerate(zip(perm, signs)):
                P[i, j] = s
            if np.linalg.det(P) < 0:
                continue
            ang = math.degrees(math.acos(np.clip((np.trace(P.T @ R) - 1) / 2, -1, 1)))
            if ang < best_ang:
                best, best_ang = P, ang
    return best if best_ang <= max_deg else R


def estimate_wrist_pose(hand, description, snap_deg: float = 8.0,
                        max_spread_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """R_humanwrist_root, p_humanwrist_root of a hand from its own model at the open pose (``neutral_q``).

    The human wrist frame's rule applied to the robot's points: the finger direction = mean over the non-thumb
    fingers of the unit direction from the finger's first joint to its last (the chain's own frames, so a tilted
    fingertip offset does not tilt the frame; a one-joint finger uses its tip) is +z; the radial direction (most
    ulnar finger's MCP → most radial non-thumb finger's MCP; reversed on a left hand, whose frame is the right
    one mirrored, so that a left hand's thumb is at −y) is +y after orthogonalising; x = y × z is palmar; the
    origin is the wrist keypoint. Vendor root frames are usually aligned with the hand, so a rotation within
    ``snap_deg`` of an axis-aligned one is returned exactly axis-aligned (fanned fingers, e.g. the Inspire's 6°,
    should not tilt the frame). Fingers whose directions differ by more than ``max_spread_deg`` from their mean
    have no common distal direction: a DescriptionError says so and asks for ``[wrist] rotation_wxyz``.
    """
    q = hand.neutral_q()
    pt = lambda k: point_at(hand, q, description.keypoints[k].frame, description.keypoints[k].offset)  # noqa: E731
    p_w = point_at(hand, q, description.wrist_frame, description.wrist_offset)
    fingers = [f for f in FINGERS[1:] if f in description.fingers]
    if len(fingers) < 2:
        raise DescriptionError(
            f"description {description.name!r}: estimating the wrist rotation needs two non-thumb fingers "
            f"(has {fingers}); give [wrist] rotation_wxyz explicitly"
        )
    base, dirs = {}, []
    for f in fingers:
        joints = description.fingers[f]
        mcp = f"{f}_mcp"
        # the finger's first joint origin stands in for a missing MCP keypoint (joint frames exist)
        base[f] = pt(mcp) if mcp in description.keypoints else hand.positions(q, [joints[0]])[0]
        if len(joints) >= 2:
            a, b = hand.positions(q, [joints[0], joints[-1]])
        else:
            a, b = base[f], pt(TIP_KEYPOINTS[f])
        dirs.append((b - a) / np.linalg.norm(b - a))
    z = np.mean(dirs, axis=0)
    z /= np.linalg.norm(z)
    spread = max(math.degrees(math.acos(np.clip(d @ z, -1.0, 1.0))) for d in dirs)
    if spread > max_spread_deg:
        raise DescriptionError(
            f"description {description.name!r}: the wrist rotation cannot be estimated: at the open pose the "
            f"fingers {', '.join(fingers)} point {spread:.0f}° apart from their mean direction (limit "
            f"{max_spread_deg:.0f}°), so they define no distal axis; give [wrist] rotation_wxyz"
        )
    sign = 1.0 if description.side == "right" else -1.0
    y = sign * (base[fingers[0]] - base[fingers[-1]])
    y = y - (y @ z) * z
    if np.linalg.norm(y) < 1e-6:
        raise DescriptionError(
            f"description {description.name!r}: the wrist rotation cannot be estimated: the MCPs of {fingers[0]} "
            f"and {fingers[-1]} are in line with the finger direction; give [wrist] rotation_wxyz"
        )
    y /= np.linalg.norm(y)
    R_root_human = _snap_rotation(np.column_stack([np.cross(y, z), y, z]), snap_deg)
    R = R_root_human.T
    return R, -R @ p_w
