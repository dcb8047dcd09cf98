"""Keypoint correspondence rules: which human keypoints a robot hand is asked to match.

The knowledge-infused functional grasp synthesis study compares three rules on the Schunk SVH:
- **A** (fingertips & wrist): the wrist and every fingertip;
- **B** (full chain): A plus the PIP joint of every finger;
- **C** (optimised): A plus the PIP joint of the thumb, index and middle finger only.
Hands with fewer than five fingers use the fingers they have. The thumb has no PIP; the keypoint that plays that
role is ``thumb_pip`` (default ``thumb_mcp``, the thumb's second joint along its chain, as dex-retargeting
uses; ``thumb_ip`` is the other sensible choice). User rules come from the hand description's ``[rules.NAME]``
tables or are built with :func:`custom_rule`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from hands.keypoints import FINGERS, KEYPOINT_INDEX, KEYPOINT_NAMES, PIP_KEYPOINTS, TIP_KEYPOINTS

from ..errors import RetargetError

BUILTIN_RULES = ("A", "B", "C")
PRIMARY_FINGERS = ("thumb", "index", "middle")


class RuleError(RetargetError):
    """A rule that names keypoints the hand lacks, or an unknown rule."""


@dataclass(frozen=True)
class Rule:
    """An ordered set of human keypoints with weights."""

    name: str
    keypoints: tuple[str, ...]
    weights: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.keypoints) != len(self.weights):
            raise RuleError(f"rule {self.name!r}: {len(self.keypoints)} keypoints but {len(self.weights)} weights")
        if not self.keypoints:
            raise RuleError(f"rule {self.name!r} has no keypoints")
        for k in self.keypoints:
            if k not in KEYPOINT_INDEX:
                raise RuleError(f"rule {self.name!r}: unknown keypoint {k!r}; valid keypoints: {', '.join(KEYPOINT_NAMES)}")
        if len(set(self.keypoints)) != len(self.keypoints):
            raise RuleError(f"rule {self.name!r} names a keypoint twice: {self.keypoints}")
        if any(not np.isfinite(w) or w <= 0 for w in self.weights):
            raise RuleError(f"rule {self.name!r}: weights must be finite and > 0, got {self.weights}")

    @property
    def human_indices(self) -> tuple[int, ...]:
        return tuple(KEYPOINT_INDEX[k] for k in self.keypoints)


def builtin_rule(
    name: str,
    fingers: Sequence[str],
    *,
    thumb_pip: str = PIP_KEYPOINTS["thumb"],
    tip_weight: float = 1.0,
    pip_weight: float = 1.0,
    wrist_weight: float = 1.0,
) -> Rule:
    """Rule A, B or C for a hand with the given fingers (subset of thumb, index, middle, ring, pinky)."""
    key = name.upper() if isinstance(name, str) else name
    if key not in BUILTIN_RULES:
        raise RuleError(f"unknown rule {name!r}; valid rules: {', '.join(BUILTIN_RULES)} or a user rule")
    bad = [f for f in fingers if f not in FINGERS]
    if bad:
        raise RuleError(f"unknown finger(s) {bad}; valid fingers: {', '.join(FINGERS)}")
    if thumb_pip not in ("thumb_cmc", "thumb_mcp", "thumb_ip"):
        raise RuleError(f"thumb_pip must be one of thumb_cmc, thumb_mcp, thumb_ip, got {thumb_pip!r}")
    ordered = [f for f in FINGERS if f in fingers]
    kps, ws = ["wrist"], [wrist_weight]
    for f in ordered:
        kps.append(TIP_KEYPOINTS[f])
        ws.append(tip_weight)
    pip_fingers = ordered if key == "B" else [f for f in ordered if f in PRIMARY_FINGERS] if key == "C" else []
    for f in pip_fingers:
        kps.append(thumb_pip if f == "thumb" else PIP_KEYPOINTS[f])
        ws.append(pip_weight)
    return Rule(key, tuple(kps), tuple(ws))


def custom_rule(name: str, keypoints: Sequence[str], weights: Sequence[float] | None = None) -> Rule:
    weights = [1.0] * len(keypoints) if weights is None else list(weights)
    return Rule(name, tuple(keypoints), tuple(float(w) for w in weights))


@dataclass(frozen=True)
class Correspondence:
    """One matched pair: human keypoint ``human_index`` ↔ point ``offset`` (m) in robot frame ``frame``."""

    keypoint: str
    human_index: int
    frame: str
    offset: tuple[float, float, float]
    weight: float


def resolve_rule(
    rule: str | Rule,
    keypoint_frames: Mapping[str, tuple[str, Sequence[float]]],
    fingers: Sequence[str],
    *,
    user_rules: Mapping[str, Rule] | None = None,
    thumb_pip: str = PIP_KEYPOINTS["thumb"],
    hand_name: str = "hand",
    omit: Sequence[str] = (),
) -> tuple[Rule, tuple[Correspondence, ...]]:
    """The rule's correspondences on a hand whose description maps keypoints to (frame, offset).

    ``omit``: keypoints left out of the built-in rules A/B/C (not of user rules, which say exactly what they
    want): the morphology check drops the thumb's PIP role where the robot thumb's base is not where a human's
    is (:mod:`retarget.mapping.morphology`)."""
    user_rules = dict(user_rules or {})
    if isinstance(rule, Rule):
        r = rule
    elif isinstance(rule, str) and rule.upper() in BUILTIN_RULES:
        r = builtin_rule(rule, fingers, thumb_pip=thumb_pip)
        if omit:
            keep = [i for i, k in enumerate(r.keypoints) if k not in omit]
            r = Rule(r.name, tuple(r.keypoints[i] for i in keep), tuple(r.weights[i] for i in keep))
    elif isinstance(rule, str) and rule in user_rules:
        r = user_rules[rule]
    else:
        valid = list(BUILTIN_RULES) + sorted(user_rules)
        raise RuleError(f"unknown rule {rule!r} for {hand_name}; valid rules: {', '.join(valid)}")
    missing = [k for k in r.keypoints if k not in keypoint_frames]
    if missing:
        raise RuleError(
            f"rule {r.name!r} needs keypoint(s) {missing} that {hand_name}'s description does not map; "
            f"it maps: {', '.join(k for k in KEYPOINT_NAMES if k in keypoint_frames)}"
        )
    out = []
    for k, w in zip(r.keypoints, r.weights):
        frame, offset = keypoint_frames[k]
        out.append(Correspondence(k, KEYPOINT_INDEX[k], frame, tuple(float(v) for v in offset), float(w)))
    return r, tuple(out)
