"""Objects (the one object type of every stage): mesh loading with unit checks, signed distance valid for open
scans, convex parts (decomposition) and mass properties, poses.

Signed distance (method and why): sd(p) = s(p) · ‖p − c(p)‖, c(p) the closest point of the triangle mesh (exact,
libigl's AABB tree), s = −1 inside, +1 outside, where *inside* means the generalized winding number
w(p) = Σ_f Ω_f(p) / 4π > ½ (Jacobson et al. 2013), evaluated by libigl's fast winding number (Barill et al.
2018, a Barnes–Hut tree: on the 450k-point grid of the DexMV bottle it differs from the exact w by at most 3e-3
and never on the side of ½, at 1/7 of the exact evaluation's time). For a closed,
consistently oriented mesh w is exactly 1 inside and 0 outside, so this is the usual signed distance; for the
YCB scans, which are not watertight (a few non-manifold edges, small holes), w stays ≈ 1 inside and ≈ 0
outside away from the defects and degrades gracefully near them, where ray-parity tests (trimesh ``contains``)
flip whole rays and a convex hull would fill the concavities (mug handle, drill grip). Its error on watertight
meshes is measured in tests/transfer/test_transfer_objects.py (sign against trimesh's exact containment, volume against
the divergence theorem).

The fast path for optimisers (:meth:`ToolObject.sdf_grid`): the signed distance sampled on a regular grid
(2 mm default, padded 2 cm around the bounding box) with trilinear interpolation and its analytic gradient; its
error against the exact value is measured in the tests (and is below the grid spacing near the surface).

Convex parts (:meth:`ToolObject.convex_decomposition`, :mod:`transfer.parts`): what the mapping's penetration term
and the MuJoCo scenes collide with, found once per object and kept on it.

Frames: a ToolObject lives in its mesh frame ("object"); ``T_world_object`` (4,4) places it in the world, and
every query takes world points with an optional ``T_world_object`` (p_object = Rᵀ (p_world − t)).
"""
from __future__ import annotations

import warnings
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

import hands._core as _core
from hands.arrays import read_only
from hands.fileio import check_input_file, read_npy, read_npz, reading
from hands.transforms import check_transform

from .errors import ObjectError
from .parts import ConvexDecomposition, convex_decomposition, decompose_mesh, face_planes

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# A hand-held tool is between a few millimetres and a couple of metres across; outside that the unit is wrong.
MAX_EXTENT_M = 2.5
MIN_EXTENT_M = 0.003
DEFAULT_GRID_SPACING = 0.002
DEFAULT_GRID_PADDING = 0.02
# sample_on_grid: exact values where the coarse interpolation is within this many coarse spacings of the surface
BAND_FACTOR_OF_COARSE = 1.25


def _igl():
    try:
        import igl  # deferred: igl
    except ImportError:
        raise ObjectError(
            "signed distance needs libigl (generalized winding numbers, AABB closest points): pip install libigl"
        ) from None
    return igl


# ToolObject -> (mesh hash, V, F, AABB tree, fast-winding-number tree): libigl's point_mesh_squared_distance and
# fast_winding_number(V, F, Q) build both trees on every call (30-100 ms on a 16k-face scan, for queries of a few
# hundred points that take under a millisecond); the same trees, built once, give the same numbers bit for bit.
# Kept beside the object (not on it: the trees do not pickle) and rebuilt when the mesh's arrays change.
_SPATIAL_TREES: "weakref.WeakKeyDictionary[ToolObject, tuple]" = weakref.WeakKeyDictionary()

CONVEX_TOLERANCE_M = 1e-9  # a vertex this far in front of a face's plane still counts as behind it


def _convex_planes(V: np.ndarray, F: np.ndarray):
    """(unit normals (F,3), offsets (F,), part_start [0, F]) of the faces' planes when every vertex of the closed,
    outward-oriented mesh (V, F) lies on or behind every one of them (within CONVEX_TOLERANCE_M): the mesh is the
    boundary of a convex solid. None otherwise (a non-convex mesh fails on its first block of faces)."""
    n, d, area2 = face_planes(V, F)
    if len(F) < 4 or not np.all(area2 > 1e-14):  # a degenerate face has no plane to trust
        return None
    for k in range(0, len(F), 256):
        if float((V @ n[k:k + 256].T - d[k:k + 256]).max()) > CONVEX_TOLERANCE_M:
            return None
    return np.ascontiguousarray(n), np.ascontiguousarray(d), np.array([0, len(F)], np.int32)


# ---------------------------------------------------------------------------------------------------- poses

MAX_ROTATION_DEVIATION = 0.02


def nearest_rotation(R, name: str = "rotation", max_deviation: float = MAX_ROTATION_DEVIATION) -> np.ndarray:
    """The rotation closest to R (Frobenius; SVD polar factor), for estimated rotations that are slightly off
    orthonormal (DexMV's object poses: max |RᵀR − I| = 7e-3). Raises when |RᵀR − I| > ``max_deviation``."""
    R = np.asarray(R, dtype=float)
    dev = float(np.abs(R.T @ R - np.eye(3)).max())
    if not np.isfinite(dev):
        raise ObjectError(f"{name}: the rotation contains NaN or inf")
    if dev > max_deviation:
        raise ObjectError(f"{name}: not a rotation (max |RᵀR − I| = {dev:.3g} > {max_deviation})")
    if np.linalg.det(R) <= 0:
        raise ObjectError(f"{name}: a reflection (det R = {np.linalg.det(R):.3g}), not a rotation; a mirrored "
                          "pose needs its handedness fixed (flip one axis of R)")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt



def to_object_frame(points_world, T_world_object=None) -> np.ndarray:
    """p_object = Rᵀ (p_world − t) for points (..., 3)."""
    p = np.asarray(points_world, dtype=float)
    if T_world_object is None:
        return p
    T = check_transform(T_world_object, "T_world_object", error=ObjectError)
    return (p - T[:3, 3]) @ T[:3, :3]


def _stack_poses(a: np.ndarray, source: str, project: bool = True) -> np.ndarray:
    if np.asarray(a).dtype.kind not in "fiu":
        raise ObjectError(f"{source}: poses must be numbers, got dtype {np.asarray(a).dtype}")
    a = np.asarray(a, dtype=float)
    if a.ndim == 2 and a.shape[1] in (12, 16) and a.shape not in ((3, 4), (4, 4)):
        a = a.reshape(len(a), -1, 4)  # one pose per row (12 or 16 numbers)
    elif a.ndim == 1 and a.size in (12, 16):
        a = a.reshape(-1, 4)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] not in ((3, 4), (4, 4)):
        raise ObjectError(
            f"{source}: poses must be (4,4), (3,4), (T,4,4), (T,3,4) or rows of 12/16 numbers, got shape {a.shape}"
        )
    if len(a) == 0:
        raise ObjectError(f"{source}: holds no poses (shape {a.shape}); give one (4,4)/(3,4) pose or one per frame")
    out = []
    for i, T in enumerate(a):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]]) if T.shape == (3, 4) else np.array(T)
        if project and np.all(np.isfinite(T)):
            T[:3, :3] = nearest_rotation(T[:3, :3], f"{source}[{i}]")
        out.append(check_transform(T, f"{source}[{i}]", error=ObjectError))
    return np.stack(out)


def read_pose_spec(spec: str | None) -> np.ndarray | None:
    """Poses (T,4,4) from ``FILE`` or ``FILE.npz:KEY`` (the form the CLI and grasp manifests take; see
    :func:`read_poses`, rotations projected); None for an empty spec."""
    if not spec:
        return None
    path, key = spec, None
    if ":" in spec and not Path(spec).exists():
        path, key = spec.rsplit(":", 1)
    return read_poses(path, key)


def read_poses(path, key: str | None = None, project: bool = True) -> np.ndarray:
    """Object poses T_world_object (T,4,4), read-only, from .npy, .npz (``key``, or the only/first pose-shaped
    array) or text (.txt/.csv: a 4×4 or 3×4 block, or one pose per row of 12 or 16 numbers).

    ``project``: replace each rotation block by the nearest rotation when it is off by at most
    :data:`MAX_ROTATION_DEVIATION` (estimated poses); otherwise every block must be a rotation to 1e-5."""
    path = Path(path)
    check_input_file(path, "pose file", ObjectError)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        a = read_npy(path, error=ObjectError)
    elif suffix == ".npz":
        z = read_npz(path, error=ObjectError)
        names = list(z)
        if key is not None:
            if key not in names:
                raise ObjectError(f"{path}: no array {key!r}; arrays: {', '.join(names)}")
            a = z[key]
        else:
            shaped = [n for n in names if z[n].shape[-2:] in ((4, 4), (3, 4))]
            if not shaped:
                raise ObjectError(f"{path}: no array of poses (…,4,4) or (…,3,4); arrays: {', '.join(names)}")
            a = z[shaped[0]]
    elif suffix in (".txt", ".csv", ".dat"):
        with reading(path, "a table of numbers", ObjectError), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on an empty file; the size check below says it
            a = np.loadtxt(path, delimiter="," if suffix == ".csv" else None, ndmin=2)
        if a.size == 0:
            raise ObjectError(f"{path}: the pose file is empty; it needs a 4x4 or 3x4 block, or rows of 12/16 numbers")
    else:
        raise ObjectError(f"{path}: unknown pose file type {suffix!r}; use .npy, .npz, .txt or .csv")
    return read_only(_stack_poses(a, str(path), project))


def read_pose(path, frame: int | None = None, key: str | None = None, project: bool = True) -> np.ndarray:
    """One pose (4,4): the only one in the file, or ``frame`` of a sequence (an error lists the valid range)."""
    poses = read_poses(path, key, project)
    if frame is None:
        if len(poses) != 1:
            raise ObjectError(f"{path} holds {len(poses)} poses: pass frame= (0..{len(poses) - 1})")
        return poses[0]
    if not -len(poses) <= frame < len(poses):
        raise ObjectError(f"frame {frame} out of range for {path}: valid frames 0..{len(poses) - 1}")
    return poses[frame]


# ---------------------------------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class SdfGrid:
    """Signed distance sampled at origin + spacing · (i, j, k); trilinear value and its analytic gradient.

    Outside the grid box: sd(q) + ‖p − q‖ with q the nearest point of the box: continuous, and an upper bound of
    the true sd since sd is 1-Lipschitz (2 % high 1 m from a cup).
    """

    origin: np.ndarray  # (3,) m, object frame
    spacing: float  # m
    values: np.ndarray = field(repr=False)  # (nx, ny, nz) m

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", read_only(self.origin))
        object.__setattr__(self, "values", read_only(self.values))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    @property
    def upper(self) -> np.ndarray:
        return self.origin + self.spacing * (np.array(self.values.shape) - 1)

    def value_and_gradient(self, points_object: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sd (N,), ∇sd (N,3)) at object-frame points (N,3)."""
        p = np.asarray(points_object, dtype=float).reshape(-1, 3)
        q = np.clip(p, self.origin, self.upper)
        u = (q - self.origin) / self.spacing
        n = np.array(self.values.shape)
        i = np.clip(np.floor(u).astype(np.int64), 0, n - 2)
        f = u - i
        v = self.values
        x, y, z = i[:, 0], i[:, 1], i[:, 2]
        c = {(a, b, d): v[x + a, y + b, z + d] for a in (0, 1) for b in (0, 1) for d in (0, 1)}
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        gx, gy, gz = 1 - fx, 1 - fy, 1 - fz
        # trilinear interpolation, then its exact partial derivatives
        c00 = c[0, 0, 0] * gx + c[1, 0, 0] * fx
        c10 = c[0, 1, 0] * gx + c[1, 1, 0] * fx
        c01 = c[0, 0, 1] * gx + c[1, 0, 1] * fx
        c11 = c[0, 1, 1] * gx + c[1, 1, 1] * fx
        c0 = c00 * gy + c10 * fy
        c1 = c01 * gy + c11 * fy
        val = c0 * gz + c1 * fz
        dx = ((c[1, 0, 0] - c[0, 0, 0]) * gy * gz + (c[1, 1, 0] - c[0, 1, 0]) * fy * gz
              + (c[1, 0, 1] - c[0, 0, 1]) * gy * fz + (c[1, 1, 1] - c[0, 1, 1]) * fy * fz)
        dy = (c10 - c00) * gz + (c11 - c01) * fz
        dz = c1 - c0
        grad = np.stack([dx, dy, dz], axis=1) / self.spacing
        out = p - q
        dist_out = np.linalg.norm(out, axis=1)
        far = dist_out > 0
        if np.any(far):
            val = val + dist_out
            g = grad[far]
            # the box face clamps the in-box gradient's outward component; the offset adds its own direction
            g[np.abs(out[far]) > 0] = 0.0
            grad[far] = g + out[far] / dist_out[far, None]
        return val, grad

    def __call__(self, points_object: np.ndarray) -> np.ndarray:
        return self.value_and_gradient(points_object)[0]


def sample_on_grid(sd, origin, spacing: float, shape, band_factor: int = 4) -> np.ndarray:
    """A signed distance function ``sd`` (points (N,3) -> (N,)) sampled at origin + spacing · (i, j, k).

    Narrow band (why: the exact query costs ~10 µs a point and most grid nodes are far from the surface):
    the exact value on a grid ``band_factor`` times coarser, trilinearly interpolated to the fine nodes, and
    the exact value at every fine node whose interpolated value is within BAND_FACTOR_OF_COARSE coarse spacings
    of the surface. Measured on 021_bleach_cleanser at 4 mm (coarse 16 mm): every node with |sd| < 8 mm exact,
    6.6 mm the largest error elsewhere, 1.6x faster than all-exact; contacts and penetrations are measured inside
    the band."""
    origin = np.asarray(origin, float)
    n = np.asarray(shape, int)
    axes = [origin[i] + spacing * np.arange(n[i]) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if band_factor <= 1 or np.prod(n) < 20000:
        return np.asarray(sd(G), float).reshape(tuple(n))
    hc = spacing * band_factor
    nc = np.ceil((n - 1) * spacing / hc).astype(int) + 2
    coarse_axes = [origin[i] + hc * np.arange(nc[i]) for i in range(3)]
    C = np.stack(np.meshgrid(*coarse_axes, indexing="ij"), axis=-1).reshape(-1, 3)
    coarse = SdfGrid(origin, hc, np.asarray(sd(C), float).reshape(tuple(nc)))
    values = coarse(G)
    near = np.abs(values) < BAND_FACTOR_OF_COARSE * hc
    values[near] = sd(G[near])
    return values.reshape(tuple(n))


# ---------------------------------------------------------------------------------------------------- object
HULL_BOUND_PLANES = 128  # planes of the hull kept for ToolObject.hull_lower_bound


@dataclass(frozen=True, eq=False)
class ToolObject:
    """An object mesh in metres, in its own frame, with signed-distance queries (see the module docstring)."""

    mesh: Any = field(repr=False)  # trimesh.Trimesh (imported on first load), metres, faces oriented outward
    name: str
    source: str
    units: str
    watertight: bool
    inverted_on_load: bool = False

    # -------------------------------------------------------------- properties
    @cached_property
    def vertices(self) -> np.ndarray:
        return read_only(self.mesh.vertices)

    @cached_property
    def faces(self) -> np.ndarray:
        return read_only(self.mesh.faces, np.int64)

    @property
    def extents(self) -> np.ndarray:
        return read_only(self.mesh.extents)

    @property
    def bounds(self) -> np.ndarray:
        return read_only(self.mesh.bounds)

    @cached_property
    def volume(self) -> float:
        """m³, divergence theorem (exact for closed meshes; open scans add hole area × distance errors)."""
        return float(abs(self.mesh.volume))

    @cached_property
    def center_of_mass(self) -> np.ndarray:
        """Centre of mass for uniform density (object frame, m)."""
        return read_only(self.mesh.center_mass)

    def convex_decomposition(self, *, collision=None, decompose: str = "auto") -> ConvexDecomposition:
        """The object's convex parts and their mass properties (:func:`transfer.parts.convex_decomposition`), once
        per arguments: the one decomposition of the mapping (:meth:`retarget.mapping.ConvexParts.from_object`),
        the validation and the MuJoCo scenes. A mesh file in metres is decomposed as a file (a
        ``collision_vhacd.stl`` beside it, its own convex pieces, CoACD (cached on disk), else its hull); a mesh
        file read in other units is decomposed after scaling to metres (CoACD, else its hull: a sibling file is in
        the file's units); a mesh made in memory is its convex hull. ``collision`` (a file or (vertices, faces)
        parts, metres) gives the parts instead."""
        given = collision is not None and not isinstance(collision, (str, Path))  # parts in memory: not kept
        key = None if given else (None if collision is None else str(collision), decompose)
        cache = self.__dict__.setdefault("_decompositions", {})  # a frozen dataclass: the cache is not a field
        if key in cache:
            return cache[key]
        from_file = bool(self.source) and Path(self.source).is_file()
        if from_file and self.units == "m":
            # read again as the file (process=False): the parts, and CoACD's cache key, stay those of the file
            out = convex_decomposition(self.source, collision=collision, decompose=decompose)
        elif from_file and collision is None:
            out = decompose_mesh(self.vertices, self.faces, source=self.source, decompose=decompose)
        else:
            out = convex_decomposition(collision if collision is not None else [(self.vertices, self.faces)],
                                       decompose=decompose)
        if key is not None:
            cache[key] = out
        return out

    def _V(self) -> np.ndarray:
        return np.ascontiguousarray(self.mesh.vertices, dtype=float)

    def _F(self) -> np.ndarray:
        return np.ascontiguousarray(self.mesh.faces, dtype=np.int64)

    def _trees(self):
        """(V, F, igl.AABB, igl.FastWindingNumberBVH, the face planes when the mesh is convex or None) of the
        mesh, built on first use and kept while the mesh's vertices and faces are unchanged (see _SPATIAL_TREES)."""
        key = (hash(self.mesh.vertices), hash(self.mesh.faces))
        got = _SPATIAL_TREES.get(self)
        if got is None or got[0] != key:
            igl = _igl()
            V, F = self._V(), self._F()
            tree, fwn = igl.AABB(), igl.FastWindingNumberBVH()
            tree.init(V, F)
            fwn.init(V, F)
            got = _SPATIAL_TREES[self] = (key, V, F, tree, fwn, _convex_planes(V, F) if self.watertight else None)
        return got[1:]

    # -------------------------------------------------------------- queries
    @staticmethod
    def _points(points, T_world_object) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ObjectError(f"query points must have shape (N, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ObjectError("query points contain NaN or inf")
        return np.ascontiguousarray(to_object_frame(p, T_world_object))

    def winding_number(self, points, T_world_object=None) -> np.ndarray:
        """Generalized winding number w (N,) at world points: ≈ 1 inside, ≈ 0 outside."""
        p = self._points(points, T_world_object)
        if len(p) == 0:
            return np.zeros(0)
        return np.asarray(self._trees()[3].winding_number(p), dtype=float)

    def contains(self, points, T_world_object=None) -> np.ndarray:
        """Inside test (N,) bool: w > ½. Only points inside the hull's bounding planes get a winding number: from a
        point outside the convex hull every triangle lies in an open half-space away from it, so |w| < ½ there."""
        p = self._points(points, T_world_object)
        out = np.zeros(len(p), bool)
        near = np.flatnonzero(self.hull_lower_bound(p, level=0.0) <= 0.0)
        if len(near):
            out[near] = self.winding_number(p[near]) > 0.5
        return out

    def closest_points(self, points, T_world_object=None):
        """(closest (N,3), distance (N,), face (N,), outward normal (N,3)) — world frame when a pose is given."""
        p = self._points(points, T_world_object)
        if len(p) == 0:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))
        V, F, tree, _, _ = self._trees()
        d2, face, c = tree.squared_distance(V, F, p)
        n = np.asarray(self.mesh.face_normals)[face]
        if T_world_object is not None:
            T = check_transform(T_world_object, "T_world_object", error=ObjectError)
            c = c @ T[:3, :3].T + T[:3, 3]
            n = n @ T[:3, :3].T
        return c, np.sqrt(np.maximum(d2, 0.0)), np.asarray(face, np.int64), n

    def signed_distance(self, points, T_world_object=None) -> np.ndarray:
        """Exact signed distance (N,) in m at world points, negative inside (winding-number sign)."""
        return self.signed_distance_and_gradient(points, T_world_object)[0]

    @cached_property
    def _hull_planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Up to HULL_BOUND_PLANES of the convex hull's face planes (normals (F,3), offsets (F,), part_start [0, F])
        for the C++ core, chosen far apart in normal direction (greedy farthest point). Any subset of a convex
        hull's planes bounds a polytope that contains the hull, so the bound stays a lower bound; a scan's hull
        has thousands of faces, and the bound is evaluated per sample."""
        hull = self.mesh.convex_hull
        n = np.asarray(hull.face_normals, float)
        d = np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])
        if len(n) > HULL_BOUND_PLANES:
            pick = [int(np.argmax(hull.area_faces))]
            gap = np.full(len(n), np.inf)
            for _ in range(HULL_BOUND_PLANES - 1):
                gap = np.minimum(gap, 1.0 - n @ n[pick[-1]])
                pick.append(int(np.argmax(gap)))
            n, d = n[pick], d[pick]
        return np.ascontiguousarray(n), np.ascontiguousarray(d), np.array([0, len(n)], np.int32)

    def hull_lower_bound(self, points, T_world_object=None, level: float | None = None) -> np.ndarray:
        """(N,) max over the convex hull's face planes of n·p − d: ≤ the distance to the hull ≤ the distance to the
        object for a point outside the hull (the hull contains every vertex), ≤ 0 inside it. Microseconds per
        thousand points (C++ core), against the exact query's tenths of a second. With ``level`` (m): that value
        where it is ≤ ``level``, and some lower bound of it above ``level`` elsewhere (the scan of a point stops at
        its first plane above ``level``: several times faster for samples away from the object)."""
        p = np.ascontiguousarray(self._points(points, T_world_object), float)
        if len(p) == 0:
            return np.zeros(0)
        if level is not None:
            return _core.convex_distance_below(p, *self._hull_planes, float(level))
        return _core.convex_distance_and_normal(p, *self._hull_planes)[0]

    def signed_distance_below(self, points, level: float, T_world_object=None) -> np.ndarray:
        """(N,) the exact signed distance where it can be ≤ ``level`` (m) and a lower bound above ``level``
        elsewhere: points whose :meth:`hull_lower_bound` exceeds ``level`` are not queried. For checks that only
        look at distances up to a level (penetration: 0, contacts: their threshold)."""
        p = self._points(points, T_world_object)
        lb = self.hull_lower_bound(p, level=level)
        out = lb.copy()
        near = np.flatnonzero(lb <= level)
        if len(near):
            out[near] = self.signed_distance(p[near])
        return out

    def signed_distance_and_gradient(self, points, T_world_object=None) -> tuple[np.ndarray, np.ndarray]:
        """(sd (N,), ∇sd (N,3) world frame): ∇sd = s (p − c)/‖p − c‖, the outward surface normal direction;
        the face normal where p is on the surface (‖p − c‖ < 1e-9 m)."""
        p = self._points(points, T_world_object)
        if len(p) == 0:
            return np.zeros(0), np.zeros((0, 3))
        V, F, tree, fwn, planes = self._trees()
        if planes is not None:
            # a closed convex mesh: a point strictly inside is as deep as its nearest face plane, and that
            # plane's normal is the gradient (the C++ core: microseconds against the AABB tree's ~20 us a point
            # deep inside); the points on or outside a plane take the general path below
            inside_sd, inside_grad = _core.convex_distance_and_normal(p, *planes)
            sd, grad = np.asarray(inside_sd, dtype=float).copy(), np.asarray(inside_grad, dtype=float).copy()
            rest = np.flatnonzero(sd >= 0)
            if len(rest):
                sd[rest], grad[rest] = self._closest_point_signed_distance(p[rest], V, F, tree, fwn)
        else:
            sd, grad = self._closest_point_signed_distance(p, V, F, tree, fwn)
        if T_world_object is not None:
            grad = grad @ check_transform(T_world_object, "T_world_object", error=ObjectError)[:3, :3].T
        return np.asarray(sd, dtype=float), grad

    def _closest_point_signed_distance(self, p, V, F, tree, fwn) -> tuple[np.ndarray, np.ndarray]:
        """(sd, ∇sd) in the object frame from the exact closest points (AABB tree) and the winding-number sign;
        igl.signed_distance's fast-winding mode returns distances that are off by ~1e-6 m."""
        d2, face, c = tree.squared_distance(V, F, p)
        w = np.asarray(fwn.winding_number(p), dtype=float)
        diff = p - c
        dist = np.linalg.norm(diff, axis=1)
        sd = np.where(w > 0.5, -dist, dist)
        sign = np.where(sd < 0, -1.0, 1.0)
        grad = np.asarray(self.mesh.face_normals)[face].copy()
        ok = dist > 1e-9
        grad[ok] = sign[ok, None] * diff[ok] / dist[ok, None]
        return sd, grad

    # -------------------------------------------------------------- fast path
    @cached_property
    def _grids(self) -> dict:
        return {}

    def sdf_grid(self, spacing: float = DEFAULT_GRID_SPACING, padding: float = DEFAULT_GRID_PADDING,
                 band_factor: int = 1) -> SdfGrid:
        """The signed distance on a regular grid over the bounding box + ``padding`` (cached per arguments);
        exact at every node, or with ``band_factor`` > 1 exact only near the surface (:func:`sample_on_grid`)."""
        if not (np.isfinite(spacing) and 1e-4 <= spacing <= 0.05):
            raise ObjectError(f"grid spacing must be in 0.1 mm .. 5 cm (metres), got {spacing}")
        key = (float(spacing), float(padding), int(band_factor))
        if key not in self._grids:
            lo = self.mesh.bounds[0] - padding
            n = np.ceil((self.mesh.bounds[1] + padding - lo) / spacing).astype(int) + 1
            self._grids[key] = SdfGrid(lo, float(spacing), self.signed_distance_on_grid(lo, spacing, n, band_factor))
        return self._grids[key]

    def signed_distance_on_grid(self, origin, spacing: float, shape, band_factor: int = 4) -> np.ndarray:
        """Signed distance (nx, ny, nz) at origin + spacing · (i, j, k), object frame (:func:`sample_on_grid`)."""
        return sample_on_grid(self.signed_distance, origin, spacing, shape, band_factor)

    def signed_distance_fast(self, points, T_world_object=None, spacing: float = DEFAULT_GRID_SPACING):
        """(sd (N,), ∇sd (N,3) world) from :meth:`sdf_grid`: for optimisers; error stated in the tests."""
        p = self._points(points, T_world_object)
        val, grad = self.sdf_grid(spacing).value_and_gradient(p)
        if T_world_object is not None:
            grad = grad @ check_transform(T_world_object, "T_world_object", error=ObjectError)[:3, :3].T
        return val, grad


# ---------------------------------------------------------------------------------------------------- loading
def _unit_scale(units: str) -> float:
    if units not in UNITS:
        raise ObjectError(f"unknown length unit {units!r}; valid units: {', '.join(UNITS)}")
    return UNITS[units]


def object_from_mesh(mesh, *, units: str = "m", name: str = "mesh", source: str = "") -> ToolObject:
    """A :class:`ToolObject` from a trimesh.Trimesh or (vertices, faces); checks units, faces and volume."""
    scale = _unit_scale(units)
    if isinstance(mesh, tuple) and len(mesh) == 2:
        V, F = (np.asarray(a) for a in mesh)
        if V.ndim != 2 or V.shape[-1] != 3 or (F.size and (F.ndim != 2 or F.shape[-1] != 3)):
            raise ObjectError(f"{name}: vertices must be (V,3) and faces (F,3), got {V.shape} and {F.shape}")
        mesh = trimesh.Trimesh(V.astype(float), F.reshape(-1, 3).astype(np.int64), process=True)
    elif not isinstance(mesh, trimesh.Trimesh):
        raise ObjectError(f"{name}: expected a trimesh.Trimesh or (vertices, faces), got {type(mesh).__name__}")
    else:
        mesh = mesh.copy()
    if np.asarray(mesh.vertices).ndim != 2 or np.asarray(mesh.vertices).shape[1] != 3:
        raise ObjectError(f"{name}: vertices must be 3-D points (V,3), got {np.asarray(mesh.vertices).shape}")
    if len(mesh.faces) == 0:
        raise ObjectError(f"{name}: the mesh has no faces (an empty or point/line file): nothing to grasp")
    if len(mesh.vertices) < 4:
        raise ObjectError(f"{name}: the mesh has {len(mesh.faces)} face(s) on {len(mesh.vertices)} vertices: "
                          "no volume to grasp (a solid needs at least 4 vertices)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ObjectError(f"{name}: mesh vertices contain NaN or inf")
    if scale != 1.0:
        mesh.apply_scale(scale)
    ext = float(np.max(mesh.extents))
    if ext > MAX_EXTENT_M:
        # the unit that makes the object closest (in log) to a typical hand-held size of 15 cm
        hint = min(UNITS, key=lambda u: abs(np.log(ext / scale * UNITS[u] / 0.15)))
        raise ObjectError(
            f"{name}: the object is {ext:.4g} m across with units={units!r}: far too large for a hand-held "
            f"object; the file is probably in {'millimetres' if hint == 'mm' else hint} (pass units={hint!r}; "
            f"command line: --object-units {hint})"
        )
    if ext < MIN_EXTENT_M:
        raise ObjectError(
            f"{name}: the object is {ext * 1000:.3g} mm across with units={units!r}: too small for a grasp; "
            f"is the file already in metres? (valid units: {', '.join(UNITS)})"
        )
    centered = mesh.vertices - mesh.vertices.mean(axis=0)
    sv = np.linalg.svd(centered, compute_uv=False)
    if sv[-1] < 1e-9 * sv[0]:
        raise ObjectError(f"{name}: the mesh is flat (all vertices on one plane): it has no volume to grasp")
    # Outward orientation: a mesh wound inside-out has negative signed volume (and winding number −1 inside).
    inverted = bool(mesh.volume < 0)
    if inverted:
        mesh.invert()
    watertight = bool(mesh.is_watertight)
    obj = ToolObject(mesh=mesh, name=name, source=source, units=units, watertight=watertight,
                     inverted_on_load=inverted)
    # An open sheet (a surface patch, a bowl) encloses nothing: its winding number stays near or below ½ (a
    # bowl reaches about ½ under its apex), while a closed or nearly closed surface reaches 1 inside.
    lo, hi = mesh.bounds
    axes = [np.linspace(lo[i], hi[i], 22)[1:-1] for i in range(3)]
    probe = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if not np.max(obj.winding_number(probe)) > 0.75:
        raise ObjectError(
            f"{name}: the mesh encloses no volume (an open surface: its winding number stays below 0.75)"
        )
    return obj


# File stems that name a dataset's format, not the object (YCB's <id>/textured.obj, google_16k/model.obj, ...)
GENERIC_MESH_STEMS = ("textured", "nontextured", "collision_vhacd", "google_16k", "model", "mesh")


def mesh_name(path) -> str:
    """An object's name from its mesh file: the stem, or the folder's name for a generic stem
    (:data:`GENERIC_MESH_STEMS`), so objects of one dataset are told apart."""
    p = Path(path)
    return p.parent.name if p.stem in GENERIC_MESH_STEMS and p.parent.name else p.stem


def load_object(path, *, units: str = "m", name: str | None = None) -> ToolObject:
    """Load an object mesh (.obj, .stl, .ply, ...) as a :class:`ToolObject` in metres.

    Loaded with trimesh (``force="mesh"``: scenes are concatenated; materials skipped, so textured scans need no
    image library), then vertices are merged across texture seams (``merge_tex=True``) so a scan's surface is one
    connected sheet. ``units``: the file's length unit ("m", "cm", "mm"); an object implausibly large or small
    for that unit raises :class:`ObjectError` naming the likely unit.
    """
    path = Path(path)
    check_input_file(path, "object mesh", ObjectError)
    _unit_scale(units)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True, skip_materials=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ObjectError(f"cannot read mesh {path}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(getattr(mesh, "faces", ())) == 0:
        raise ObjectError(f"{path}: the file holds no triangles (empty mesh or a point cloud)")
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if name is None:
        name = mesh_name(path)
    return object_from_mesh(mesh, units=units, name=name, source=str(path))
