"""Reading plain files the CLI takes: poses (.npy, .npz[:KEY], .txt, .json)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import RetargetError


def load_pose_file(spec: str) -> np.ndarray:
    """One pose (4,4) or per-frame poses (T,4,4) from a file; (3,4) / (T,3,4) [R | t] are completed.

    ``spec`` is a path, optionally ``path.npz:KEY``; an .npz with one array needs no key.
    """
    path, _, key = spec.partition(":") if spec.count(":") == 1 and not Path(spec).exists() else (spec, "", "")
    p = Path(path)
    if not p.is_file():
        raise RetargetError(f"pose file not found: {p}")
    if p.suffix == ".npz":
        with np.load(p) as z:
            keys = list(z.keys())
            if not key:
                if len(keys) != 1:
                    raise RetargetError(f"{p} holds several arrays {keys}: name one as {p}:KEY")
                key = keys[0]
            if key not in keys:
                raise RetargetError(f"{p} has no array {key!r}; arrays: {', '.join(keys)}")
            a = np.asarray(z[key], float)
    elif p.suffix == ".npy":
        a = np.load(p).astype(float)
    elif p.suffix == ".json":
        a = np.asarray(json.loads(p.read_text()), float)
    else:
        a = np.loadtxt(p, dtype=float)
    if a.shape[-2:] == (3, 4):
        bottom = np.broadcast_to(np.array([0, 0, 0, 1.0]), a.shape[:-2] + (1, 4))
        a = np.concatenate([a, bottom], axis=-2)
    if a.shape[-2:] != (4, 4) or a.ndim not in (2, 3):
        raise RetargetError(f"{p}: a pose must be (4,4) or (3,4), or one per frame (T,4,4)/(T,3,4); got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise RetargetError(f"{p}: poses contain NaN or inf")
    return orthonormalise_poses(a, str(p))


MAX_ROTATION_DEVIATION = 0.05


def orthonormalise_poses(a: np.ndarray, what: str = "poses") -> np.ndarray:
    """Poses with their rotation blocks projected onto SO(3) (nearest rotation, by SVD).

    Estimated poses (e.g. DexMV's bottle poses, |RᵀR − I| up to 7e-3) are slightly off; beyond
    MAX_ROTATION_DEVIATION the block is not a rotation at all and this raises instead of guessing.
    """
    a = np.array(a, dtype=float)
    R = a[..., :3, :3]
    err = float(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max())
    if err > MAX_ROTATION_DEVIATION or np.any(np.linalg.det(R) <= 0):
        raise RetargetError(f"{what}: rotation blocks are not rotations (max |RᵀR − I| = {err:.2g}, or det ≤ 0)")
    U, _, Vt = np.linalg.svd(R)
    a[..., :3, :3] = U @ Vt
    return a
