"""Validation of rigid transforms: the one check every layer calls with its own error class.

``hands`` (robot poses), ``transfer`` (object poses) and ``retarget`` (MuJoCo scenes) each raise their own
package's exception; the rules of what a rigid transform is live here once.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InputError

ROTATION_TOLERANCE = 1e-5  # max |RᵀR − I|: float32 round trips pass, an estimated (unprojected) rotation does not


def check_transform(
    T,
    name: str = "T",
    *,
    error: type[Exception] = InputError,
    allow_3x4: bool = True,
    tol: float = ROTATION_TOLERANCE,
    max_translation_m: float | None = None,
) -> np.ndarray:
    """T as a new (4,4) float array after checking that it is a rigid transform, else ``error(message)``.

    Accepts (4,4) and, with ``allow_3x4``, (3,4) [R | t]. Checks: finite; rotation block R with
    max |RᵀR − I| ≤ ``tol`` and det R > 0 (a proper rotation, no reflection); last row [0, 0, 0, 1];
    with ``max_translation_m``, |t|∞ ≤ that bound (a translation in millimetres where metres are meant).
    """
    T = np.array(T, dtype=float)
    shapes = "(4,4) homogeneous transform" + (" or (3,4) [R | t]" if allow_3x4 else "")
    if allow_3x4 and T.shape == (3, 4):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
    if T.shape != (4, 4):
        raise error(f"{name} must be a {shapes}, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise error(f"{name} contains NaN or inf")
    R = T[:3, :3]
    dev = float(np.abs(R.T @ R - np.eye(3)).max())
    if dev > tol or np.linalg.det(R) <= 0:
        raise error(
            f"{name}: the rotation block is not a proper rotation (RᵀR = I within {tol:g}, det R = +1; "
            f"max |RᵀR − I| = {dev:.3g}, det R = {np.linalg.det(R):.4g})"
        )
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-12:
        raise error(f"{name}: the last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    if max_translation_m is not None and np.abs(T[:3, 3]).max() > max_translation_m:
        raise error(
            f"{name}: translation {T[:3, 3].tolist()} is more than {max_translation_m:g} m from the origin: "
            "millimetres instead of metres?"
        )
    return T


def quat_wxyz_from_matrix(R) -> np.ndarray:
    """Unit quaternion [w, x, y, z] (w ≥ 0) of a rotation matrix (3,3)."""
    x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def matrix_from_quat_wxyz(q_wxyz) -> np.ndarray:
    """The rotation matrix (3,3) of a quaternion [w, x, y, z] (normalised first)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def check_pose(T, name: str = "T_world_wrist") -> np.ndarray | None:
    """None, or T checked as a (4,4) rigid transform (a hand's pose: InputError, tolerance 1e-6, no (3,4))."""
    if T is None:
        return None
    return check_transform(T, name, error=InputError, allow_3x4=False, tol=1e-6)
