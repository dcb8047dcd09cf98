"""Hand descriptions: the short TOML file that tells the toolkit what a robot hand's frames and joints mean.

A description says which robot frame plays which of the 21 human keypoints, which joints form which finger,
where the robot's root link sits in the canonical human wrist frame, how actuators drive joints, extra joint
couplings, and named correspondence rules. It needs no code; ``docs/adding_a_hand.md`` documents every key.

Loaded by :func:`load_description` into a frozen :class:`HandDescription` (read-only arrays). A description on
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

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from hands.fileio import read_toml

from ..arrays import read_only
from ..errors import CouplingError, DescriptionError, UnknownNameError
from ..keypoints import FINGERS, KEYPOINT_NAMES, PIP_KEYPOINTS, TIP_KEYPOINTS
from ..transforms import check_pose, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from .coupling import MimicRelation

DESCRIPTION_DIR = Path(__file__).resolve().parent / "descriptions"
S_HUMAN = np.diag([1.0, -1.0, 1.0])  # mirrors the human wrist frame's radial (y) axis

TOP_KEYS = ("name", "side", "urdf", "mjcf", "builtin", "package_dirs", "vendor", "notes", "joint_mapping", "wrist",
            "keypoints", "fingers", "coupling", "actuators", "rules", "flexion", "joint_ranges")
WRIST_KEYS = ("frame", "offset", "rotation_wxyz", "rotation_matrix", "translation", "joints")
MAX_OFFSET_M = 0.3  # no keypoint is 30 cm from its frame: larger values are millimetres
MAX_TRANSLATION_M = 0.6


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
            p_root_wrist = _point_at(hand, hand.neutral_q(), self.wrist_frame, self.wrist_offset)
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

def _point_at(hand, q: np.ndarray, frame: str, offset: np.ndarray) -> np.ndarray:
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


def estimate_wrist_pose(hand, description: "HandDescription", snap_deg: float = 8.0,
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
    pt = lambda k: _point_at(hand, q, description.keypoints[k].frame, description.keypoints[k].offset)  # noqa: E731
    p_w = _point_at(hand, q, description.wrist_frame, description.wrist_offset)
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


# ---------------------------------------------------------------------------------------------- loading
def description_names() -> tuple[str, ...]:
    """Names of the descriptions shipped in hands/robot/descriptions/."""
    return tuple(sorted(p.stem for p in DESCRIPTION_DIR.glob("*.toml")))


def description_path(name: str) -> Path:
    p = DESCRIPTION_DIR / f"{name}.toml"
    if not p.is_file():
        raise UnknownNameError("hand description", name, description_names(), "hands/robot/descriptions")
    return p


def as_description(d) -> HandDescription:
    """A HandDescription from a HandDescription, a shipped name or a TOML path."""
    return d if isinstance(d, HandDescription) else load_description(d)


def load_description(path_or_name: str | Path) -> HandDescription:
    """Load a description from a TOML file, or a shipped one by name (see :func:`description_names`)."""
    p = Path(path_or_name)
    if isinstance(path_or_name, str) and p.suffix != ".toml" and "/" not in path_or_name:
        p = description_path(path_or_name)
    data = read_toml(p, DescriptionError, "hand description")  # missing, binary, huge, nested: one error
    return parse_description(data, source=p.resolve())


def parse_description(data: Mapping[str, Any], source: Path | None = None) -> HandDescription:
    """Build a HandDescription from parsed TOML data (paths resolve against ``source``'s folder)."""
    where = f"hand description {str(source) if source else '<data>'}"

    def fail(msg: str) -> DescriptionError:
        return DescriptionError(f"{where}: {msg}")

    _reject_unknown_keys(data, "top-level key", TOP_KEYS, where)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise fail("needs name = \"...\" (a non-empty string)")
    side = data.get("side", "right")
    if side not in ("right", "left"):
        raise UnknownNameError("side", side, ("right", "left"), where)
    model = _parse_model(data, source, fail)

    # [wrist]
    wrist = data.get("wrist")
    if not isinstance(wrist, Mapping) or "frame" not in wrist:
        raise fail("needs a [wrist] table with frame = \"<robot frame at the human wrist keypoint>\"")
    _reject_unknown_keys(wrist, "[wrist] key", WRIST_KEYS, where)
    wrist_frame = _str(wrist["frame"], "[wrist] frame", fail)
    wrist_offset = _vec(wrist.get("offset", [0, 0, 0]), 3, "[wrist] offset", fail, MAX_OFFSET_M)
    R = _parse_rotation(wrist, fail)
    p = None if "translation" not in wrist else _vec(wrist["translation"], 3, "[wrist] translation", fail,
                                                      MAX_TRANSLATION_M)
    wrist_joints = tuple(_str_list(wrist.get("joints", []), "[wrist] joints", fail, allow_empty=True))

    # [keypoints]
    kp_data = data.get("keypoints", {})
    if not isinstance(kp_data, Mapping):
        raise fail("[keypoints] must be a table: keypoint = \"frame\" or { frame = \"...\", offset = [x, y, z] }")
    kps: dict[str, KeypointFrame] = {}
    for k, v in kp_data.items():
        if k not in KEYPOINT_NAMES:
            raise UnknownNameError("keypoint", k, KEYPOINT_NAMES, f"{where} [keypoints]")
        if isinstance(v, str):
            kps[k] = KeypointFrame(k, v, read_only([0.0, 0.0, 0.0]))
        elif isinstance(v, Mapping):
            extra = [x for x in v if x not in ("frame", "offset")]
            if extra or "frame" not in v:
                raise fail(f"keypoint {k!r} must be {{ frame = \"...\", offset = [x, y, z] }}, got keys {list(v)}")
            kps[k] = KeypointFrame(k, _str(v["frame"], f"keypoint {k!r} frame", fail),
                                   _vec(v.get("offset", [0, 0, 0]), 3, f"keypoint {k!r} offset", fail, MAX_OFFSET_M))
        else:
            raise fail(f"keypoint {k!r} must be a frame name or {{ frame, offset }}, got {v!r}")
    if "wrist" in kps:
        w = kps["wrist"]
        if w.frame != wrist_frame or not np.allclose(w.offset, wrist_offset):
            raise fail(
                f"keypoint 'wrist' ({w.frame!r}, offset {list(w.offset)}) differs from [wrist] frame "
                f"{wrist_frame!r} (offset {list(wrist_offset)}); give it once, in [wrist]"
            )
    kps["wrist"] = KeypointFrame("wrist", wrist_frame, wrist_offset)
    kps = {k: kps[k] for k in KEYPOINT_NAMES if k in kps}

    # [fingers]
    f_data = data.get("fingers")
    if not isinstance(f_data, Mapping) or not f_data:
        raise fail("needs a [fingers] table: finger = [joint names base to tip], fingers among " + ", ".join(FINGERS))
    fingers: dict[str, tuple[str, ...]] = {}
    owner: dict[str, str] = {j: "[wrist] joints" for j in wrist_joints}
    for f, js in f_data.items():
        if f not in FINGERS:
            raise UnknownNameError("finger", f, FINGERS, f"{where} [fingers]")
        js = _str_list(js, f"finger {f!r}", fail)
        for j in js:
            if j in owner:
                raise fail(f"joint {j!r} is listed twice (finger {f!r} and {owner[j]}); a joint belongs to at most "
                           "one finger")
            owner[j] = f"finger {f!r}"
        fingers[f] = tuple(js)
    fingers = {f: fingers[f] for f in FINGERS if f in fingers}
    for f in fingers:
        need = [TIP_KEYPOINTS[f], PIP_KEYPOINTS[f]]
        miss = [k for k in need if k not in kps]
        if miss:
            raise fail(f"finger {f!r} needs keypoints {', '.join(need)} (tip and PIP role); missing {', '.join(miss)}")
    for k in kps:
        f = k.split("_")[0]
        if f in FINGERS and f not in fingers:
            raise fail(f"keypoint {k!r} belongs to finger {f!r}, which [fingers] does not list "
                       f"(listed: {', '.join(fingers)})")

    couplings = tuple(_parse_coupling(c, i, fail) for i, c in enumerate(_table_list(data, "coupling", fail)))
    seen = set()
    for c in couplings:
        if c.joint in seen:
            raise fail(f"[[coupling]] lists joint {c.joint!r} twice")
        seen.add(c.joint)
    actuators = tuple(_parse_actuator(a, i, fail) for i, a in enumerate(_table_list(data, "actuators", fail)))
    names = [a.name for a in actuators]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise fail(f"actuator name {dup[0]!r} is used twice")

    rules = {}
    r_data = data.get("rules", {})
    if not isinstance(r_data, Mapping):
        raise fail("[rules.NAME] tables hold keypoints = [...] and optional weights = [...]")
    for rname, r in r_data.items():
        rules[rname] = _parse_rule(rname, r, kps, fail, where)

    flexion, joint_ranges = _parse_joint_tables(data, fail)
    mentioned = list(wrist_joints) + [j for js in fingers.values() for j in js]
    for rel in couplings:
        mentioned += [rel.joint, rel.source]
    for a in actuators:
        mentioned += list(a.joints)
    joint_names = tuple(dict.fromkeys(mentioned))
    notes = data.get("notes", "")
    jm = data.get("joint_mapping")
    if jm is not None and not isinstance(jm, str):
        raise fail("joint_mapping is the path of a mapping TOML (relative to this file)")
    joint_mapping = None if jm is None else ((source.parent if source else Path.cwd()) / jm).resolve()
    return HandDescription(
        name=name, side=side, model=model, wrist_frame=wrist_frame, wrist_offset=wrist_offset,
        wrist_joints=wrist_joints, R_humanwrist_root=R, p_humanwrist_root=p,
        keypoints=MappingProxyType(kps), fingers=MappingProxyType(fingers), couplings=couplings,
        actuators=actuators, rules=MappingProxyType(rules), joint_names=joint_names, source=source,
        notes=str(notes), joint_mapping=joint_mapping, flexion=MappingProxyType(flexion),
        joint_ranges=MappingProxyType(joint_ranges),
    )


def _parse_joint_tables(data, fail) -> tuple[dict[str, int], dict[str, tuple[float, float]]]:
    """``[flexion]`` joint = 1 | -1 and ``[joint_ranges]`` joint = [lower, upper]."""
    flex, ranges = {}, {}
    f_data, r_data = data.get("flexion", {}), data.get("joint_ranges", {})
    if not isinstance(f_data, Mapping):
        raise fail("[flexion] must be a table: joint = 1 or -1 (the sign of the angle that closes the finger)")
    for j, v in f_data.items():
        if isinstance(v, bool) or v not in (1, -1):
            raise fail(f"[flexion] {j} = {v!r}: must be 1 (positive angles close the finger) or -1")
        flex[j] = int(v)
    if not isinstance(r_data, Mapping):
        raise fail("[joint_ranges] must be a table: joint = [lower, upper] (radians, or metres for prismatic)")
    for j, v in r_data.items():
        r = _vec(v, 2, f"[joint_ranges] {j}", fail, None)
        if not r[0] < r[1]:
            raise fail(f"[joint_ranges] {j} must be [lower, upper] with lower < upper, got {list(r)}")
        ranges[j] = (float(r[0]), float(r[1]))
    return flex, ranges


def _parse_model(data, source, fail) -> ModelRef:
    base = source.parent if source else Path.cwd()

    def path(key: str) -> Path | None:
        if key not in data:
            return None
        p = Path(_str(data[key], key, fail))
        return p if p.is_absolute() else (base / p).resolve()

    urdf, mjcf = path("urdf"), path("mjcf")
    builtin = data.get("builtin")
    if builtin is not None:
        builtin = _str(builtin, "builtin", fail)
    vendor = data.get("vendor", {})
    if not isinstance(vendor, Mapping) or any(k not in ("urdf", "mjcf") for k in vendor):
        raise fail("[vendor] holds urdf = \"...\" or mjcf = \"...\" (paths relative to a vendor directory)")
    v_urdf = vendor.get("urdf")
    v_mjcf = vendor.get("mjcf")
    if urdf is not None and mjcf is not None:
        raise fail("give one of urdf = \"...\" or mjcf = \"...\", not both")
    if sum(x is not None for x in (urdf, mjcf, builtin)) > 1:
        raise fail("give one model: urdf = \"...\", mjcf = \"...\" or builtin = \"...\"")
    # No model is fine for a description paired with a model file (load_hand(URDF, description=TOML));
    # load_hand(TOML) alone then says what is missing.
    pkg = tuple((base / _str(d, "package_dirs", fail)).resolve()
                for d in _str_list(data.get("package_dirs", []), "package_dirs", fail, allow_empty=True))
    return ModelRef(urdf=urdf, mjcf=mjcf, builtin=builtin, vendor_urdf=v_urdf, vendor_mjcf=v_mjcf, package_dirs=pkg)


def _parse_rotation(wrist, fail) -> np.ndarray | None:
    if "rotation_wxyz" in wrist and "rotation_matrix" in wrist:
        raise fail("[wrist] gives both rotation_wxyz and rotation_matrix; keep one")
    if "rotation_wxyz" in wrist:
        q = _vec(wrist["rotation_wxyz"], 4, "[wrist] rotation_wxyz", fail, None)
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-3:
            raise fail(f"[wrist] rotation_wxyz must be a unit quaternion [w, x, y, z]; its norm is {n:.6g}")
        return read_only(matrix_from_quat_wxyz(q / n))
    if "rotation_matrix" in wrist:
        try:
            M = np.array(wrist["rotation_matrix"], dtype=float)
        except (TypeError, ValueError):
            raise fail("[wrist] rotation_matrix must be 3 rows of 3 numbers") from None
        if M.shape != (3, 3) or not np.all(np.isfinite(M)):
            raise fail(f"[wrist] rotation_matrix must be 3 rows of 3 finite numbers, got shape {M.shape}")
        err = np.abs(M.T @ M - np.eye(3)).max()
        if err > 1e-3 or np.linalg.det(M) <= 0:
            raise fail(f"[wrist] rotation_matrix is not a rotation (|RᵀR − I| = {err:.3g}, det = "
                       f"{np.linalg.det(M):.3g}); rows are the human x, y, z axes in root coordinates")
        U, _, Vt = np.linalg.svd(M)
        return read_only(U @ Vt)
    return None


def _parse_coupling(c, i, fail) -> MimicRelation:
    if not isinstance(c, Mapping) or "joint" not in c or "source" not in c:
        raise fail(f"[[coupling]] #{i + 1} needs joint, source (and optional multiplier, offset), got {c!r}")
    _reject_unknown_keys(c, "[[coupling]] key", ("joint", "source", "multiplier", "offset"))
    m, o = c.get("multiplier", 1.0), c.get("offset", 0.0)
    if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (m, o)):
        raise fail(f"[[coupling]] of joint {c['joint']!r}: multiplier and offset must be finite numbers")
    r = MimicRelation(_str(c["joint"], "coupling joint", fail), _str(c["source"], "coupling source", fail),
                      float(m), float(o))
    if r.joint == r.source:
        raise fail(f"[[coupling]]: joint {r.joint!r} is coupled to itself")
    return r


def _parse_actuator(a, i, fail) -> Actuator:
    if not isinstance(a, Mapping) or "name" not in a or "joints" not in a:
        raise fail(f"[[actuators]] #{i + 1} needs name and joints (optional coefficients, range), got {a!r}")
    _reject_unknown_keys(a, "[[actuators]] key", ("name", "joints", "coefficients", "range"))
    name = _str(a["name"], "actuator name", fail)
    joints = tuple(_str_list(a["joints"], f"actuator {name!r} joints", fail))
    coef = _vec(a.get("coefficients", [1.0] * len(joints)), len(joints), f"actuator {name!r} coefficients", fail, None)
    if len(set(joints)) != len(joints):
        raise fail(f"actuator {name!r} lists a joint twice")
    rng = None
    if "range" in a:
        r = _vec(a["range"], 2, f"actuator {name!r} range", fail, None)
        if not r[0] < r[1]:
            raise fail(f"actuator {name!r} range must be [lower, upper] with lower < upper, got {list(r)}")
        rng = (float(r[0]), float(r[1]))
    return Actuator(name, joints, coef, rng)


def _parse_rule(rname, r, kps, fail, where) -> CorrespondenceRule:
    if not isinstance(r, Mapping) or "keypoints" not in r:
        raise fail(f"[rules.{rname}] needs keypoints = [...] (and optional weights = [...])")
    _reject_unknown_keys(r, f"[rules.{rname}] key", ("keypoints", "weights"))
    ks = tuple(_str_list(r["keypoints"], f"[rules.{rname}] keypoints", fail))
    for k in ks:
        if k not in KEYPOINT_NAMES:
            raise UnknownNameError("keypoint", k, KEYPOINT_NAMES, f"{where} [rules.{rname}]")
        if k not in kps:
            raise UnknownNameError("keypoint", k, list(kps), f"{where} [rules.{rname}] (described keypoints)")
    w = _vec(r.get("weights", [1.0] * len(ks)), len(ks), f"[rules.{rname}] weights", fail, None)
    if np.any(w <= 0):
        raise fail(f"[rules.{rname}] weights must be positive, got {list(w)}")
    return CorrespondenceRule(rname, ks, w)


def _table_list(data, key, fail) -> list:
    v = data.get(key, [])
    if isinstance(v, Mapping) or not isinstance(v, list):
        raise fail(f"{key} must be an array of tables: [[{key}]]")
    return v


def _reject_unknown_keys(table: Mapping, kind: str, allowed: Sequence[str], where: str = "") -> None:
    # A misspelt key would otherwise be ignored silently and its default used.
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise UnknownNameError(kind, unknown[0], allowed, where)


def _str(v, what, fail) -> str:
    if not isinstance(v, str) or not v:
        raise fail(f"{what} must be a non-empty string, got {v!r}")
    return v


def _str_list(v, what, fail, allow_empty=False) -> list[str]:
    if not isinstance(v, list) or (not v and not allow_empty) or not all(isinstance(x, str) and x for x in v):
        raise fail(f"{what} must be a {'' if allow_empty else 'non-empty '}list of names, got {v!r}")
    return list(v)


def _vec(v, n, what, fail, max_norm) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise fail(f"{what} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise fail(f"{what} must be {n} numbers, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise fail(f"{what} contains NaN or inf: {v!r}")
    if max_norm is not None and np.linalg.norm(a) > max_norm:
        raise fail(f"{what} = {v!r} is {np.linalg.norm(a):.3g} m long: descriptions are in metres (millimetres "
                   f"given?), the limit is {max_norm} m")
    return read_only(a)
