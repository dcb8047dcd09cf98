"""Interaction maps of a hand pose on an object: per object point, contact likelihood O_c, hand part O_p, direction O_d.

On a sampled point cloud of the object's surface (area-weighted, with outward normals), for the hand's capsules
(:data:`hands.human.model.CAPSULES`, on the 21 keypoints):

    d_j(x)  = ‖x − c_j(x)‖ − r_j            distance from x to capsule j's surface (c_j the closest axis point);
    O_p(x)  = argmin_j d_j(x)                 the hand part nearest x (index into CAPSULE_NAMES);
    O_c(x)  = exp(−(max(d, 0) / σ)²)          contact likelihood, 1 where the hand touches or penetrates,
                                              ½ at d ≈ 0.83 σ (σ = 5 mm);
    O_d(x)  = (c(x) − x) / ‖c(x) − x‖         unit direction from the object point to the touching part's axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from hands.arrays import read_only
from hands.human.model import CAPSULE_NAMES, CAPSULES, HumanHandModel

from .errors import TransferError

SIGMA = 0.005  # m
CONTACT_LIKELIHOOD = 0.5  # O_c above this counts as contact



@dataclass(frozen=True)
class InteractionMap:
    """points (N,3), normals (N,3) of the object cloud; O_c (N,), O_p (N,) int, O_d (N,3); part_names."""

    points: np.ndarray
    normals: np.ndarray
    O_c: np.ndarray
    O_p: np.ndarray
    O_d: np.ndarray
    part_names: tuple[str, ...] = CAPSULE_NAMES

    def __post_init__(self):
        for n, dt in (("points", float), ("normals", float), ("O_c", float), ("O_p", np.int64), ("O_d", float)):
            object.__setattr__(self, n, read_only(getattr(self, n), dt))

    @property
    def contact_mask(self) -> np.ndarray:
        return self.O_c > CONTACT_LIKELIHOOD

    def to_arrays(self, prefix: str = "contact_") -> dict[str, np.ndarray]:
        return {f"{prefix}points": self.points, f"{prefix}normals": self.normals, f"{prefix}O_c": self.O_c,
                f"{prefix}O_p": self.O_p, f"{prefix}O_d": self.O_d}


def capsule_distances(points, keypoints, radii) -> tuple[np.ndarray, np.ndarray]:
    """(d (N,C) distance to each capsule surface, closest axis points (N,C,3))."""
    P = np.asarray(points, float)
    kp = np.asarray(keypoints, float)
    a = kp[[c[1] for c in CAPSULES]]
    b = kp[[c[2] for c in CAPSULES]]
    ab = b - a
    u = np.clip(np.einsum("ncx,cx->nc", P[:, None] - a[None], ab) / np.maximum(np.sum(ab * ab, 1), 1e-18), 0, 1)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(P[:, None] - closest, axis=-1) - np.asarray(radii)[None], closest


def object_cloud(obj, n: int = 2048, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(points (n,3), outward normals (n,3)): area-weighted surface samples of a ToolObject."""
    pts, face = trimesh.sample.sample_surface(obj.mesh, int(n), seed=seed)
    return np.asarray(pts, float), np.asarray(obj.mesh.face_normals[face], float)


def interaction_map(keypoints, obj=None, *, points=None, normals=None, model: HumanHandModel | None = None,
                    n_points: int = 2048, seed: int = 0, sigma: float = SIGMA) -> InteractionMap:
    """The maps of the module docstring for hand ``keypoints`` (21,3) in the object's frame, on ``obj``'s sampled
    cloud (or the given ``points``/``normals``)."""
    kp = np.asarray(keypoints, float)
    if kp.shape != (21, 3) or not np.all(np.isfinite(kp)):
        raise TransferError(f"keypoints must be 21 finite points (21, 3) in the object's frame, got {kp.shape}")
    if points is None:
        if obj is None:
            raise TransferError("interaction_map needs an object or a point cloud (points=)")
        points, normals = object_cloud(obj, n_points, seed)
    points = np.asarray(points, float)
    normals = np.zeros_like(points) if normals is None else np.asarray(normals, float)
    model = HumanHandModel() if model is None else model
    d, closest = capsule_distances(points, kp, model.capsule_radii)
    part = np.argmin(d, axis=1)
    dm = d[np.arange(len(points)), part]
    c = closest[np.arange(len(points)), part]
    v = c - points
    O_d = v / np.maximum(np.linalg.norm(v, axis=1), 1e-12)[:, None]
    O_c = np.exp(-(np.maximum(dm, 0.0) / sigma) ** 2)
    return InteractionMap(points, normals, O_c, part, O_d)
