"""The project's parametric human hand (MANO cannot be shipped): a kinematic tree with capsules.

Parameters (:class:`HandParams`)
    T_world_wrist  the global pose of the model's base frame, which *is* the canonical wrist frame of
                   its keypoints (:mod:`hands.human.frames`): the palm is parametrised so that the index
                   and pinky MCPs lie in the base y-z plane, their midpoint on the base z axis;
    angles         the 21 joint angles theta_H of :mod:`hands.human.angles` (radians, with limits);
    bone lengths   template length x global_scale x bone_scale, for the 20 bones of :data:`BONES`;
    palm_angles    the 7 directions of the palm rays (wrist -> MCP / thumb CMC) of :data:`PALM_ANGLE_NAMES`,
                   subject-specific like the lengths (the pinky ray's azimuth follows from the others).

Palm ray of length L, azimuth az, elevation el in the base frame (x palmar, y radial, z distal):
    p = L (sin el, cos el sin az, cos el cos az).
Index and pinky rays have el = 0; the pinky's azimuth is -asin(L_index sin az_index / L_pinky).

Each digit then follows :mod:`hands.human.digits` in the palm frame of the palm keypoints.

Template: an adult right hand, the lengths and palm directions rounded (0.5 mm, 0.1 deg) from the
medians of the two captured sequences in ../shared/data/human (MediaPipe, DexMV), averaged; the capsule
radii are half the usual widths of adult phalanges and the palm's half thickness.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from hands.errors import InputError

from ..arrays import read_only
from ._ops import CA, NP
from .angles import ABDUCTION_SIGN, ANGLE_LIMITS, FINGERS4, K2J_ANGLE_NAMES, N_ANGLES
from .digits import finger_chain, thumb_chain
from .frames import palm_frame

# (name, parent keypoint, child keypoint): each bone is the segment between two keypoints.
BONES: tuple[tuple[str, int, int], ...] = (
    ("thumb_carpal", 0, 1), ("thumb_metacarpal", 1, 2), ("thumb_proximal", 2, 3), ("thumb_distal", 3, 4),
    ("index_metacarpal", 0, 5), ("index_proximal", 5, 6), ("index_middle", 6, 7), ("index_distal", 7, 8),
    ("middle_metacarpal", 0, 9), ("middle_proximal", 9, 10), ("middle_middle", 10, 11), ("middle_distal", 11, 12),
    ("ring_metacarpal", 0, 13), ("ring_proximal", 13, 14), ("ring_middle", 14, 15), ("ring_distal", 15, 16),
    ("pinky_metacarpal", 0, 17), ("pinky_proximal", 17, 18), ("pinky_middle", 18, 19), ("pinky_distal", 19, 20),
)
BONE_NAMES: tuple[str, ...] = tuple(b[0] for b in BONES)
N_BONES = len(BONES)

_TEMPLATE_BONE_LENGTHS_MM = (
    39.0, 32.5, 31.5, 31.0,
    93.5, 31.0, 21.5, 26.5,
    94.5, 35.0, 25.0, 25.5,
    89.0, 30.5, 25.0, 25.0,
    82.5, 22.0, 21.0, 19.0,
)
TEMPLATE_BONE_LENGTHS: np.ndarray = np.array(_TEMPLATE_BONE_LENGTHS_MM) * 1e-3

PALM_ANGLE_NAMES: tuple[str, ...] = (
    "index_ray_azimuth", "middle_ray_azimuth", "middle_ray_elevation", "ring_ray_azimuth",
    "ring_ray_elevation", "thumb_cmc_ray_azimuth", "thumb_cmc_ray_elevation",
)
TEMPLATE_PALM_ANGLES: np.ndarray = np.deg2rad([20.3, 5.7, -4.3, -9.3, -3.2, 49.6, 24.9])

# (name, keypoint a, keypoint b, radius m): a capsule per bone, plus the palm between the MCPs.
CAPSULES: tuple[tuple[str, int, int, float], ...] = (
    ("thumb_carpal", 0, 1, 0.013), ("thumb_metacarpal", 1, 2, 0.0125), ("thumb_proximal", 2, 3, 0.0105),
    ("thumb_distal", 3, 4, 0.0095),
    ("index_metacarpal", 0, 5, 0.012), ("index_proximal", 5, 6, 0.0095), ("index_middle", 6, 7, 0.0085),
    ("index_distal", 7, 8, 0.0075),
    ("middle_metacarpal", 0, 9, 0.012), ("middle_proximal", 9, 10, 0.0095), ("middle_middle", 10, 11, 0.0085),
    ("middle_distal", 11, 12, 0.0075),
    ("ring_metacarpal", 0, 13, 0.012), ("ring_proximal", 13, 14, 0.009), ("ring_middle", 14, 15, 0.008),
    ("ring_distal", 15, 16, 0.0072),
    ("pinky_metacarpal", 0, 17, 0.011), ("pinky_proximal", 17, 18, 0.008), ("pinky_middle", 18, 19, 0.0072),
    ("pinky_distal", 19, 20, 0.0065),
    ("palm_index_middle", 5, 9, 0.012), ("palm_middle_ring", 9, 13, 0.012), ("palm_ring_pinky", 13, 17, 0.011),
)
CAPSULE_NAMES: tuple[str, ...] = tuple(c[0] for c in CAPSULES)


def keypoint_radii(capsule_radii=None) -> np.ndarray:
    """Per-keypoint radius (21,): the largest radius of the *finger* capsules meeting at that keypoint.

    Palm capsules count only for the wrist and the MCPs. It is the depth of a keypoint under the skin
    seen along a ray through it that is perpendicular to its bones.
    """
    radii = np.array([c[3] for c in CAPSULES]) if capsule_radii is None else np.asarray(capsule_radii, float)
    out = np.zeros(21)
    for (name, a, b, _), r in zip(CAPSULES, radii):
        for k in (a, b):
            out[k] = max(out[k], r)
    return out


def hand_keypoints_base(ops, angles, lengths, palm_angles):
    """The 21 keypoints in the base (= canonical wrist) frame, as a list, for either back-end.

    ``angles`` (21 scalars), ``lengths`` (20), ``palm_angles`` (7): sequences of back-end scalars.
    """
    th, L, pa = angles, lengths, palm_angles
    zero = pa[0] * 0.0

    def ray(length, az, el):
        return length * ops.vec(ops.sin(el), ops.cos(el) * ops.sin(az), ops.cos(el) * ops.cos(az))

    p_index = ray(L[4], pa[0], zero)
    p_pinky = ray(L[16], -ops.arcsin(L[4] * ops.sin(pa[0]) / L[16]), zero)
    p_middle = ray(L[8], pa[1], pa[2])
    p_ring = ray(L[12], pa[3], pa[4])
    p_cmc = ray(L[0], pa[5], pa[6])
    wrist = p_index * 0.0
    palm = palm_frame(ops, wrist, p_index, p_middle, p_ring, p_pinky)
    points = [wrist, p_cmc, *thumb_chain(ops, palm, p_cmc, th[0:5], L[1:4])]
    for fi, (f, p_mcp) in enumerate(zip(FINGERS4, (p_index, p_middle, p_ring, p_pinky))):
        a0, l0 = 5 + 4 * fi, 4 + 4 * fi
        chain = finger_chain(ops, palm, p_mcp, ABDUCTION_SIGN[f], th[a0], th[a0 + 1], th[a0 + 2], th[a0 + 3],
                             L[l0 + 1:l0 + 4])
        points += [p_mcp, *chain]
    return points



def _check(name: str, a, shape_tail: tuple[int, ...], allow_batch: bool) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    ok = a.shape[a.ndim - len(shape_tail):] == shape_tail and (allow_batch or a.ndim == len(shape_tail))
    if not ok:
        batch = "(..., " if allow_batch else "("
        raise InputError(f"{name} must have shape {batch}{', '.join(map(str, shape_tail))}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or infinite values")
    return read_only(a)


@dataclass(frozen=True)
class HandParams:
    """Parameters of :class:`HumanHandModel` for one frame or a batch (leading dimensions of ``angles``).

    angles (..., 21) rad in :data:`K2J_ANGLE_NAMES` order; T_world_wrist (..., 4, 4) or None (identity);
    global_scale (float) and bone_scale (20,) multiply the model's template bone lengths; palm_angles
    (7,) rad or None (the model's template). Arrays are stored read-only.
    """

    angles: np.ndarray
    T_world_wrist: np.ndarray | None = None
    global_scale: float = 1.0
    bone_scale: np.ndarray | None = None
    palm_angles: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "angles", _check("angles", self.angles, (N_ANGLES,), True))
        if self.T_world_wrist is not None:
            T = _check("T_world_wrist", self.T_world_wrist, (4, 4), True)
            R = T[..., :3, :3]
            err = np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max(initial=0.0)
            if err > 1e-6 or np.any(np.linalg.det(R) < 0):
                raise InputError(f"T_world_wrist must be a rigid transform (R^T R = I, det R = +1); "
                                 f"max |R^T R - I| = {err:.2e}")
            object.__setattr__(self, "T_world_wrist", T)
        s = float(self.global_scale)
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"global_scale must be a positive number, got {self.global_scale!r}")
        object.__setattr__(self, "global_scale", s)
        if self.bone_scale is not None:
            b = _check("bone_scale", self.bone_scale, (N_BONES,), False)
            if np.any(b <= 0):
                raise InputError("bone_scale must be positive")
            object.__setattr__(self, "bone_scale", b)
        if self.palm_angles is not None:
            object.__setattr__(self, "palm_angles", _check("palm_angles", self.palm_angles, (7,), False))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.angles.shape[:-1]


@dataclass(frozen=True)
class HumanHandModel:
    """The parametric hand: template bone lengths, palm directions, capsule radii, angle limits."""

    template_bone_lengths: np.ndarray = field(default_factory=lambda: TEMPLATE_BONE_LENGTHS.copy())
    template_palm_angles: np.ndarray = field(default_factory=lambda: TEMPLATE_PALM_ANGLES.copy())
    capsule_radii: np.ndarray = field(default_factory=lambda: np.array([c[3] for c in CAPSULES]))
    angle_limits: np.ndarray = field(default_factory=lambda: np.array(ANGLE_LIMITS))

    def __post_init__(self):
        for name, tail in (("template_bone_lengths", (N_BONES,)), ("template_palm_angles", (7,)),
                           ("capsule_radii", (len(CAPSULES),)), ("angle_limits", (N_ANGLES, 2))):
            object.__setattr__(self, name, _check(name, getattr(self, name), tail, False))
        if np.any(self.template_bone_lengths <= 0) or np.any(self.capsule_radii <= 0):
            raise InputError("template bone lengths and capsule radii must be positive")

    angle_names = K2J_ANGLE_NAMES
    bone_names = BONE_NAMES
    capsule_names = CAPSULE_NAMES

    # -- parameters ------------------------------------------------------------------------------------
    def bone_lengths(self, params: HandParams) -> np.ndarray:
        """(20,) m: template x global_scale x bone_scale."""
        b = 1.0 if params.bone_scale is None else params.bone_scale
        return read_only(self.template_bone_lengths * params.global_scale * b)

    def global_scale_of(self, bone_lengths) -> float:
        """The hand's size relative to the template: total bone length over the template's (the capsules'
        radii scale with it)."""
        return float(np.sum(bone_lengths) / np.sum(self.template_bone_lengths))

    def palm_angles(self, params: HandParams) -> np.ndarray:
        return self.template_palm_angles if params.palm_angles is None else params.palm_angles

    def within_limits(self, angles, tol: float = 0.0) -> np.ndarray:
        """Boolean (..., 21): each angle inside [low - tol, high + tol]."""
        a = np.asarray(angles, dtype=float)
        return (a >= self.angle_limits[:, 0] - tol) & (a <= self.angle_limits[:, 1] + tol)

    def params(self, angles=None, T_world_wrist=None, **kw) -> HandParams:
        """HandParams with this model's conventions; angles default to zero (flat hand)."""
        return HandParams(np.zeros(N_ANGLES) if angles is None else angles, T_world_wrist, **kw)

    # -- geometry --------------------------------------------------------------------------------------
    def keypoints_base(self, angles, bone_lengths, palm_angles) -> np.ndarray:
        """(..., 21, 3) keypoints in the base frame from raw arrays (no validation, for solvers)."""
        a = np.asarray(angles, dtype=float)
        L = np.asarray(bone_lengths, dtype=float)
        pa = np.asarray(palm_angles, dtype=float)
        pts = hand_keypoints_base(NP, [a[..., i:i + 1] for i in range(N_ANGLES)],
                                  [L[..., i:i + 1] for i in range(N_BONES)],
                                  [pa[..., i:i + 1] for i in range(7)])
        batch = np.broadcast_shapes(a.shape[:-1], L.shape[:-1], pa.shape[:-1])
        return np.stack([np.broadcast_to(p, batch + (3,)) for p in pts], axis=-2)

    def keypoints(self, params: HandParams) -> np.ndarray:
        """(..., 21, 3) read-only keypoints in the world frame (metres), MediaPipe order."""
        p = self.keypoints_base(params.angles, self.bone_lengths(params), self.palm_angles(params))
        if params.T_world_wrist is not None:
            T = params.T_world_wrist
            p = np.einsum("...ij,...kj->...ki", T[..., :3, :3], p) + T[..., None, :3, 3]
        return read_only(p)

    def capsules(self, params: HandParams, keypoints=None) -> tuple[np.ndarray, np.ndarray]:
        """(segments (..., C, 2, 3), radii (C,)): one capsule per bone plus the palm (:data:`CAPSULES`).

        Radii scale with ``global_scale`` (not with the per-bone scales). ``keypoints`` may be passed
        when already computed.
        """
        kp = self.keypoints(params) if keypoints is None else np.asarray(keypoints, dtype=float)
        a = np.array([c[1] for c in CAPSULES])
        b = np.array([c[2] for c in CAPSULES])
        seg = np.stack([kp[..., a, :], kp[..., b, :]], axis=-2)
        return read_only(seg), read_only(self.capsule_radii * params.global_scale)

    def keypoint_radii(self, global_scale: float = 1.0) -> np.ndarray:
        """(21,) per-keypoint radius (see :func:`keypoint_radii`), scaled."""
        return read_only(keypoint_radii(self.capsule_radii) * global_scale)

    # -- symbolic --------------------------------------------------------------------------------------
    @cached_property
    def casadi_keypoints(self):
        """CasADi Function (angles[21], lengths[20], palm[7]) -> keypoints[63] (base frame, x y z per
        keypoint), the same expressions as :meth:`keypoints_base`, for exact derivatives."""
        a, L, pa = ca.SX.sym("angles", N_ANGLES), ca.SX.sym("lengths", N_BONES), ca.SX.sym("palm", 7)
        pts = hand_keypoints_base(CA, [a[i] for i in range(N_ANGLES)], [L[i] for i in range(N_BONES)],
                                  [pa[i] for i in range(7)])
        return ca.Function("human_keypoints", [a, L, pa], [ca.vertcat(*pts)], ["angles", "lengths", "palm"],
                           ["keypoints"])

    def random_angles(self, rng: np.random.Generator, n: int | None = None, margin: float = 0.0) -> np.ndarray:
        """Angles (21,) or (n, 21) drawn uniformly inside the limits shrunk by ``margin`` rad per side."""
        lo, hi = self.angle_limits[:, 0] + margin, self.angle_limits[:, 1] - margin
        return rng.uniform(lo, hi, size=(N_ANGLES,) if n is None else (n, N_ANGLES))
