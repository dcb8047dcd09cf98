"""An object's convex parts: its convex decomposition, with volume, centre of mass and inertia.

One decomposition for every stage that needs the object's real shape: the mapping's penetration term
(:meth:`retarget.mapping.ConvexParts.from_object`), the MuJoCo scenes of the validation and the refinement (MuJoCo
collides every mesh geom as its convex hull, so a non-convex object needs convex parts). Get it from the object:
:meth:`transfer.objects.ToolObject.convex_decomposition`, or from files with :func:`convex_decomposition`.
Where the parts come from, in order:
1. ``collision=`` given: a decomposition file (each connected piece one part, e.g. YCB ``collision_vhacd.stl``)
   or a list of (vertices, faces) parts;
2. a ``collision_vhacd.stl`` beside the mesh (the YCB layout of ../shared);
3. ``mesh`` itself when it is already several convex pieces (a decomposition file passed as the mesh);
4. CoACD (PyPI ``coacd``, when installed; threshold 0.05, cached on disk by mesh hash);
5. otherwise the mesh's convex hull, with a warning in :attr:`ConvexDecomposition.warnings`.

Scans are not watertight (the YCB ones are not), so volume, centre of mass and inertia are taken from the
convex parts (each part's hull is closed), never from the raw scan; overlaps between parts are counted twice
(V-HACD and CoACD parts barely overlap).
"""
from __future__ import annotations

import contextlib
import hashlib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

import hands._core as _core
from hands.arrays import read_only
from hands.fileio import cache_root, read_npz, save_npz

from .errors import ObjectError

VHACD_SIBLING = "collision_vhacd.stl"
COACD_THRESHOLD = 0.05
MAX_EXTENT_M = 1.5  # an object larger than this is a mesh in millimetres (a YCB scan in mm spans ~200)
MIN_VOLUME_M3 = 1e-9  # 1 mm³
# decompositions that approximate the mesh beside them (grown to contain it); "given" and "file" parts are the
# caller's own choice and are used as given
APPROXIMATE_METHODS = ("sibling-vhacd", "coacd")
COVER_TOLERANCE_M = 1e-4


@dataclass(frozen=True, eq=False)
class ConvexDecomposition:
    """Convex parts and mass properties of an object, in its own (mesh) frame, metres.

    ``parts``: convex pieces (vertices (k,3), faces (f,3)); ``method``: where they came from ("given", "file",
    "sibling-vhacd", "mesh-parts", "coacd", "convex-hull"); ``volume_m3`` the parts' total volume;
    ``com_object`` (3,) their centroid; ``inertia_per_density`` (3,3) about the centroid per kg/m³ (multiply by
    a density); ``visual`` the full mesh for rendering (or None); ``warnings`` what was approximated;
    ``grown_m`` how far an approximate decomposition's parts were grown to contain the mesh (:func:`cover_surface`).
    """

    parts: tuple[tuple[np.ndarray, np.ndarray], ...]
    method: str
    source: str
    volume_m3: float
    com_object: np.ndarray
    inertia_per_density: np.ndarray
    visual: tuple[np.ndarray, np.ndarray] | None
    warnings: tuple[str, ...] = ()
    grown_m: float = 0.0  # how far the parts were grown to contain the mesh (:func:`cover_surface`), m

    @property
    def extent_m(self) -> float:
        V = np.vstack([p[0] for p in self.parts])
        return float(np.linalg.norm(V.max(0) - V.min(0)))


def _load_trimesh(path: Path):
    if not path.is_file():
        raise ObjectError(f"object mesh not found: {path}")
    try:
        m = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on unreadable files
        raise ObjectError(f"cannot read object mesh {path}: {exc}") from None
    if len(m.faces) == 0:
        raise ObjectError(f"object mesh {path} has no faces")
    return m


def _split(mesh) -> list:
    # STL stores every triangle with its own corners: merge them so that connected pieces are connected.
    mesh = mesh.copy()
    mesh.merge_vertices()
    # repair=False: trimesh's hole filling needs networkx and would alter the shipped parts.
    return [p for p in mesh.split(only_watertight=False, repair=False) if len(p.faces) >= 4]


def _hull_part(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    try:
        h = trimesh.Trimesh(vertices=np.asarray(vertices, float), process=True).convex_hull
    except Exception as exc:  # qhull raises on flat or degenerate input
        raise ObjectError(f"a collision part has no volume (flat or degenerate: {exc})") from None
    return np.asarray(h.vertices, float), np.asarray(h.faces, np.int32)


def mass_properties_per_density(parts: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume V = Σ V_i, centroid c = Σ V_i c_i / V and inertia about c per unit density
    I = Σ [I_i + V_i (|d_i|² E − d_i d_iᵀ)], d_i = c_i − c (parallel-axis theorem), of closed convex parts."""
    vols, cents, inerts = [], [], []
    for V, F in parts:
        t = trimesh.Trimesh(vertices=V, faces=F, process=False)
        vol = float(t.volume)
        if not vol > MIN_VOLUME_M3 / 1000:
            continue
        vols.append(vol)
        cents.append(np.asarray(t.center_mass, float))
        inerts.append(np.asarray(t.moment_inertia, float))  # about its own centroid, density 1
    if not vols or sum(vols) < MIN_VOLUME_M3:
        raise ObjectError(f"object has no volume ({sum(vols):.3g} m³ < {MIN_VOLUME_M3} m³): a flat or empty mesh")
    vols_a = np.array(vols)
    c = (vols_a[:, None] * np.array(cents)).sum(0) / vols_a.sum()
    I = np.zeros((3, 3))
    for v, ci, Ii in zip(vols, cents, inerts):
        d = ci - c
        I += Ii + v * (d @ d * np.eye(3) - np.outer(d, d))
    return float(vols_a.sum()), c, I


def _cache_dir() -> Path:
    return cache_root() / "coacd"


def coacd_parts(vertices: np.ndarray, faces: np.ndarray, threshold: float = COACD_THRESHOLD) -> list | None:
    """CoACD convex decomposition (None when the ``coacd`` package is absent), cached on disk by mesh hash."""
    try:
        import coacd  # deferred: coacd
    except ImportError:
        return None
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int32)
    key = hashlib.sha256(V.tobytes() + F.tobytes() + repr((threshold, 1000, 50, 2, 10, 0)).encode()).hexdigest()[:24]
    path = _cache_dir() / f"{key}.npz"
    if path.is_file():
        cached = _read_cached_parts(path)
        if cached is not None:
            return cached
    coacd.set_log_level("error")
    # A lighter tree search than CoACD's defaults (mcts 100/3/20, resolution 2000): ~5x faster on a 16k-face
    # scan for parts within the same concavity threshold.
    res = coacd.run_coacd(
        coacd.Mesh(V, F), threshold=threshold, preprocess_mode="auto", resolution=1000, mcts_iterations=50,
        mcts_max_depth=2, mcts_nodes=10, seed=0,
    )
    parts = [(np.asarray(v, float), np.asarray(f, np.int32)) for v, f in res]
    try:  # atomic (hands.fileio): a failed write leaves neither a partial entry nor a temporary file
        path.parent.mkdir(parents=True, exist_ok=True)
        save_npz(path, {"n": len(parts), **{f"v{k}": v for k, (v, _) in enumerate(parts)},
                        **{f"f{k}": f for k, (_, f) in enumerate(parts)}})
    except OSError as exc:  # a read-only or full cache only costs the decomposition next time: say so
        warnings.warn(f"could not cache the convex decomposition in {path} ({exc.strerror or exc}); it will be "
                      "recomputed next time", RuntimeWarning, stacklevel=2)
    return parts


def _read_cached_parts(path: Path) -> list | None:
    """The parts of a cache entry, or None (entry deleted, reported) when it is corrupt: rebuilt by the caller."""
    try:
        z = read_npz(path, error=ObjectError)
        parts = [(z[f"v{k}"], z[f"f{k}"]) for k in range(int(z["n"]))]
        if not parts or any(v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 for v, f in parts):
            raise ObjectError("parts are not (V,3) vertices and (F,3) faces")
        return parts
    except (ObjectError, KeyError, ValueError, TypeError) as exc:
        warnings.warn(f"convex-decomposition cache entry {path} is corrupt ({exc}); rebuilding it",
                      RuntimeWarning, stacklevel=3)
        with contextlib.suppress(OSError):
            path.unlink()
        return None


def _is_parts_list(x) -> bool:
    return isinstance(x, (list, tuple)) and len(x) > 0 and all(
        isinstance(p, (list, tuple)) and len(p) == 2 for p in x
    )


def convex_decomposition(
    mesh=None,
    *,
    collision: str | Path | Sequence | None = None,
    decompose: str = "auto",
    coacd_threshold: float = COACD_THRESHOLD,
) -> ConvexDecomposition:
    """Convex collision parts and mass properties of an object (see the module doc for the order of sources).

    ``mesh``: a :class:`~transfer.objects.ToolObject` (its :meth:`~transfer.objects.ToolObject.convex_decomposition`),
    the object's mesh file (metres; kept as the visual) or a list of (vertices, faces) convex parts.
    ``decompose``: "auto" (CoACD if installed, else convex hull with a warning), "coacd" (required) or "hull".
    """
    if hasattr(mesh, "convex_decomposition"):  # a ToolObject (not imported: transfer.objects builds on this module)
        return mesh.convex_decomposition(collision=collision, decompose=decompose)
    _check_decompose(decompose)
    warns: list[str] = []
    visual = None
    source = ""
    raw_parts: list[tuple[np.ndarray, np.ndarray]] | None = None
    method = ""
    if mesh is None and collision is None:
        raise ObjectError("give the object's mesh file or its convex parts")
    if _is_parts_list(mesh):
        collision, mesh = mesh, None
    if mesh is not None:
        mpath = Path(mesh)
        m = _load_trimesh(mpath)
        visual = (np.asarray(m.vertices, float), np.asarray(m.faces, np.int32))
        source = str(mpath)
    if collision is not None:
        if _is_parts_list(collision):
            raw_parts = [(np.asarray(v, float), np.asarray(f, np.int32)) for v, f in collision]
            method, source = "given", source or f"{len(raw_parts)} given parts"
        else:
            cpath = Path(collision)
            raw_parts = [(np.asarray(p.vertices, float), np.asarray(p.faces, np.int32)) for p in _split(_load_trimesh(cpath))]
            method, source = "file", source or str(cpath)
    elif mesh is not None:
        sib = Path(mesh).with_name(VHACD_SIBLING)
        if sib.is_file() and sib.resolve() != Path(mesh).resolve():
            raw_parts = [(np.asarray(p.vertices, float), np.asarray(p.faces, np.int32)) for p in _split(_load_trimesh(sib))]
            method = "sibling-vhacd"
        else:
            pieces = _split(m)
            if len(pieces) > 1 and all(p.is_convex for p in pieces):
                raw_parts = [(np.asarray(p.vertices, float), np.asarray(p.faces, np.int32)) for p in pieces]
                method, visual = "mesh-parts", None
            elif len(pieces) == 1 and pieces[0].is_convex:
                raw_parts, method = [visual], "mesh-parts"
    if raw_parts is None:
        raw_parts, method = _coacd_or_hull(*visual, source, decompose, coacd_threshold, warns)
    return _decomposition(raw_parts, method, source, visual, warns)


def decompose_mesh(vertices: np.ndarray, faces: np.ndarray, *, source: str, decompose: str = "auto",
                   coacd_threshold: float = COACD_THRESHOLD) -> ConvexDecomposition:
    """The decomposition of a mesh already in memory, in metres (steps 4–5 of the module doc: CoACD, else its
    hull), kept as the visual; e.g. a mesh file read in other units and scaled (``source`` names it)."""
    _check_decompose(decompose)
    visual = (np.asarray(vertices, float), np.asarray(faces, np.int32))
    warns: list[str] = []
    raw_parts, method = _coacd_or_hull(*visual, source, decompose, coacd_threshold, warns)
    return _decomposition(raw_parts, method, source, visual, warns)


def _check_decompose(decompose: str) -> None:
    if decompose not in ("auto", "coacd", "hull"):
        raise ObjectError(f"decompose must be one of 'auto', 'coacd', 'hull', got {decompose!r}")


def _coacd_or_hull(V, F, source: str, decompose: str, threshold: float, warns: list[str]):
    """(parts, method) of a whole mesh: CoACD's parts, else the mesh itself (its hull is taken), with a warning."""
    _check_units(V, source)
    parts = None if decompose == "hull" else coacd_parts(V, F, threshold)
    if parts is not None:
        return parts, "coacd"
    if decompose == "coacd":
        raise ObjectError("decompose='coacd' but the coacd package is not installed (pip install coacd)")
    warns.append(
        f"{source}: no convex decomposition given and CoACD unavailable: colliding with the convex hull, "
        "which fills every concavity (handles, mug openings)" if decompose == "auto" else
        f"{source}: colliding with the convex hull (decompose='hull')"
    )
    return [(V, F)], "convex-hull"


def face_planes(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unit normals (f,3), offsets (f,), twice each face's area (f,)) of the planes of an outward-oriented
    mesh's triangles: n·x − d is a point's distance in front of a face's plane (for a convex part the largest over
    its faces is ≥ 0 exactly outside it). A degenerate face (area 0) has no plane: its normal is not finite."""
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / area2[:, None]
    return n, np.einsum("ij,ij->i", n, tri[:, 0]), area2


def _planes(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (normals, offsets) of a convex part's (a hull's) faces with an area."""
    n, d, area2 = face_planes(V, F)
    keep = area2 > 1e-14
    return np.ascontiguousarray(n[keep]), np.ascontiguousarray(d[keep])


def cover_surface(hulls: Sequence[tuple[np.ndarray, np.ndarray]], surface: np.ndarray,
                  tolerance_m: float = COVER_TOLERANCE_M) -> tuple[list, float]:
    """Convex parts grown to contain the points of ``surface`` (N,3) that lie outside all of them: each such point
    joins the part nearest to it (the largest plane distance, the exact distance's lower bound, is smallest) and
    the part becomes the hull of its vertices and its points. Returns (parts, the largest distance a point was
    outside, m; ≤ 0 when none was).

    Why: an approximate decomposition (V-HACD, CoACD) lies up to several millimetres inside the scanned surface in
    places, so a finger resting on the parts (in MuJoCo, in the mapping) is that deep in the object itself."""
    P = np.ascontiguousarray(surface, dtype=float)
    planes = [_planes(V, F) for V, F in hulls]
    n = np.ascontiguousarray(np.vstack([pn for pn, _ in planes]))
    d = np.ascontiguousarray(np.concatenate([pd for _, pd in planes]))
    start = np.concatenate([[0], np.cumsum([len(pd) for _, pd in planes])]).astype(np.int32)
    # exact where ≤ the tolerance, a lower bound above it: enough to find the points no part contains
    sd = _core.convex_distance_below(P, n, d, start, float(tolerance_m))
    outside = np.flatnonzero(sd > tolerance_m)
    if not len(outside):
        return list(hulls), float(sd.max(initial=-np.inf))
    Q = np.ascontiguousarray(P[outside])
    per_part = np.stack([_core.convex_distance_and_normal(Q, pn, pd, np.array([0, len(pd)], np.int32))[0]
                         for pn, pd in planes], axis=1)
    nearest = np.argmin(per_part, axis=1)
    out = list(hulls)
    for k in np.unique(nearest):
        out[k] = _hull_part(np.vstack([hulls[k][0], Q[nearest == k]]))
    return out, float(per_part.min(1).max())


def _surface_points(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """A mesh's vertices, edge midpoints and face centroids: a triangle whose corners fall on different parts
    bulges out of both between them."""
    T = V[F]
    mid = np.concatenate([(T[:, 0] + T[:, 1]), (T[:, 1] + T[:, 2]), (T[:, 2] + T[:, 0])]) / 2
    return np.vstack([V, mid, T.mean(1)])


def _decomposition(raw_parts, method: str, source: str, visual, warns: list[str]) -> ConvexDecomposition:
    """The checked parts' hulls and their mass properties; an approximate decomposition of a mesh that is also
    given (``visual``) grown to contain the mesh's vertices (:func:`cover_surface`)."""
    if not raw_parts:
        raise ObjectError(f"{source}: the collision file has no parts with faces")
    for V, F in raw_parts:
        if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
            raise ObjectError(f"{source}: a part's vertices must be a finite (k,3) array, got {V.shape}")
    _check_units(np.vstack([p[0] for p in raw_parts]), source)
    hulls = [_hull_part(V) for V, _ in raw_parts]
    grown = 0.0
    if visual is not None and method in APPROXIMATE_METHODS and len(hulls) > 1:
        hulls, grown = cover_surface(hulls, _surface_points(*visual))
        if grown > COVER_TOLERANCE_M:
            warns.append(f"{source}: the {method} parts grown by up to {1000 * grown:.1f} mm to contain the mesh's "
                         "surface")
    vol, com, inertia = mass_properties_per_density(hulls)
    parts = tuple((read_only(V), read_only(F, np.int32)) for V, F in hulls)
    vis = None if visual is None else (read_only(visual[0]), read_only(visual[1], np.int32))
    return ConvexDecomposition(parts, method, source, vol, read_only(com), read_only(inertia), vis, tuple(warns),
                               max(grown, 0.0))


def _check_units(V: np.ndarray, source: str) -> None:
    ext = float(np.linalg.norm(V.max(0) - V.min(0)))
    if ext > MAX_EXTENT_M:
        raise ObjectError(
            f"{source}: the object spans {ext:.1f} (bounding-box diagonal): meshes must be in metres; "
            "this looks like millimetres (scale by 0.001)"
        )
    if not ext > 1e-4:
        raise ObjectError(f"{source}: the object has no extent ({ext:.2e} m): an empty or degenerate mesh")
