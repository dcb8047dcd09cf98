"""Triangle meshes of a hand's Coal collision primitives (box, cylinder, capsule, sphere), in their own frame.

One tessellation for every user: the mapping samples palm surfaces from the coarse one, the validation samples the
hand's geometry (contacts, penetration) from the fine one.
"""
from __future__ import annotations

import numpy as np
import trimesh

# resolution: (cylinder sections, capsule count per axis, icosphere subdivisions)
TESSELLATIONS = {"coarse": (24, 12, 2), "fine": (32, 24, 3)}


def primitive_mesh(geom, resolution: str = "coarse") -> trimesh.Trimesh | None:
    """The trimesh of a Coal primitive in its own frame (the axis of a capsule / cylinder is z); None for a mesh
    or convex geometry (the caller has its vertices). ``resolution`` is a key of :data:`TESSELLATIONS`."""
    sections, count, subdivisions = TESSELLATIONS[resolution]
    kind = type(geom).__name__
    if kind == "Box":
        return trimesh.creation.box(extents=2 * np.asarray(geom.halfSide, float))
    if kind == "Cylinder":
        return trimesh.creation.cylinder(radius=float(geom.radius), height=2 * float(geom.halfLength),
                                         sections=sections)
    if kind == "Capsule":
        return trimesh.creation.capsule(height=2 * float(geom.halfLength), radius=float(geom.radius),
                                        count=[count, count])
    if kind == "Sphere":
        return trimesh.creation.icosphere(subdivisions=subdivisions, radius=float(geom.radius))
    return None
