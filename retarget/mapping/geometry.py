"""Robot collision geometry as spheres attached to links, for the mapping's penetration and self-collision terms.

A capsule (radius r, half-length h) is a chain of spheres of radius r spaced at most ``spacing`` apart along its
axis, at most ``max_per_axis`` of them (their union is inside the capsule and misses at most r − √(r² − (s/2)²)
of it between spheres); a sphere is itself; a box becomes a grid of spheres of radius ½·(smallest side) across its
largest face (at most ``max_per_axis`` per side); a cylinder a chain like a capsule of the same radius; a mesh
(vendor URDFs) a farthest-point subsample of its vertices with radius 0. The budget keeps the compiled
penetration term small (a few hundred planes × spheres); the validation layer measures penetration exactly. Each sphere records the finger its link belongs to (from the description's finger joints), which the
self-collision term uses to pair spheres of different fingers only.
"""
from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
import trimesh

from hands.robot.builtin.fit import fit_capsule
from hands.robot.meshes import primitive_mesh


@dataclass(frozen=True)
class Sphere:
    """A collision sphere on link frame ``frame``: centre ``offset`` (m, in that frame), ``radius`` (m), the finger
    its link belongs to (None: palm), the link's name."""

    frame: str
    offset: tuple[float, float, float]
    radius: float
    finger: str | None = None
    link: str = ""


def finger_of_links(hand, fingers: Mapping[str, Sequence[str]]) -> dict[str, str]:
    """link name -> finger, for every link downstream of a finger's first joint."""
    model = hand.model
    out: dict[str, str] = {}
    for finger, joints in fingers.items():
        if not joints:
            continue
        j0 = model.getJointId(joints[0])
        sub = set(model.subtrees[j0])
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint in sub:
                out[f.name] = finger
    return out


def _fps(points: np.ndarray, k: int) -> np.ndarray:
    if len(points) <= k:
        return points
    chosen = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]


def hand_spheres(
    hand,
    fingers: Mapping[str, Sequence[str]] | None = None,
    *,
    spacing: float = 0.015,
    mesh_points: int = 8,
    max_per_axis: int = 3,
    exclude_links: Sequence[str] = (),
    merge_finger_links: bool = True,
) -> tuple[Sphere, ...]:
    """Spheres covering the hand's collision geometry (see the module doc). Cached per hand and arguments: the
    capsule fits of merged finger links take seconds, and a new object on the same hand must not redo them."""
    key = (tuple((f, tuple(j)) for f, j in (fingers or {}).items()), float(spacing), int(mesh_points),
           int(max_per_axis), tuple(exclude_links), bool(merge_finger_links))
    per_hand = _SPHERES.setdefault(hand, {})
    if key not in per_hand:
        per_hand[key] = _hand_spheres(hand, fingers, spacing=spacing, mesh_points=mesh_points,
                                      max_per_axis=max_per_axis, exclude_links=exclude_links,
                                      merge_finger_links=merge_finger_links)
    return per_hand[key]


_SPHERES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _hand_spheres(hand, fingers, *, spacing, mesh_points, max_per_axis, exclude_links, merge_finger_links):
    model = hand.model
    link_finger = finger_of_links(hand, fingers or {})
    out: list[Sphere] = []
    cover: dict[str, list[np.ndarray]] = {}  # link -> points bounding its geometry (frame coordinates)
    surface: dict[str, list[np.ndarray]] = {}  # link -> points on its primitives' surfaces (frame coordinates)
    for g in hand.collision_model.geometryObjects:
        frame = model.frames[g.parentFrame]
        if frame.name in exclude_links:
            continue
        # GeometryObject.placement is relative to the parent joint; express it in the parent frame.
        M = frame.placement.inverse() * g.placement
        R, t = M.rotation, M.translation
        geom = g.geometry
        local: list[tuple[np.ndarray, float]] = []
        if isinstance(geom, (coal.Capsule, coal.Cylinder)):
            r, h = float(geom.radius), float(geom.halfLength)
            n = min(max_per_axis, max(2, int(np.ceil(2 * h / spacing)) + 1))
            local = [(np.array([0, 0, z]), r) for z in np.linspace(-h, h, n)]
        elif isinstance(geom, coal.Sphere):
            local = [(np.zeros(3), float(geom.radius))]
        elif isinstance(geom, coal.Box):
            half = np.asarray(geom.halfSide, float)
            thin = int(np.argmin(half))
            r = float(half[thin])
            axes = [a for a in range(3) if a != thin]
            step = max(spacing, 2 * r)
            grids = [np.linspace(-max(half[a] - r, 0), max(half[a] - r, 0),
                                 min(max_per_axis, max(1, int(np.ceil(2 * max(half[a] - r, 0) / step)) + 1)))
                     for a in axes]
            for u in grids[0]:
                for v in grids[1]:
                    c = np.zeros(3)
                    c[axes[0]], c[axes[1]] = u, v
                    local.append((c, r))
        else:
            verts = _mesh_vertices(geom)
            if verts is None:
                continue
            local = [(v, 0.0) for v in _fps(verts, mesh_points)]
            cover.setdefault(frame.name, []).append(verts @ R.T + t)
        if isinstance(geom, coal.Box):
            half = np.asarray(geom.halfSide, float)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
            cover.setdefault(frame.name, []).append(corners @ R.T + t)
        elif local:
            pts = np.vstack([c + r * _COVER_DIRS for c, r in local])
            cover.setdefault(frame.name, []).append(pts @ R.T + t)
        # palms only, and only where they are regridded (merge_finger_links)
        prim = primitive_mesh(geom) if merge_finger_links and link_finger.get(frame.name) is None else None
        if prim is not None:
            surface.setdefault(frame.name, []).append(_surface_grid(prim, 0.008) @ R.T + t)
        for c, r in local:
            off = R @ c + t
            out.append(Sphere(frame.name, tuple(float(v) for v in off), float(r), link_finger.get(frame.name),
                              frame.name))
    if merge_finger_links:
        out = _merge_finger_links(out, spacing, max_per_axis, {k: np.vstack(v) for k, v in cover.items()},
                                  {k: np.vstack(v) for k, v in surface.items()})
    return tuple(out)


# unit directions on which sphere surfaces are sampled to bound a link: the axes and the cube diagonals
_COVER_DIRS = np.vstack([np.eye(3), -np.eye(3),
                         np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) / np.sqrt(3)])


def _box_grid(sps: list[Sphere], per_side: int) -> list[Sphere]:
    """Spheres on the mid-plane of the oriented bounding box of a link's spheres (radius: half its thickness), at
    least ``per_side`` per side and at most 0.7 r apart."""
    dirs = np.vstack([np.eye(3), -np.eye(3)])
    pts = np.vstack([np.asarray(sp.offset) + sp.radius * dirs for sp in sps])
    if len(sps) <= per_side:
        return sps
    T, ext = trimesh.bounds.oriented_bounds(pts)
    T_link_box = np.linalg.inv(T)
    thin = int(np.argmin(ext))
    r = 0.5 * float(ext[thin])
    axes = [a for a in range(3) if a != thin]
    # centres at most 0.7 r apart (the faces then dip at most ~0.13 r between spheres), at most 8 per side; a
    # fixed count left 19 mm holes in the Inspire palm (measured against its exact geometry)
    grids = []
    for a in axes:
        span = max(ext[a] - 2 * r, 0.0)
        n = min(8, max(per_side if span > 0 else 1, int(np.ceil(span / (0.7 * r))) + 1)) if r > 0 else per_side
        grids.append(np.linspace(-span / 2, span / 2, n))
    out = []
    for u in grids[0]:
        for v in grids[1]:
            c = np.zeros(3)
            c[axes[0]], c[axes[1]] = u, v
            p = T_link_box[:3, :3] @ c + T_link_box[:3, 3]
            out.append(Sphere(sps[0].frame, tuple(float(x) for x in p), r, None, sps[0].link))
    return out


def _merge_finger_links(spheres: list[Sphere], spacing: float, max_per_axis: int,
                        cover: dict[str, np.ndarray], surface: dict[str, np.ndarray] | None = None) -> list[Sphere]:
    """Replace the spheres of each finger link by a chain along the link's smallest enclosing capsule.

    Finger links are long and round, so one capsule per link covers them with few spheres (the compiled
    penetration term grows with spheres × object planes); palms and other links become a grid on their
    oriented bounding box. ``cover`` holds points bounding each link's real geometry (box corners, sampled
    sphere/capsule surfaces, mesh vertices), so the capsule encloses the geometry, not just its spheres.
    """
    dirs = np.vstack([np.eye(3), -np.eye(3), np.zeros((1, 3))])
    by_link: dict[str, list[Sphere]] = {}
    palm: dict[str, list[Sphere]] = {}
    out: list[Sphere] = []
    for sp in spheres:
        (palm if sp.finger is None else by_link).setdefault(sp.link, []).append(sp)
    for link, sps in palm.items():
        grid = _box_grid(sps, max_per_axis + 1)
        out += grid + _uncovered_points(grid, (surface or {}).get(link))
    for link, sps in by_link.items():
        pts = np.vstack([np.asarray(sp.offset) + sp.radius * dirs for sp in sps])
        if link in cover:
            pts = np.vstack([pts, cover[link]])
        cap = fit_capsule(pts)
        a, b, r = np.asarray(cap.p0, float), np.asarray(cap.p1, float), float(cap.radius)
        # spheres at most 0.7 r apart: the chain then misses at most r(1 − √(1 − 0.35²)) ≈ 0.06 r of the capsule
        n = min(max_per_axis + 2, max(1, int(np.ceil(np.linalg.norm(b - a) / (0.7 * r))) + 1))
        for u in np.linspace(0, 1, n) if n > 1 else [0.5]:
            c = a + u * (b - a)
            out.append(Sphere(sps[0].frame, tuple(float(v) for v in c), r, sps[0].finger, link))
    return out


def _uncovered_points(spheres: list[Sphere], points: np.ndarray | None, slack: float = 1e-3,
                      min_gap: float = 0.015, max_points: int = 200) -> list[Sphere]:
    """Surface samples of a link's real primitives that its spheres miss by more than ``slack``, thinned to
    ``min_gap`` apart (farthest first, at most ``max_points``), as points (r = 0). A palm is a union of boxes and
    cylinders that one sphere grid cannot follow (the Inspire palm's grid missed 12–19 mm at its rim, measured
    against the exact geometry); these points close the gaps where they are. 15 mm apart, a convex object of
    radius R can reach between points at most (7.5 mm)²/(2R) deep (0.8 mm for the 35 mm mustard bottle)."""
    if points is None or not len(spheres):
        return []
    c = np.array([sp.offset for sp in spheres])
    r = np.array([sp.radius for sp in spheres])
    gap = (np.linalg.norm(points[:, None, :] - c[None], axis=2) - r[None]).min(axis=1)
    miss = points[gap > slack]
    if not len(miss):
        return []
    order = np.argsort(-gap[gap > slack])  # the deepest misses first
    chosen: list[np.ndarray] = []
    for p in miss[order]:
        if len(chosen) >= max_points:
            break
        if not chosen or np.min(np.linalg.norm(np.array(chosen) - p, axis=1)) >= min_gap:
            chosen.append(p)
    s0 = spheres[0]
    return [Sphere(s0.frame, tuple(float(v) for v in p), 0.0, None, s0.link) for p in chosen]



def _surface_grid(mesh, spacing: float) -> np.ndarray:
    """Deterministic surface samples, one per ``spacing``² of area (area-weighted, fixed seed), plus the vertices
    (a box's corners are where sphere grids miss most)."""
    n = max(8, int(np.ceil(mesh.area / spacing ** 2)))
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    return np.vstack([np.asarray(pts, float), np.asarray(mesh.vertices, float)])


def _mesh_vertices(geom) -> np.ndarray | None:
    for attr in ("vertices",):
        fn = getattr(geom, attr, None)
        if fn is not None:
            try:
                v = np.asarray(fn() if callable(fn) else fn, float)
                if v.ndim == 2 and v.shape[1] == 3 and len(v):
                    return v
            except (TypeError, ValueError, RuntimeError):
                # Coal exposes vertices differently per geometry type: BVH models need vertices(i) (TypeError
                # here), convex hulls return a list; the indexed form below handles the former
                pass
    try:
        n = geom.num_vertices
        return np.array([geom.vertices(i) for i in range(n)], float)
    except (AttributeError, TypeError, ValueError, RuntimeError):  # no vertex access: not a mesh geometry
        return None
