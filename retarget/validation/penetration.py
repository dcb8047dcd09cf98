"""Penetration of the hand into the object: maximum depth (mm) and intersection volume (cm³).

Depth: the maximum of −sd_object over the hand's collision geometry, sampled on its surface (2 mm spacing by
default, :mod:`.hand_geometry`) and, where a geometry penetrates, on the voxel centres of its intersection with
the object (so a link buried in the object reports its deepest point, not only its surface). sd is the exact
signed distance of :class:`transfer.objects.ToolObject` (winding-number sign: valid on open scans).

Volume: voxel intersection on a world-aligned lattice of pitch ``voxel`` (1 mm default): lattice centres inside
at least one penetrating hand geometry (analytic tests for primitives, winding number for meshes) AND inside
the object (winding number > ½), counted once even where hand geometries overlap; volume = count · voxel³.
Its discretisation error is measured in tests/retarget/validation/test_validation_checks.py (sphere caps against
their analytic volume, and the convergence as the voxel shrinks). A geometry is tested for volume only when one of its surface samples is
inside the object: an object feature thinner than the sample spacing that pierces a link is missed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ValidationInputError
from .hand_geometry import DEFAULT_SAMPLE_SPACING, samples_near_object

DEFAULT_VOXEL = 0.001  # m
MAX_VOXELS = 4_000_000


@dataclass(frozen=True)
class PenetrationResult:
    """Penetration of one grasp. ``max_depth_m`` ≥ 0 (0: no hand point inside the object)."""

    max_depth_m: float
    deepest_link: str | None
    deepest_point: np.ndarray | None  # (3,) world
    volume_m3: float
    voxel_m: float
    n_voxels: int
    sample_spacing_m: float
    depth_per_link_m: dict = field(default_factory=dict)  # links that penetrate -> depth (m)
    volume_per_link_m3: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.deepest_point is not None:
            p = np.array(self.deepest_point, dtype=float)
            p.setflags(write=False)
            object.__setattr__(self, "deepest_point", p)

    @property
    def max_depth_mm(self) -> float:
        return self.max_depth_m * 1000.0

    @property
    def volume_cm3(self) -> float:
        return self.volume_m3 * 1e6

    def to_dict(self) -> dict:
        return {
            "max_penetration_mm": round(self.max_depth_mm, 4), "penetration_volume_cm3": round(self.volume_cm3, 5),
            "penetration_deepest_link": self.deepest_link, "penetration_voxel_mm": self.voxel_m * 1000,
            "penetration_depth_per_link_mm": {k: round(v * 1000, 3) for k, v in self.depth_per_link_m.items()},
        }


def _lattice_in_box(lo: np.ndarray, hi: np.ndarray, h: float) -> np.ndarray:
    """Integer lattice indices (N,3) of the centres (i + ½)·h inside [lo, hi]."""
    a = np.ceil(lo / h - 0.5).astype(np.int64)
    b = np.floor(hi / h - 0.5).astype(np.int64)
    if np.any(b < a):
        return np.zeros((0, 3), dtype=np.int64)
    n = b - a + 1
    if np.prod(n) > MAX_VOXELS:
        raise ValidationInputError(
            f"penetration volume: {int(np.prod(n))} voxels of {h * 1000:g} mm in one link's box (limit {MAX_VOXELS});"
            " pass a coarser voxel="
        )
    axes = [a[i] + np.arange(n[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def penetration(hand, q, T_world_wrist, obj, T_world_object=None, *, voxel: float = DEFAULT_VOXEL,
                sample_spacing: float = DEFAULT_SAMPLE_SPACING, samples=None) -> PenetrationResult:
    """Maximum penetration depth and intersection volume of the hand at (q, T_world_wrist) and the object.
    ``samples``: this grasp's :func:`retarget.validation.contacts.near_samples` at the same spacing, if already
    computed (the contact check's: its extra geometries lie outside the object's box, and its distances are exact
    wherever they are ≤ 0, all this check reads)."""
    if not (np.isfinite(voxel) and 1e-4 <= voxel <= 0.01):
        raise ValidationInputError(f"voxel size must be in 0.1 mm .. 1 cm (metres), got {voxel}")
    if samples is not None and samples.sample_spacing == sample_spacing:
        geo, poses, lo, hi, pts, gid, sd = (samples.geo, samples.poses, samples.lo, samples.hi, samples.points,
                                            samples.gid, samples.sd)
    else:
        geo, poses, lo, hi, pts, gid = samples_near_object(hand, q, T_world_wrist, obj, T_world_object, 0.0,
                                                           sample_spacing)
        # only sd < 0 is used below: points outside the hull (sd > 0 for sure) are not queried exactly
        sd = obj.signed_distance_below(pts, 0.0, T_world_object) if len(pts) else np.zeros(0)
    depth_link: dict[str, float] = {}
    for g in np.unique(gid[sd < 0]) if len(sd) else []:
        link = geo.shapes[g].link
        depth_link[link] = max(depth_link.get(link, 0.0), float(-sd[gid == g].min()))
    best_depth, best_link, best_point = 0.0, None, None
    if len(sd) and sd.min() < 0:
        j = int(np.argmin(sd))
        best_depth, best_link, best_point = float(-sd[j]), geo.shapes[gid[j]].link, pts[j]

    # voxel intersection of the penetrating geometries with the object
    cand = sorted({int(g) for g in gid[sd < 0]}) if len(sd) else []
    keys, owner = [], []
    for g in cand:
        s, T = geo.shapes[g], poses[g]
        corners = np.array(s.mesh.bounds)
        box = np.array([[x, y, z] for x in corners[:, 0] for y in corners[:, 1] for z in corners[:, 2]])
        wb = box @ T[:3, :3].T + T[:3, 3]
        glo, ghi = np.maximum(wb.min(0), lo), np.minimum(wb.max(0), hi)
        idx = _lattice_in_box(glo, ghi, voxel)
        if len(idx) == 0:
            continue
        c_world = (idx + 0.5) * voxel
        inside = s.contains((c_world - T[:3, 3]) @ T[:3, :3])
        keys.append(idx[inside])
        owner.append(np.full(int(inside.sum()), g))
    volume, n_vox, vol_link = 0.0, 0, {}
    if keys:
        allk = np.concatenate(keys)
        allo = np.concatenate(owner)
        uk, first = np.unique(allk, axis=0, return_index=True)
        centres = (uk + 0.5) * voxel
        inside = obj.contains(centres, T_world_object)
        n_vox = int(inside.sum())
        volume = n_vox * voxel**3
        for g, cnt in zip(*np.unique(allo[first][inside], return_counts=True)):
            link = geo.shapes[g].link
            vol_link[link] = vol_link.get(link, 0.0) + cnt * voxel**3
        if n_vox:
            sdv = obj.signed_distance(centres[inside], T_world_object)
            j = int(np.argmin(sdv))
            if -sdv[j] > best_depth:
                best_depth, best_point = float(-sdv[j]), centres[inside][j]
                best_link = geo.shapes[allo[first][inside][j]].link
            for g in np.unique(allo[first][inside]):
                link = geo.shapes[g].link
                m = allo[first][inside] == g
                depth_link[link] = max(depth_link.get(link, 0.0), float(-sdv[m].min()))
    return PenetrationResult(
        max_depth_m=best_depth, deepest_link=best_link, deepest_point=best_point, volume_m3=volume, voxel_m=voxel,
        n_voxels=n_vox, sample_spacing_m=sample_spacing, depth_per_link_m=depth_link, volume_per_link_m3=vol_link,
    )
