"""A human power grasp on a cylindrical tool handle, made from the project's parametric human hand model: the
demo's grasp when no captured data is at hand.

The hand closes its fingers (a fraction ``closure`` of each flexion range); the handle's axis runs along the
palm's radial direction (little-finger MCP → index MCP); seen along it, the handle is the largest circle inside
the hand's outline that keeps every finger and palm keypoint's capsule surface outside it, so the hand touches it
at three or more places and nothing is inside it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay

from hands.human.model import keypoint_radii
from hands.human.poses import closed_hand  # noqa: F401  (re-exported: the grasp the handle is fitted to)

from ..errors import RetargetError
from .grasps import GraspInput

FINGER_KEYPOINTS = (6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20)  # PIP, DIP, tip of index..little
PALM_KEYPOINTS = (0, 5, 9, 13, 17)


def largest_empty_circle(p2: np.ndarray, r: np.ndarray, step: float = 0.0005) -> tuple[np.ndarray, float]:
    """Centre (2,) inside the convex hull of the 2-D points ``p2`` and radius of the largest circle that keeps
    every point's disc (radius ``r``) outside it (a grid search at ``step`` m: deterministic, no local optima)."""
    lo, hi = p2.min(0), p2.max(0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step))
    c = np.column_stack([gx.ravel(), gy.ravel()])
    c = c[Delaunay(p2).find_simplex(c) >= 0]
    clear = (np.linalg.norm(c[:, None] - p2[None], axis=2) - r[None]).min(1)
    i = int(np.argmax(clear))
    return c[i], float(clear[i])


def handle_for(keypoints: np.ndarray) -> tuple[float, np.ndarray]:
    """(radius m, T_world_object (4,4)) of the handle in the grasp (object frame: cylinder axis = z)."""
    k = np.asarray(keypoints, float)
    axis = k[5] - k[17]
    axis /= np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    B = np.column_stack([u, v])  # plane ⟂ axis
    idx = list(FINGER_KEYPOINTS + PALM_KEYPOINTS)
    c2, radius = largest_empty_circle(k[idx] @ B, keypoint_radii()[idx])
    if not radius > 0.005:
        raise RetargetError(f"the closed hand leaves no room for a handle (radius {radius * 1e3:.1f} mm): "
                            "open it (a smaller closure)")
    T = np.eye(4)
    T[:3, :3] = np.column_stack([u, v, axis])
    T[:3, 3] = B @ c2 + axis * float(np.mean(k[[5, 9, 13, 17]] @ axis))
    return radius, T


def handle_grasp(out_dir, closure: float = 0.6, length: float = 0.14, name: str = "handle"):
    """A GraspInput of the model's power grasp on a handle; writes the handle mesh to ``out_dir/<name>.obj``."""
    import trimesh  # deferred: trimesh

    k = closed_hand(closure)
    radius, T = handle_for(k)
    path = Path(out_dir) / f"{name}.obj"
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.cylinder(radius=radius, height=length, sections=40).export(path)
    gravity = -np.cross(T[:3, 2], [1.0, 0.0, 0.0])  # handle horizontal, the palm's normal (x) horizontal too
    n = np.linalg.norm(gravity)
    g = tuple(float(x) for x in (gravity / n if n > 1e-6 else np.array([0.0, 0.0, -1.0])))
    return GraspInput(f"{name}/power", k, str(path), T, "m", "tool handle", "hold", g)
