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

from collections.abc import Mapping, Sequence

import coal
import numpy as np
import pinocchio as pin

from .problem import Sphere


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
    """Spheres covering the hand's collision geometry (see the module doc)."""
    model = hand.model
    link_finger = finger_of_links(hand, fingers or {})
    out: list[Sphere] = []
    cover: dict[str, list[np.ndarray]] = {}  # link -> points bounding its geometry (frame coordinates)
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
        for c, r in local:
            off = R @ c + t
            out.append(Sphere(frame.name, tuple(float(v) for v in off), float(r), link_finger.get(frame.name),
                              frame.name))
    if merge_finger_links:
        out = _merge_finger_links(out, spacing, max_per_axis, {k: np.vstack(v) for k, v in cover.items()})
    return tuple(out)


# unit directions on which sphere surfaces are sampled to bound a link: the axes and the cube diagonals
_COVER_DIRS = np.vstack([np.eye(3), -np.eye(3),
                         np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) / np.sqrt(3)])


def _box_grid(sps: list[Sphere], per_side: int) -> list[Sphere]:
    """Spheres on the mid-plane of the oriented bounding box of a link's spheres (radius: half its thickness)."""
    import trimesh

    dirs = np.vstack([np.eye(3), -np.eye(3)])
    pts = np.vstack([np.asarray(sp.offset) + sp.radius * dirs for sp in sps])
    if len(sps) <= per_side:
        return sps
    T, ext = trimesh.bounds.oriented_bounds(pts)
    T_link_box = np.linalg.inv(T)
    thin = int(np.argmin(ext))
    r = 0.5 * float(ext[thin])
    axes = [a for a in range(3) if a != thin]
    grids = [np.linspace(-max(ext[a] / 2 - r, 0), max(ext[a] / 2 - r, 0), per_side) for a in axes]
    out = []
    for u in grids[0]:
        for v in grids[1]:
            c = np.zeros(3)
            c[axes[0]], c[axes[1]] = u, v
            p = T_link_box[:3, :3] @ c + T_link_box[:3, 3]
            out.append(Sphere(sps[0].frame, tuple(float(x) for x in p), r, None, sps[0].link))
    return out


def _merge_finger_links(spheres: list[Sphere], spacing: float, max_per_axis: int,
                        cover: dict[str, np.ndarray]) -> list[Sphere]:
    """Replace the spheres of each finger link by a chain along the link's smallest enclosing capsule.

    Finger links are long and round, so one capsule per link covers them with few spheres (the compiled
    penetration term grows with spheres × object planes); palms and other links become a grid on their
    oriented bounding box. ``cover`` holds points bounding each link's real geometry (box corners, sampled
    sphere/capsule surfaces, mesh vertices), so the capsule encloses the geometry, not just its spheres.
    """
    from hands.robot.builtin.fit import fit_capsule

    dirs = np.vstack([np.eye(3), -np.eye(3), np.zeros((1, 3))])
    by_link: dict[str, list[Sphere]] = {}
    palm: dict[str, list[Sphere]] = {}
    out: list[Sphere] = []
    for sp in spheres:
        (palm if sp.finger is None else by_link).setdefault(sp.link, []).append(sp)
    for link, sps in palm.items():
        out += _box_grid(sps, max_per_axis + 1)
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


def _mesh_vertices(geom) -> np.ndarray | None:
    for attr in ("vertices",):
        fn = getattr(geom, attr, None)
        if fn is not None:
            try:
                v = np.asarray(fn() if callable(fn) else fn, float)
                if v.ndim == 2 and v.shape[1] == 3 and len(v):
                    return v
            except Exception:  # noqa: BLE001 - Coal exposes vertices differently per geometry type
                pass
    try:
        n = geom.num_vertices
        return np.array([geom.vertices(i) for i in range(n)], float)
    except Exception:  # noqa: BLE001
        return None
