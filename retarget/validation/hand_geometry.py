"""The hand's collision geometry as point samples and inside tests, for contacts and penetration.

Each Coal collision object of ``Hand.collision_model`` (box, sphere, capsule, cylinder, convex or BVH mesh) is
turned once into a triangle mesh in its own frame, surface samples at a stated spacing (area-weighted, seeded,
cached in the geometry frame), and an inside test: analytic for the primitives, the generalized winding number
(w > ½) for meshes, so open vendor meshes still have an inside. Poses come from ``Hand.collision_poses``.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np
import trimesh

from hands.robot.meshes import primitive_mesh

from .errors import ValidationInputError

DEFAULT_SAMPLE_SPACING = 0.002  # m between surface samples (about; area / spacing² samples per geometry)
MAX_SAMPLES_PER_GEOMETRY = 6000


@dataclass(frozen=True, eq=False)
class GeometryShape:
    """One collision object in its own frame: mesh, surface samples, analytic parameters."""

    index: int
    name: str
    link: str
    kind: str  # "box" | "sphere" | "capsule" | "cylinder" | "mesh"
    params: dict
    mesh: object = field(repr=False)  # trimesh.Trimesh, geometry frame
    samples: np.ndarray = field(repr=False)  # (S, 3) geometry frame
    radius: float  # bounding-sphere radius about the geometry origin, m

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test (N,) for points (N,3) in the geometry frame."""
        if self.kind == "box":
            return np.all(np.abs(p) <= self.params["half_extents"], axis=1)
        if self.kind == "sphere":
            return np.einsum("ij,ij->i", p, p) <= self.params["radius"] ** 2
        if self.kind == "capsule":
            hl, r = self.params["half_length"], self.params["radius"]
            z = np.clip(p[:, 2], -hl, hl)
            return p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - z) ** 2 <= r * r
        if self.kind == "cylinder":
            hl, r = self.params["half_length"], self.params["radius"]
            return (np.abs(p[:, 2]) <= hl) & (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r)
        import igl  # deferred: igl

        V = np.ascontiguousarray(self.mesh.vertices, dtype=float)
        F = np.ascontiguousarray(self.mesh.faces, dtype=np.int64)
        return np.asarray(igl.fast_winding_number(V, F, np.ascontiguousarray(p, dtype=float))) > 0.5


def _shape_of(index: int, gobj, link: str, spacing: float, rng: np.random.Generator) -> GeometryShape:
    G = gobj.geometry
    tn = type(G).__name__
    mesh = primitive_mesh(G, "fine")
    if tn == "Box":
        kind, params = "box", {"half_extents": np.asarray(G.halfSide, dtype=float)}
    elif tn == "Sphere":
        kind, params = "sphere", {"radius": float(G.radius)}
    elif tn in ("Capsule", "Cylinder"):
        kind, params = tn.lower(), {"radius": float(G.radius), "half_length": float(G.halfLength)}
    elif hasattr(G, "vertices") and hasattr(G, "num_tris"):
        V = np.asarray(G.vertices(), dtype=float)
        F = np.array([[G.tri_indices(i)[j] for j in range(3)] for i in range(G.num_tris)], dtype=np.int64)
        kind, params = "mesh", {}
        mesh = trimesh.Trimesh(V, F, process=True)
    elif hasattr(G, "points"):  # coal.Convex: its hull is the shape
        kind, params = "mesh", {}
        mesh = trimesh.convex.convex_hull(np.asarray(G.points(), dtype=float))
    else:
        raise ValidationInputError(
            f"collision object {gobj.name!r} of link {link!r} has unsupported Coal type {tn}; supported: Box, "
            "Sphere, Capsule, Cylinder, BVH meshes, Convex"
        )
    count = int(np.clip(np.ceil(mesh.area / spacing**2), 16, MAX_SAMPLES_PER_GEOMETRY))
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(2**31)))
    pts = np.asarray(pts, dtype=float)
    pts.setflags(write=False)
    radius = float(np.max(np.linalg.norm(mesh.vertices, axis=1)))
    return GeometryShape(index, gobj.name, link, kind, params, mesh, pts, radius)


class HandGeometry:
    """Samples and inside tests of every collision object of a hand (build with :func:`hand_geometry`)."""

    def __init__(self, hand, spacing: float = DEFAULT_SAMPLE_SPACING):
        if not (np.isfinite(spacing) and 1e-4 <= spacing <= 0.02):
            raise ValidationInputError(f"sample spacing must be in 0.1 mm .. 2 cm (metres), got {spacing}")
        self.hand = hand
        self.spacing = float(spacing)
        rng = np.random.default_rng(7)
        cm = hand.collision_model
        self.shapes: tuple[GeometryShape, ...] = tuple(
            _shape_of(i, g, hand.model.frames[g.parentFrame].name, spacing, rng)
            for i, g in enumerate(cm.geometryObjects)
        )
        if not self.shapes:
            raise ValidationInputError(f"hand {hand.name!r} has no collision geometry: cannot test contacts")
        # per geometry its link's name and a link index (first appearance order): samples map to links by indexing
        names = [s.link for s in self.shapes]
        self.link_names: tuple[str, ...] = tuple(dict.fromkeys(names))
        self.shape_link = np.array([self.link_names.index(n) for n in names], np.int64)
        self.shape_link.flags.writeable = False

    def poses(self, q, T_world_wrist=None) -> np.ndarray:
        """T_world_geometry (G,4,4) at the full joint vector q."""
        return np.stack([T for _, _, T in self.hand.collision_poses(q, T_world_wrist)])

    def surface_points(self, poses: np.ndarray, which=None) -> tuple[np.ndarray, np.ndarray]:
        """World surface samples (S,3) and their geometry index (S,), for the geometries ``which`` (all)."""
        idx = range(len(self.shapes)) if which is None else which
        pts, gid = [], []
        for i in idx:
            s = self.shapes[i]
            T = poses[i]
            pts.append(s.samples @ T[:3, :3].T + T[:3, 3])
            gid.append(np.full(len(s.samples), i))
        if not pts:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        return np.concatenate(pts), np.concatenate(gid)

    def near(self, poses: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> list[int]:
        """Geometries whose bounding sphere comes within ``margin`` of the world box [lo, hi]."""
        c = poses[:, :3, 3]
        gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo - c, c - hi)), axis=1)
        r = np.array([s.radius for s in self.shapes])
        return [int(i) for i in np.flatnonzero(gap <= r + margin)]


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def hand_geometry(hand, spacing: float = DEFAULT_SAMPLE_SPACING) -> HandGeometry:
    """The cached :class:`HandGeometry` of a hand at a sample spacing."""
    per = _CACHE.setdefault(hand, {})
    if spacing not in per:
        per[spacing] = HandGeometry(hand, spacing)
    return per[spacing]


def object_box_world(obj, T_world_object) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned box of the object's (posed) bounding box corners."""
    lo, hi = obj.bounds
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if T_world_object is not None:
        T = np.asarray(T_world_object, dtype=float)
        corners = corners @ T[:3, :3].T + T[:3, 3]
    return corners.min(axis=0), corners.max(axis=0)


def samples_near_object(hand, q, T_world_wrist, obj, T_world_object, margin: float,
                        sample_spacing: float = DEFAULT_SAMPLE_SPACING):
    """The hand's surface samples that may touch or enter the object: (geometry, poses (G,4,4) T_world_geometry,
    the object's world box lo (3,), hi (3,), points (S,3) world samples of the geometries whose bounding sphere
    comes within ``margin`` of the box, their geometry index (S,))."""
    geo = hand_geometry(hand, sample_spacing)
    poses = geo.poses(q, T_world_wrist)
    lo, hi = object_box_world(obj, T_world_object)
    pts, gid = geo.surface_points(poses, geo.near(poses, lo, hi, margin))
    return geo, poses, lo, hi, pts, gid
