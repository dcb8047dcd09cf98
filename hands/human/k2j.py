"""K2J: the human joint-angle vector theta_H from 21 keypoints (UniFucGrasp's construction).

The palm centre replaces the wrist where the palm normal is estimated, n = (p_ring - p_palm) x
(p_index - p_palm) (:mod:`hands.human.frames`); per finger the MCP vector projected on the palm plane
gives the abduction and the angles between successive bone vectors give the flexions. Every angle,
with its sign and zero, is documented in :mod:`hands.human.angles` (:data:`K2J_ANGLE_NAMES`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.errors import InputError, UnknownNameError

from ._ops import NP
from .angles import ABDUCTION_SIGN, ANGLE_INDEX, FINGERS4, K2J_ANGLE_NAMES
from .digits import direction_frame, thumb_frames
from .frames import palm_frame_np

__all__ = ["JointAngles", "k2j", "K2J_ANGLE_NAMES"]


@dataclass(frozen=True)
class JointAngles:
    """theta_H: ``angles`` (..., 21) rad, read-only, named by ``names`` (= K2J_ANGLE_NAMES).

    ``planarity_residual`` (..., 5) m: per digit, the part of the distal bones that leaves the digit's
    flexion plane (the keypoints' deviation from what the angles can express; 0 for the model's own
    keypoints).
    """

    names: tuple[str, ...]
    angles: np.ndarray
    planarity_residual: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.angles[..., ANGLE_INDEX[name]]
        except KeyError:
            raise UnknownNameError("joint angle", name, self.names) from None

    def as_dict(self) -> dict[str, np.ndarray]:
        return {n: self.angles[..., i] for i, n in enumerate(self.names)}

    def degrees(self) -> np.ndarray:
        return np.rad2deg(self.angles)


def _azimuth_elevation(q, f, s, n, fold_azimuth: bool):
    """(az, el) of vector q in base frame (f, s, n): q ~ cos el (cos az f + sin az s) + sin el n.

    With ``fold_azimuth`` the azimuth is kept in (-90, 90] deg and the elevation takes the whole circle,
    so a bone bent past 90 deg (e.g. a hyperflexed MCP) keeps a small abduction instead of flipping it.
    """
    cf, cs = NP.dot(q, f), NP.dot(q, s)
    if fold_azimuth:
        sgn = np.where(cf < 0, -1.0, 1.0)
        az = np.arctan2(cs * sgn, cf * sgn)
    else:
        az = np.arctan2(cs, cf)
    h = np.cos(az) * f + np.sin(az) * s
    el = np.arctan2(NP.dot(q, n), NP.dot(q, h))
    return az, el


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _out_of_plane(q, normal):
    return np.abs(NP.dot(q, normal))


def k2j(keypoints, palm_centre=None) -> JointAngles:
    """theta_H (..., 21) from keypoints (..., 21, 3) in any rigid frame (or a HumanKeypoints).

    ``palm_centre`` (..., 3) overrides the palm centre (e.g. the one measured by
    :func:`hands.human.backproject_keypoints`); by default it is the centroid of the wrist and the four
    MCPs, the definition under which K2J inverts :class:`HumanHandModel` exactly.
    """
    pos = np.asarray(getattr(keypoints, "positions", keypoints), dtype=float)
    if pos.ndim < 2 or pos.shape[-2:] != (21, 3):
        raise InputError(f"keypoints must have shape (..., 21, 3), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise InputError("keypoints contain NaN or infinite values; K2J needs all 21 keypoints")
    palm = palm_frame_np(pos, palm_centre)
    _, nu, l, d = palm
    out = np.zeros(pos.shape[:-2] + (len(K2J_ANGLE_NAMES),))
    planar = np.zeros(pos.shape[:-2] + (5,))

    # Thumb: metacarpal spherical in (d, l, nu); proximal phalanx spherical in the metacarpal frame.
    cmc, mcp, ip, tip = (pos[..., k, :] for k in (1, 2, 3, 4))
    q0, q1, q2 = mcp - cmc, ip - mcp, tip - ip
    az0, el0 = _azimuth_elevation(q0, d, l, nu, fold_azimuth=False)
    cmc_abd, cmc_flex = el0, -az0
    (u0, g0, k0), _ = thumb_frames(NP, palm, cmc_abd, cmc_flex, 0.0 * el0, 0.0 * el0)
    mcp_flex, mcp_abd = _azimuth_elevation(q1, u0, g0, k0, fold_azimuth=False)
    (_, _, _), (u1, g1, k1) = thumb_frames(NP, palm, cmc_abd, cmc_flex, mcp_abd, mcp_flex)
    ip_flex = np.arctan2(NP.dot(q2, g1), NP.dot(q2, u1))
    out[..., 0:5] = np.concatenate([cmc_abd, cmc_flex, mcp_abd, mcp_flex, ip_flex], axis=-1)
    planar[..., 0] = _out_of_plane(q2, k1)[..., 0]

    for fi, f in enumerate(FINGERS4):
        k_mcp = 5 + 4 * fi
        p_mcp, p_pip, p_dip, p_tip = (pos[..., k_mcp + j, :] for j in range(4))
        q1, q2, q3 = p_pip - p_mcp, p_dip - p_pip, p_tip - p_dip
        az, el = _azimuth_elevation(q1, d, l, nu, fold_azimuth=True)
        u1, _, kf = direction_frame(NP, d, l, nu, az, el)
        phi2 = np.arctan2(NP.dot(q2, kf), NP.dot(q2, u1))
        phi3 = np.arctan2(NP.dot(q3, kf), NP.dot(q3, u1))
        side = np.cross(kf, u1)  # normal of the finger's flexion plane
        out[..., k_mcp:k_mcp + 4] = np.concatenate(
            [ABDUCTION_SIGN[f] * az, el, _wrap(phi2), _wrap(phi3 - phi2)], axis=-1)
        planar[..., 1 + fi] = np.maximum(_out_of_plane(q2, side), _out_of_plane(q3, side))[..., 0]
    out.setflags(write=False)
    planar.setflags(write=False)
    return JointAngles(K2J_ANGLE_NAMES, out, planar)
