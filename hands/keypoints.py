"""Names and orders of the 21 human hand keypoints, shared by the human and robot sides.

Canonical order is MediaPipe / OpenPose: 0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP, PIP, DIP,
tip; 9-12 middle; 13-16 ring; 17-20 pinky.

The canonical (right-hand) wrist frame, used everywhere a "human wrist frame" is meant:
origin at the wrist keypoint; x = unit((p_index_mcp - p_wrist) x (p_pinky_mcp - p_wrist)), which points
out of the palm (palmar side) for a right hand; z = the direction from the wrist to the midpoint of the
index and pinky MCPs, made orthogonal to x (distal, along the fingers); y = z x x (radial, towards the
index and thumb). Left hands are mirrored onto the right-hand model before this frame is taken.
"""
from __future__ import annotations

from .errors import UnknownNameError

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")

KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)
KEYPOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

# Keypoint indices of each finger, from its base to its tip.
FINGER_KEYPOINTS: dict[str, tuple[int, ...]] = {
    "thumb": (1, 2, 3, 4),
    "index": (5, 6, 7, 8),
    "middle": (9, 10, 11, 12),
    "ring": (13, 14, 15, 16),
    "pinky": (17, 18, 19, 20),
}
TIP_KEYPOINTS: dict[str, str] = {f: f"{f}_tip" for f in FINGERS}
# The keypoint that plays the PIP role of each finger in correspondence rules B and C. The thumb's
# default is its MCP (2): by position along the chain it is the thumb's second joint, as the PIP is the
# other fingers' (dex-retargeting makes the same choice). Rules take an override (e.g. "thumb_ip").
PIP_KEYPOINTS: dict[str, str] = {
    "thumb": "thumb_mcp", "index": "index_pip", "middle": "middle_pip", "ring": "ring_pip", "pinky": "pinky_pip",
}


def keypoint_index(name: str) -> int:
    """Index of a keypoint name in the canonical order; raises UnknownNameError listing the names."""
    try:
        return KEYPOINT_INDEX[name]
    except KeyError:
        raise UnknownNameError("keypoint", name, KEYPOINT_NAMES) from None
