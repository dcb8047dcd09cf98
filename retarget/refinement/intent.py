"""Contact intent: which robot links should touch the object, and why.

Three sources, one result (:class:`ContactIntent`, inspectable, overridable with :meth:`ContactIntent.override`,
stored with every refined grasp):

* the human capture (:func:`intent_from_capture`): the human keypoints within ``tolerance`` of the object's
  surface, mapped to robot links through the hand description's keypoint ↔ frame map (a keypoint's frame is
  resolved to the link carrying collision geometry on the same rigid body);
* a contact map (:func:`intent_from_contact_map`): per-keypoint contact values in [0, 1] (the transfer stage's
  output), thresholded;
* a grasp type (:func:`intent_for_grasp_type`): all fingertips + palm for a power grasp, thumb + index + middle
  tips for a precision grasp.

Opposition rule (capture and contact map): a set without the thumb tip, or with fewer than two digits, cannot be
force-closed by a hand whose only opposing digit is the thumb, so the thumb tip (and the index tip) are added and
listed in ``added`` with that reason. Captures are never exact (the DexMV thumb stays 55 mm from the bottle while
the fingers touch it): the rule keeps the human's touching fingers and supplies the opposition the capture lost.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from hands.keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES

from .errors import RefinementInputError

PALM = "palm"  # the pseudo-keypoint of the palm (the description's wrist frame's rigid body)
TIPS = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")
GRASP_TYPES: dict[str, tuple[str, ...]] = {
    "power": TIPS + (PALM,),
    "precision": ("thumb_tip", "index_tip", "middle_tip"),
}
SOURCES = ("capture", "contact_map", "grasp_type", "given")
DEFAULT_CAPTURE_TOLERANCE = 0.02  # m: DexMV's touching tips are within ~15 mm of the bottle (tracking error)
# Human parts that stand for a contact patch of the robot: tips, the last phalanges and the palm (MCP row).
CONTACT_KEYPOINTS = tuple(n for n in KEYPOINT_NAMES if n.endswith(("_tip", "_dip", "_ip", "_pip")))
PALM_KEYPOINTS = ("wrist", "index_mcp", "middle_mcp", "ring_mcp", "pinky_mcp")


@dataclass(frozen=True)
class ContactIntent:
    """The intended contacts of one grasp: ``keypoints`` (human names, or "palm") and the robot ``links`` they map
    to (same order); ``source`` one of SOURCES; ``distances_m`` the capture's keypoint-to-surface distance of each
    (NaN when not from a capture); ``added`` keypoints the opposition rule added; ``grasp_type`` when known."""

    keypoints: tuple[str, ...]
    links: tuple[str, ...]
    source: str
    distances_m: tuple[float, ...] = ()
    added: tuple[str, ...] = ()
    grasp_type: str | None = None
    note: str = ""

    def __post_init__(self) -> None:
        if len(self.keypoints) != len(self.links):
            raise RefinementInputError(f"ContactIntent: {len(self.keypoints)} keypoints but {len(self.links)} links")
        if self.source not in SOURCES:
            raise RefinementInputError(f"ContactIntent.source {self.source!r} unknown; valid: {', '.join(SOURCES)}")
        if not self.distances_m:
            object.__setattr__(self, "distances_m", tuple(float("nan") for _ in self.keypoints))

    @property
    def unique_links(self) -> tuple[str, ...]:
        """The links in order of first mention, each once (two keypoints on one link are one contact)."""
        return tuple(dict.fromkeys(self.links))

    def override(self, hand, add: Sequence[str] = (), remove: Sequence[str] = ()) -> "ContactIntent":
        """A copy with keypoints (or "palm") added and removed; source becomes "given"."""
        keep = [k for k in self.keypoints if k not in set(remove)]
        extra = [k for k in add if k not in keep]
        kps, links = _resolve(hand, keep + extra)
        dist = dict(zip(self.keypoints, self.distances_m))
        return replace(self, keypoints=kps, links=links, source="given",
                       distances_m=tuple(dist.get(k, float("nan")) for k in kps), note="overridden")

    def to_dict(self) -> dict:
        return {"keypoints": list(self.keypoints), "links": list(self.links), "source": self.source,
                "distances_mm": [None if not np.isfinite(d) else round(1000 * d, 2) for d in self.distances_m],
                "added": list(self.added), "grasp_type": self.grasp_type, "note": self.note}


def contact_link(hand, frame: str) -> str:
    """The link with collision geometry on the rigid body of ``frame`` (a tip frame resolves to its distal link)."""
    model = hand.model
    fid = hand.frame_id(frame)
    joint = model.frames[fid].parentJoint
    for g in hand.collision_model.geometryObjects:
        f = model.frames[g.parentFrame]
        if f.parentJoint == joint:
            return f.name
    raise RefinementInputError(
        f"frame {frame!r} of hand {hand.name!r} is on a body without collision geometry: it cannot make contact"
    )


def _resolve(hand, keypoints: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(keypoints, links) for the keypoints the hand describes; unknown names raise, undescribed ones drop
    (a four-finger hand has no pinky)."""
    d = hand.description
    if d is None:
        raise RefinementInputError(f"hand {hand.name!r} has no description: contact intent needs its keypoint map")
    out_k, out_l = [], []
    for k in keypoints:
        if k == PALM:
            out_k.append(k)
            out_l.append(contact_link(hand, d.wrist_frame))
            continue
        if k not in KEYPOINT_INDEX:
            raise RefinementInputError(f"unknown contact keypoint {k!r}; valid: palm, {', '.join(KEYPOINT_NAMES)}")
        if k not in d.keypoint_names:
            continue
        frame = d.keypoints[k].frame
        out_k.append(k)
        out_l.append(contact_link(hand, frame))
    return tuple(out_k), tuple(out_l)


def intent_for_grasp_type(hand, grasp_type: str = "power") -> ContactIntent:
    """The default intent of a grasp type: GRASP_TYPES[grasp_type] on this hand."""
    if grasp_type not in GRASP_TYPES:
        raise RefinementInputError(f"unknown grasp type {grasp_type!r}; valid: {', '.join(GRASP_TYPES)}")
    kps, links = _resolve(hand, GRASP_TYPES[grasp_type])
    return ContactIntent(kps, links, "grasp_type", grasp_type=grasp_type)


def _with_opposition(hand, chosen: list[str]) -> tuple[list[str], list[str]]:
    """Add the thumb tip (and the index tip) when the set lacks them: the opposition rule of the module doc."""
    digits = {k.split("_")[0] for k in chosen if k != PALM}
    added = []
    if "thumb" not in digits:
        added.append("thumb_tip")
    if len(digits | {"thumb"}) < 2:
        added.append("index_tip")
    return chosen + added, added


def intent_from_capture(
    hand, keypoints_world, obj, T_world_object=None, tolerance: float = DEFAULT_CAPTURE_TOLERANCE,
) -> ContactIntent:
    """Contacts where the human capture touches: keypoints (21,3) world, ``obj`` a ToolObject at ``T_world_object``.

    A finger keypoint (tip, DIP/IP, PIP) within ``tolerance`` of the surface (inside counts: the capture
    penetrates) is a contact of its robot link; the palm when any of the wrist/MCP row is. The opposition rule
    (module doc) completes the set."""
    kp = np.asarray(keypoints_world, float)
    if kp.shape != (21, 3) or not np.all(np.isfinite(kp)):
        raise RefinementInputError(f"capture keypoints must be a finite (21, 3) array in metres, got {kp.shape}")
    sd = np.asarray(obj.signed_distance(kp, T_world_object), float)
    chosen = [n for n in CONTACT_KEYPOINTS if sd[KEYPOINT_INDEX[n]] <= tolerance]
    if any(sd[KEYPOINT_INDEX[n]] <= tolerance for n in PALM_KEYPOINTS):
        chosen.append(PALM)
    chosen, added = _with_opposition(hand, chosen)
    kps, links = _resolve(hand, chosen)
    dist = tuple(float(np.min(sd[[KEYPOINT_INDEX[n] for n in PALM_KEYPOINTS]])) if k == PALM
                 else float(sd[KEYPOINT_INDEX[k]]) for k in kps)
    return ContactIntent(kps, links, "capture", dist, tuple(a for a in added if a in kps),
                         note=f"keypoints within {tolerance * 1000:.0f} mm of the surface")


def intent_from_contact_map(hand, contact: Mapping[str, float] | Sequence[float], threshold: float = 0.5) -> ContactIntent:
    """Contacts from per-keypoint contact values in [0, 1]: a mapping {keypoint or "palm": value} or a (21,)
    sequence in keypoint order; values ≥ ``threshold`` are contacts (opposition rule applied)."""
    if not isinstance(contact, Mapping):
        v = np.asarray(contact, float)
        if v.shape != (21,):
            raise RefinementInputError(f"a contact map sequence must have 21 values (keypoint order), got {v.shape}")
        contact = dict(zip(KEYPOINT_NAMES, v))
    chosen = []
    for k, val in contact.items():
        if not (np.isfinite(val) and 0.0 <= val <= 1.0):
            raise RefinementInputError(f"contact map value of {k!r} must be in [0, 1], got {val!r}")
        if val >= threshold:
            chosen.append(PALM if k in PALM_KEYPOINTS else k)
    chosen = list(dict.fromkeys(chosen))
    chosen, added = _with_opposition(hand, chosen)
    kps, links = _resolve(hand, chosen)
    return ContactIntent(kps, links, "contact_map", added=tuple(a for a in added if a in kps),
                         note=f"contact values >= {threshold}")
