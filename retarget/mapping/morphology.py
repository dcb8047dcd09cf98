"""Is a robot hand shaped like a human one where the mapping needs it? The thumb decides the wrist.

A fixed wrist puts the robot's root where the human wrist frame says (T_humanwrist_root), so the robot thumb can
only reach the human thumb's keypoints if its base is on the radial side of the palm, as a human's is. Hands
whose thumb sits on the palm's centre line (a centre-thumb gripper, a three-way symmetric claw) or whose open
thumb points back at the wrist cannot: the frames' mean error stays at 30–45 mm whatever q does. For them
:func:`assess` chooses the free wrist (the mapping also rotates and moves the root) and leaves only the wrist
and the fingertips in rules B/C (rule A): the robot fingers' bases then stand elsewhere relative to the thumb
than a human's MCP row does (on the claw, behind the palm's centre), and matching the middles of the fingers
pulls the whole hand sideways (the claw: 79 % of the MediaPipe frames within the per-keypoint limit with the
PIPs, 96 % without), while the tips, the contacts of a grasp, still match.

The test, on the open pose (``hand.neutral_q()``) in the human wrist frame of the hand's own side: with r the
radial coordinate (y for a right hand, −y for a left one) of the finger bases (MCP keypoints, else first joints),
the thumb's base must be radial of the midpoint of the index and most ulnar finger by at least
``THUMB_RADIAL_MIN`` of their half-spread, or its tip must lie radial of the index base. (Whether the open thumb
points back at the wrist, its tip's distal coordinate below its base's, is reported but decides nothing: the
Allegro's does and it maps well with a fixed wrist.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.human import HumanHandModel
from hands.keypoints import FINGERS, KEYPOINT_INDEX, TIP_KEYPOINTS

THUMB_RADIAL_MIN = 0.5
PALM_EXCESS_MAX = 0.015  # m: a described wrist point this much proximal of the proportional one is flagged


@dataclass(frozen=True)
class Morphology:
    """What :func:`assess` found: the wrist the mapping needs, why, and the keypoints dropped from rules B/C."""

    wrist: str  # "fixed" or "free"
    reason: str
    omit: tuple[str, ...] = ()
    thumb_radial: float | None = None  # the thumb base's radial position, in half-spreads from the palm's middle
    thumb_points_back: bool = False

    def info(self) -> dict:
        out = {"wrist_auto": self.wrist, "wrist_reason": self.reason}
        if self.omit:
            out["omitted_keypoints"] = list(self.omit)
        return out


def assess(hand) -> Morphology:
    """The wrist mode a hand's thumb allows (see the module docstring); needs ``hand.description``."""
    d = hand.description
    if "thumb" not in d.fingers:
        return Morphology("fixed", "no thumb: the fingers alone fix nothing the wrist cannot match")
    others = [f for f in FINGERS[1:] if f in d.fingers]
    if len(others) < 2:
        return Morphology("free", "fewer than two non-thumb fingers: no palm width to place a fixed wrist by")
    q = hand.neutral_q()
    T = np.asarray(d.T_humanwrist_root, float)
    sign = 1.0 if d.side == "right" else -1.0

    def point(name: str | None, joint: str | None = None) -> np.ndarray:
        if name is not None and name in d.keypoints:
            p = hand.keypoints(q, [name])[0]
        else:
            p = hand.positions(q, [joint])[0]
        p = T[:3, :3] @ p + T[:3, 3]
        return np.array([p[0], sign * p[1], p[2]])  # x palmar, radial, z distal

    base = {f: point(f"{f}_mcp", d.fingers[f][0]) for f in others}
    r_index, r_ulnar = base[others[0]][1], base[others[-1]][1]
    half = 0.5 * (r_index - r_ulnar)
    if half <= 1e-6:
        return Morphology("free", f"the {others[0]} base is not radial of the {others[-1]} base: the palm's "
                                  "sides are not a human's, a fixed wrist cannot match")
    mid = 0.5 * (r_index + r_ulnar)
    thumb_base = point("thumb_cmc", d.fingers["thumb"][0])
    thumb_tip = point(TIP_KEYPOINTS["thumb"])
    radial = float((thumb_base[1] - mid) / half)
    back = bool(thumb_tip[2] < thumb_base[2])
    # every keypoint but the wrist and the tips: see the module docstring
    omit = tuple(k for k in d.keypoints if k != "wrist" and k not in TIP_KEYPOINTS.values())
    if radial < THUMB_RADIAL_MIN and thumb_tip[1] < r_index:
        return Morphology(
            "free", f"the thumb's base is {radial:+.2f} half-palms from the palm's middle (a human's is radial, "
                    f"≥ {THUMB_RADIAL_MIN}) and its tip is not radial of the {others[0]}: only a free wrist can "
                    "bring it to the human thumb; the wrist and the fingertips are matched", omit, radial, back)
    return Morphology("fixed", "the thumb stands radially, as a human's: a fixed wrist can match", (), radial, back)


def palm_excess(hand) -> float | None:
    """How far (m) the described wrist keypoint is proximal of where a human hand with this robot's middle finger
    would have its wrist, along the wrist-to-middle-MCP line at the open pose: the robot's wrist-to-MCP distance
    minus its MCP-to-tip length × the human template's wrist-to-MCP / MCP-to-tip ratio. Positive: the palm (as
    described) is longer than a human's; above ``PALM_EXCESS_MAX`` every human grasp leaves the robot's wrist
    keypoint that far from the human's (the Inspire's flange, 137 mm below its MCPs, read 52 mm off on every frame
    of a hammer grasp), so the description's ``[wrist] offset`` should move the point distally. None when the
    hand has no middle finger (index as a stand-in) with an MCP keypoint and a tip."""
    d = hand.description
    finger = next((f for f in ("middle", "index") if f"{f}_mcp" in d.keypoints and TIP_KEYPOINTS[f] in d.keypoints),
                  None)
    if finger is None:
        return None
    q = hand.neutral_q()
    w, mcp, tip = hand.keypoints(q, ["wrist", f"{finger}_mcp", TIP_KEYPOINTS[finger]])
    human = HumanHandModel()
    k = np.asarray(human.keypoints(human.params()))
    i_mcp, i_tip = KEYPOINT_INDEX[f"{finger}_mcp"], KEYPOINT_INDEX[TIP_KEYPOINTS[finger]]
    ratio = np.linalg.norm(k[i_mcp] - k[0]) / np.linalg.norm(k[i_tip] - k[i_mcp])
    return float(np.linalg.norm(mcp - w) - ratio * np.linalg.norm(tip - mcp))
