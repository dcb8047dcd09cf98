"""The mapping-rule study's metrics (knowledge-infused functional grasp synthesis, section on mapping rules).

- Mapping penetration depth: per grasp, the maximum penetration depth of the robot hand's collision geometry
  into the tool's collision hull (its convex hull here), measured by :func:`retarget.validation.penetration`;
  the paper reports its average over grasps ("average maximum penetration", mm).
- Convergence rate: the fraction of grasps whose mapping converged (solver test AND mean keypoint error within
  the problem's tolerance, :class:`retarget.mapping.result.MappingResult`).
"""
from __future__ import annotations

import numpy as np


def hull_object(obj):
    """The convex hull of a ToolObject, as a ToolObject (the collision hull of the paper's metric)."""
    from transfer.objects import object_from_mesh  # deferred: trimesh, casadi, scipy

    return object_from_mesh(obj.mesh.convex_hull, name=f"{obj.name}_hull")


def max_hull_penetration(hand, q, T_world_wrist, hull, T_world_object, voxel: float = 0.004) -> float:
    """Maximum penetration depth (m, >= 0) of the hand at full joints q into ``hull`` (exact, not sphere-based)."""
    from ..validation.penetration import penetration  # deferred: trimesh, pinocchio, scipy

    return float(penetration(hand, q, T_world_wrist, hull, T_world_object, voxel=voxel).max_depth_m)


def sequence_hull_penetration(hand, seq, hull, T_world_object, voxel: float = 0.004) -> np.ndarray:
    """(T,) maximum hull penetration (m) of each finite frame of a SequenceResult (NaN where the pose is not);
    ``T_world_object`` (T,4,4)."""
    out = np.full(len(seq), np.nan)
    for t in range(len(seq)):
        if np.isfinite(seq.q[t]).all():
            out[t] = max_hull_penetration(hand, seq.q[t], seq.T_world_wrist[t], hull, T_world_object[t], voxel)
    return out
