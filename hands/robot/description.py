"""Hand descriptions: the short TOML file that tells the toolkit what a robot hand's frames and joints mean.

A description says which robot frame plays which of the 21 human keypoints, which joints form which finger,
where the robot's root link sits in the canonical human wrist frame, how actuators drive joints, extra joint
couplings, and named correspondence rules. It needs no code; ``docs/adding_a_hand.md`` documents every key.

Read from TOML by :func:`hands.robot.description_io.load_description` into a frozen :class:`HandDescription`
(read-only arrays; this module is the data model, ``description_io`` the parsing, :mod:`hands.robot.wrist_estimate`
the wrist rotation of a description that omits it). A description on
its own is checked for everything that does not need the hand (keypoint and finger names, quaternion, units);
:meth:`HandDescription.validate` checks it against a :class:`~hands.robot.hand.Hand` (frames, joints, finger
chains), and :meth:`HandDescription.bind` fills what is derived from the hand (joint order of the actuator matrix,
default actuators, the wrist translation or rotation when omitted). Each problem raises one error that names it
and lists the valid choices.

Wrist convention. ``T_humanwrist_root`` is the pose of the robot's root link in the canonical human wrist frame
(:mod:`hands.keypoints`: x palmar, y radial, z distal, origin at the wrist keypoint), so a human wrist pose gives
the robot's root pose as T_world_root = T_world_humanwrist · T_humanwrist_root.

Mirroring (left hands). With S_h = diag(1, −1, 1) the reflection of the human frame's radial axis and R the right
hand's rotation R_humanwrist_root, the robot root frame is reflected by S_r = Rᵀ S_h R (the same plane, seen in
root coordinates). The left kinematics is FK_left(q) = S_r FK_right(q) S_r, and the left wrist pose is
T_left = S_h T_right S_r: its rotation S_h R S_r = R is unchanged and its translation is S_h t. A keypoint offset o
(in its frame) becomes S_r o. :meth:`HandDescription.mirrored` applies exactly this.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..arrays import read_only
from ..errors import CouplingError, DescriptionError, UnknownNameError
from ..keypoints import FINGERS, KEYPOINT_NAMES
from ..transforms import check_pose, quat_wxyz_from_matrix
from .coupling import MimicRelation
from .wrist_estimate import estimate_wrist_pose, point_at

S_HUMAN = np.diag([1.0, -1.0, 1.0])  # mirrors the human wrist frame's radial (y) axis


# ---------------------------------------------------------------------------------------------- parts
@dataclass(frozen=True, eq=False)
class KeypointFrame:
    """A human keypoint's robot point: the origin of ``frame`` moved by ``offset`` (metres, in that frame)."""

    keypoint: str
    frame: str
    offset: np.ndarray  # (3,), read-only


@dataclass(frozen=True, eq=False)
class Actuator:
    """An actuator: value = Σ coefficients[i] · q[joints[i]], commanded within ``range`` (lo, hi)."""

    name: str
    joints: tuple[str, ...]
    coefficients: np.ndarray  # (len(joints),), read-only
    range: tuple[float, float] | None = None  # None: derived from the joint limits when bound to a hand


@dataclass(frozen=True, eq=False)
class CorrespondenceRule:
    """A user's named rule: the human keypoints to match and their weights."""

    name: str
    keypoints: tuple[str, ...]
    weights: np.ndarray  # (len(keypoints),), read-only, positive


@dataclass(frozen=True)
class ModelRef:
    """Which model a description describes: a file (``urdf``/``mjcf``, absolute) or a built-in hand."""

    urdf: Path | None = None
    mjcf: Path | None = None
    builtin: str | None = None
    vendor_urdf: str | None = None  # relative to a vendor directory (the dex-urdf / Menagerie layout)
    vendor_mjcf: str | None = None
    package_dirs: tuple[Path, ...] = ()


# ---------------------------------------------------------------------------------------------- description
@dataclass(frozen=True, eq=False)
class HandDescription:
    """What a robot hand's frames and joints mean (see the module docstring and docs/adding_a_hand.md).

    Unbound (just loaded) the actuator matrix :attr:`C` is over :attr:`joint_names` = the joints the description
    mentions; bound to a hand (:meth:`bind`, done by ``load_hand``/``Hand.with_description``) it is over the hand's
    full joint vector, in ``hand.joint_names`` order.
    """

    name: str
    side: str
    model: ModelRef
    wrist_frame: str
    wrist_offset: np.ndarray  # (3,) in wrist_frame
    wrist_joints: tuple[str, ...]
    R_humanwrist_root: np.ndarray | None  # (3,3) read-only; None: estimated when bound
    p_humanwrist_root: np.ndarray | None  # (3,) read-only; None: derived when bound (wrist keypoint at origin)
    keypoints: Mapping[str, KeypointFrame]
    fingers: Mapping[str, tuple[str, ...]]
    couplings: tuple[MimicRelation, ...]
    actuators: tuple[Actuator, ...]
    rules: Mapping[str, CorrespondenceRule]
    joint_names: tuple[str, ...]
    source: Path | None = None
    notes: str = ""
    joint_mapping: Path | None = None  # the linear joint map q = M·θ + b of this hand (a mapping TOML)
    bound_to: str | None = None  # name of the hand it was bound to
    mirrored_from: str | None = None  # side it was mirrored from
    actuators_from: str = "description"  # "description", "model" (MJCF <actuator>) or "joints" (one per joint)
    rotation_estimated: bool = False
    # joint -> +1 / -1: the sign of q that closes (flexes) the finger; the joint's range is cut at 0 on the other
    # side when the description is attached to its hand (no finger bends backwards)
    flexion: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    # joint -> (lower, upper) rad (m for prismatic): a narrower range than the model's, applied likewise
    joint_ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: MappingProxyType({}))
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    # -------------------------------------------------------------- derived
    @property
    def keypoint_names(self) -> tuple[str, ...]:
        """Described keypoints in canonical (MediaPipe) order."""
        return tuple(k for k in KEYPOINT_NAMES if k in self.keypoints)

    @property
    def finger_names(self) -> tuple[str, ...]:
        return tuple(self.fingers)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actuators)

    @property
    def C(self) -> np.ndarray:
        """Actuator matrix (n_actuators, n_joints): actuator values u = C · q over :attr:`joint_names`."""
        if "C" not in self._cache:
            col = {j: i for i, j in enumerate(self.joint_names)}
            C = np.zeros((len(self.actuators), len(self.joint_names)))
            for r, a in enumerate(self.actuators):
                for j, c in zip(a.joints, a.coefficients):
                    C[r, col[j]] += c
            self._cache["C"] = read_only(C)
        return self._cache["C"]

    @property
    def actuator_range(self) -> np.ndarray:
        """(n_actuators, 2) lower/upper actuator values (NaN where not known before binding)."""
        return read_only([a.range if a.range is not None else (np.nan, np.nan) for a in self.actuators])

    @property
    def T_humanwrist_root(self) -> np.ndarray:
        """(4,4) pose of the robot root link in the canonical human wrist frame (read-only)."""
        if self.R_humanwrist_root is None or self.p_humanwrist_root is None:
            raise DescriptionError(
                f"description {self.name!r}: the wrist "
                f"{'rotation' if self.R_humanwrist_root is None else 'translation'}"
                " is derived from the hand; bind the description to its hand first (load_hand and "
                "Hand.with_description do)"
            )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R_humanwrist_root, self.p_humanwrist_root
        return read_only(T)

    @property
    def rotation_wxyz(self) -> np.ndarray:
        """R_humanwrist_root as a unit quaternion [w, x, y, z] (w ≥ 0)."""
        return read_only(quat_wxyz_from_matrix(self.T_humanwrist_root[:3, :3]))

    def T_world_root(self, T_world_humanwrist: np.ndarray) -> np.ndarray:
        """Robot root pose for a human wrist pose: T_world_root = T_world_humanwrist · T_humanwrist_root."""
        return check_pose(T_world_humanwrist, "T_world_humanwrist") @ self.T_humanwrist_root

    def root_reflection(self) -> np.ndarray:
        """S_r = Rᵀ S_h R: the reflection (in root coordinates) that mirrors this hand into the other side."""
        R = self.T_humanwrist_root[:3, :3]
        return read_only(R.T @ S_HUMAN @ R)

    def keypoint_frames(self, names: Sequence[str] | None = None) -> tuple[list[str], np.ndarray]:
        """Frames and offsets (k,3) of the named keypoints (default: all described, canonical order)."""
        names = self.keypoint_names if names is None else list(names)
        out_f, out_o = [], []
        for n in names:
            kp = self.keypoints.get(n)
            if kp is None:
                if n not in KEYPOINT_NAMES:
                    raise UnknownNameError("keypoint", n, KEYPOINT_NAMES)
                raise UnknownNameError("keypoint", n, self.keypoint_names, f"description {self.name!r} (described)")
            out_f.append(kp.frame)
            out_o.append(kp.offset)
        return out_f, np.array(out_o, dtype=float).reshape(-1, 3)

    def finger_of_joint(self, joint: str) -> str | None:
        for f, js in self.fingers.items():
            if joint in js:
                return f
        return None

    # -------------------------------------------------------------- against a hand
    def validate(self, hand, *, check_couplings: bool = True) -> None:
        """Check this description against ``hand``; raise one error naming the first problem found."""
        where = f"description {self.name!r} for hand {hand.name!r}"
        frames = set(hand.frame_names)
        valid_frames = [f for f in hand.frame_names if f != "universe"]

        def check_frame(frame: str, role: str) -> None:
            if frame not in frames:
                raise UnknownNameError("frame", frame, valid_frames, f"{where} ({role})")

        if self.side != hand.side:
            raise DescriptionError(f"{where}: the description is for a {self.side} hand, the hand is {hand.side}")
        # fingers first: a description for another hand (e.g. 5 fingers on a 3-finger hand) is the root cause
        # of its unknown frames too
        self._validate_fingers(hand, where)
        check_frame(self.wrist_frame, "[wrist] frame")
        for k in self.keypoint_names:
            check_frame(self.keypoints[k].frame, f"keypoint {k!r}")
        joints = set(hand.joint_names)
        for j in self.wrist_joints:
            if j not in joints:
                raise UnknownNameError("joint", j, hand.joint_names, f"{where} ([wrist] joints)")
        self._validate_keypoint_fingers(hand, where)
        for r in self.couplings:
            for name, role in ((r.joint, "joint"), (r.source, "source")):
                if name not in joints:
                    raise CouplingError(
                        f"{where}: [[coupling]] of joint {r.joint!r} names {role} {name!r}, which is not a joint "
                        f"of the hand; valid joints: {', '.join(hand.joint_names)}"
                    )
        if check_couplings and self.couplings:
            hand.coupling.with_relations(self.couplings, where)
        for key, table in (("[flexion]", self.flexion), ("[joint_ranges]", self.joint_ranges)):
            for j in table:
                if j not in joints:
                    raise UnknownNameError("joint", j, hand.joint_names, f"{where} ({key})")
        self.joint_limits(hand)  # a range outside the model's or emptied by a flexion sign
        for a in self.actuators:
            for j in a.joints:
                if j not in joints:
                    raise CouplingError(
                        f"{where}: actuator {a.name!r} drives joint {j!r}, which is not a joint of the hand; "
                        f"valid joints: {', '.join(hand.joint_names)}"
                    )

    def joint_limits(self, hand) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) over ``hand.joint_names``: the model's limits narrowed by ``[joint_ranges]`` and cut at
        0 on the extension side of each ``[flexion]`` joint. A range that leaves the model's, or that a flexion
        sign empties, is a DescriptionError naming the joint and both ranges."""
        where = f"description {self.name!r} for hand {hand.name!r}"
        lo, hi = np.array(hand.lower, float), np.array(hand.upper, float)
        for j, (a, b) in self.joint_ranges.items():
            i = hand.joint_index(j)
            if a < lo[i] - 1e-9 or b > hi[i] + 1e-9:
                raise DescriptionError(
                    f"{where}: [joint_ranges] {j} = [{a:.4g}, {b:.4g}] leaves the model's range "
                    f"[{lo[i]:.4g}, {hi[i]:.4g}]; a description can only narrow a range"
                )
            lo[i], hi[i] = max(lo[i], a), min(hi[i], b)
        for j, sgn in self.flexion.items():
            i = hand.joint_index(j)
            if sgn > 0:
                lo[i] = max(lo[i], 0.0)
            else:
                hi[i] = min(hi[i], 0.0)
            if lo[i] > hi[i]:
                raise DescriptionError(
                    f"{where}: [flexion] {j} = {sgn:+d} leaves no range: the joint's range "
                    f"[{hand.lower[i]:.4g}, {hand.upper[i]:.4g}] has no {'positive' if sgn > 0 else 'negative'} "
                    "side; check the sign (+1: positive angles close the finger)"
                )
        return lo, hi

    def _validate_fingers(self, hand, where: str) -> None:
        joints = set(hand.joint_names)
        missing = {f: [j for j in js if j not in joints] for f, js in self.fingers.items()}
        if any(missing.values()):
            present = [f for f, m in missing.items() if not m]
            bad = "; ".join(f"finger {f!r} names {', '.join(map(repr, m))}" for f, m in missing.items() if m)
            chains = hand.chains()
            raise DescriptionError(
                f"{where}: the description lists {len(self.fingers)} fingers ({', '.join(self.fingers)}) but the "
                f"hand has {len(chains)} finger chains; {bad}, not joints of the hand. Fingers whose joints exist: "
                f"{', '.join(present) or 'none'}. The hand's chains (root to tip): "
                + " | ".join(" > ".join(c) for c in chains)
            )
        for f, js in self.fingers.items():
            for a, b in zip(js, js[1:]):
                if a not in hand.joint_ancestors(b):
                    raise DescriptionError(
                        f"{where}: finger {f!r} must list its joints base to tip along one chain, but {b!r} does "
                        f"not follow {a!r} (its chain: {' > '.join(hand.joint_ancestors(b))})"
                    )

    def _validate_keypoint_fingers(self, hand, where: str) -> None:
        """A finger's keypoint must not be moved by another finger's joints (copy-paste errors)."""
        owner = {j: f for f, js in self.fingers.items() for j in js}
        for k in self.keypoint_names:
            finger = k.split("_")[0]
            if finger not in FINGERS:
                continue
            others = {owner[j] for j in hand.frame_joints(self.keypoints[k].frame) if j in owner} - {finger}
            if others:
                raise DescriptionError(
                    f"{where}: keypoint {k!r} is on frame {self.keypoints[k].frame!r}, which the joints of finger "
                    f"{sorted(others)[0]!r} move; a {finger} keypoint must sit on the {finger}'s chain"
                )

    def bind(self, hand) -> "HandDescription":
        """Validated copy tied to ``hand``: C over ``hand.joint_names``, defaults filled from the hand."""
        self.validate(hand, check_couplings=False)
        actuators, source = self.actuators, self.actuators_from
        if not actuators and hand.model_actuators:
            actuators, source = tuple(hand.model_actuators), "model"
        elif not actuators:
            actuators = tuple(
                Actuator(j, (j,), read_only([1.0])) for j in hand.independent_names
            )
            source = "joints"
        lo, hi = dict(zip(hand.joint_names, hand.lower)), dict(zip(hand.joint_names, hand.upper))
        bound_acts = []
        for a in actuators:
            rng = a.range
            if rng is None:
                # interval arithmetic over the joint limits: the reachable actuator values
                rng = (
                    float(sum(min(c * lo[j], c * hi[j]) for j, c in zip(a.joints, a.coefficients))),
                    float(sum(max(c * lo[j], c * hi[j]) for j, c in zip(a.joints, a.coefficients))),
                )
            bound_acts.append(replace(a, range=rng))
        R, rot_est = self.R_humanwrist_root, self.rotation_estimated
        if R is None:
            R, _ = estimate_wrist_pose(hand, self)
            R, rot_est = read_only(R), True
        p = self.p_humanwrist_root
        if p is None:
            p_root_wrist = point_at(hand, hand.neutral_q(), self.wrist_frame, self.wrist_offset)
            p = read_only(-R @ p_root_wrist)
        return replace(
            self, actuators=tuple(bound_acts), joint_names=tuple(hand.joint_names), bound_to=hand.name,
            R_humanwrist_root=R, p_humanwrist_root=p, actuators_from=source, rotation_estimated=rot_est,
            _cache={},
        )

    # -------------------------------------------------------------- mirroring
    def mirrored(self, rename: Mapping[str, str] | None = None) -> "HandDescription":
        """The other side's description: T_left = S_h T_right S_r, offsets o -> S_r o (module docstring).

        ``rename`` maps this side's frame/joint names to the other side's (e.g. the built-in SVH's
        ``right_hand_*`` -> ``left_hand_*``); names not in it stay. Mirroring twice gives the original back.
        """
        if self.R_humanwrist_root is None:
            raise DescriptionError(
                f"description {self.name!r}: mirroring needs the wrist rotation; give [wrist] rotation_wxyz or "
                "bind the description to its hand first"
            )
        R = np.asarray(self.R_humanwrist_root)
        S_r = R.T @ S_HUMAN @ R
        rn = (lambda n: rename.get(n, n)) if rename else (lambda n: n)
        kps = {
            k: KeypointFrame(k, rn(v.frame), read_only(S_r @ v.offset)) for k, v in self.keypoints.items()
        }
        p = None if self.p_humanwrist_root is None else read_only(S_HUMAN @ self.p_humanwrist_root)
        side = "left" if self.side == "right" else "right"
        return replace(
            self,
            side=side,
            wrist_frame=rn(self.wrist_frame),
            wrist_offset=read_only(S_r @ self.wrist_offset),
            wrist_joints=tuple(map(rn, self.wrist_joints)),
            R_humanwrist_root=read_only(S_HUMAN @ R @ S_r),
            p_humanwrist_root=p,
            keypoints=MappingProxyType(kps),
            fingers=MappingProxyType({f: tuple(map(rn, js)) for f, js in self.fingers.items()}),
            couplings=tuple(MimicRelation(rn(c.joint), rn(c.source), c.multiplier, c.offset) for c in self.couplings),
            actuators=tuple(replace(a, joints=tuple(map(rn, a.joints))) for a in self.actuators),
            joint_names=tuple(map(rn, self.joint_names)),
            # FK_left(q) = S_r FK_right(q) S_r with the same q: flexion signs and ranges carry over unchanged
            flexion=MappingProxyType({rn(j): s for j, s in self.flexion.items()}),
            joint_ranges=MappingProxyType({rn(j): r for j, r in self.joint_ranges.items()}),
            mirrored_from=None if self.mirrored_from == side else self.side,
            bound_to=None,
            _cache={},
        )

    def summary(self) -> dict:
        """Plain-data summary (for ``retarget hands --json``)."""
        return {
            "name": self.name,
            "side": self.side,
            "fingers": {f: list(js) for f, js in self.fingers.items()},
            "wrist_joints": list(self.wrist_joints),
            "actuators": [
                {"name": a.name, "joints": list(a.joints), "coefficients": [float(c) for c in a.coefficients],
                 "range": None if a.range is None else [float(a.range[0]), float(a.range[1])]}
                for a in self.actuators
            ],
            "keypoints": {k: {"frame": v.frame, "offset": [float(x) for x in v.offset]}
                          for k, v in self.keypoints.items()},
            "rules": {r.name: list(r.keypoints) for r in self.rules.values()},
            "flexion": dict(self.flexion),
            "joint_ranges": {j: list(r) for j, r in self.joint_ranges.items()},
        }


# ---------------------------------------------------------------------------------------------- formulas
