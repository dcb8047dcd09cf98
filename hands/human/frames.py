"""Frames taken from the keypoints: the canonical wrist frame and the palm frame of the joint angles.

Canonical wrist frame (the one of :mod:`hands.keypoints`, for a right hand)
    origin at the wrist keypoint;
    x = unit((p_index_mcp - p_wrist) x (p_pinky_mcp - p_wrist))  -- palmar (out of the palm);
    z = wrist -> midpoint of the index and pinky MCPs, made orthogonal to x  -- distal;
    y = z x x  -- radial (towards the index and the thumb).
It is built from the wrist, index MCP and pinky MCP only, so it is defined for every frame in which
those three are present and not collinear.

Palm frame (UniFucGrasp's construction, used by the joint angles and the hand model)
    palm centre  p_palm = mean(p_wrist, p_index_mcp, p_middle_mcp, p_ring_mcp, p_pinky_mcp), which
                 replaces the wrist where the palm normal is estimated;
    palm normal  n = (p_ring - p_palm) x (p_index - p_palm)  (p_ring, p_index: the MCPs), which points
                 out of the back of a right hand; the palmar unit normal is nu = -n / |n|;
    distal axis  d = unit of (p_middle_mcp - p_wrist) projected on the palm plane;
    radial axis  l = d x nu.
(nu, l, d) is right-handed and close to the wrist frame's (x, y, z).
"""
from __future__ import annotations

import numpy as np

from hands.errors import InputError

from ..arrays import read_only
from ._ops import NP

_W, _I, _M, _R, _P = 0, 5, 9, 13, 17  # wrist, index/middle/ring/pinky MCP


def _positions(keypoints) -> np.ndarray:
    pos = getattr(keypoints, "positions", keypoints)
    pos = np.asarray(pos, dtype=float)
    if pos.ndim not in (2, 3) or pos.shape[-2:] != (21, 3):
        raise InputError(f"keypoints must have shape (21, 3) or (T, 21, 3), got {pos.shape}")
    return pos



def wrist_frame(keypoints) -> np.ndarray:
    """T_input_wrist, (4, 4) or (T, 4, 4): the canonical wrist frame expressed in the keypoints' frame.

    ``keypoints`` is a (21, 3) / (T, 21, 3) array or a :class:`HumanKeypoints` (whose positions are
    already mirrored onto a right hand when the input was a left hand; the frame is then the one of
    the mirrored input). Raises InputError when the wrist, index MCP and pinky MCP are (nearly)
    collinear or NaN in some frame, naming the frames.
    """
    pos = _positions(keypoints)
    w, i, p = pos[..., _W, :], pos[..., _I, :], pos[..., _P, :]
    x = np.cross(i - w, p - w)
    z = 0.5 * (i + p) - w
    nx = np.linalg.norm(x, axis=-1)
    scale = np.linalg.norm(i - w, axis=-1) * np.linalg.norm(p - w, axis=-1)
    bad = ~(nx > 1e-6 * scale) | ~np.isfinite(nx)
    if np.any(bad):
        frames = np.flatnonzero(np.atleast_1d(bad))
        raise InputError(
            "cannot build the wrist frame: wrist, index_mcp and pinky_mcp are collinear or NaN in "
            f"{frames.size} frame(s) (first: {frames[:5].tolist()})")
    x = x / nx[..., None]
    z = z - np.sum(z * x, axis=-1, keepdims=True) * x
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    T = np.zeros(pos.shape[:-2] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, w
    T[..., 3, 3] = 1.0
    return read_only(T, copy=False)


def to_wrist_frame(keypoints) -> tuple[np.ndarray, np.ndarray]:
    """(p_wrist_keypoints, T_input_wrist): the keypoints in the canonical wrist frame, and the frame.

    p_wrist = R^T (p_input - t) with T_input_wrist = [R | t]; both arrays read-only.
    """
    pos = _positions(keypoints)
    T = wrist_frame(pos)
    R, t = T[..., :3, :3], T[..., :3, 3]
    local = np.einsum("...ji,...kj->...ki", R, pos - t[..., None, :])
    return read_only(local, copy=False), T


def palm_centre(ops, wrist, index_mcp, middle_mcp, ring_mcp, pinky_mcp):
    """p_palm = (p_wrist + p_index_mcp + p_middle_mcp + p_ring_mcp + p_pinky_mcp) / 5.

    UniFucGrasp replaces the wrist by the palm centre where the palm normal is estimated; the paper's
    definition of the centre is lost in its text, this is the one the project uses.
    """
    return (wrist + index_mcp + middle_mcp + ring_mcp + pinky_mcp) * 0.2


def palm_normal(ops, p_palm, p_index, p_ring):
    """UniFucGrasp's palm normal n_Palm = (p_Ring - p_Palm) x (p_Index - p_Palm), unnormalised.

    p_Index, p_Ring are the index and ring MCPs; for a right hand n points out of the back of the hand.
    """
    return ops.cross(p_ring - p_palm, p_index - p_palm)


def palm_frame(ops, wrist, index_mcp, middle_mcp, ring_mcp, pinky_mcp, p_palm=None):
    """(p_palm, nu, l, d): palm centre, palmar unit normal, radial and distal axes (module docstring).

    Written once for both back-ends (``ops`` = NP or CA). ``p_palm`` overrides the palm centre (e.g. a
    palm centre measured from a depth image).
    """
    if p_palm is None:
        p_palm = palm_centre(ops, wrist, index_mcp, middle_mcp, ring_mcp, pinky_mcp)
    nu = -ops.unit(palm_normal(ops, p_palm, index_mcp, ring_mcp))
    a = middle_mcp - wrist
    d = ops.unit(a - ops.dot(a, nu) * nu)
    l = ops.cross(d, nu)
    return p_palm, nu, l, d


def palm_frame_np(keypoints, palm_centre_override=None):
    """NumPy palm frame of (..., 21, 3) keypoints: (p_palm, nu, l, d), each (..., 3)."""
    pos = np.asarray(keypoints, dtype=float)
    pp = None if palm_centre_override is None else np.asarray(palm_centre_override, dtype=float)
    return palm_frame(NP, pos[..., _W, :], pos[..., _I, :], pos[..., _M, :], pos[..., _R, :],
                      pos[..., _P, :], pp)
