"""Fitting one primitive (capsule or box) to a vendor mesh's vertices, in the link frame.

Both candidates enclose every vertex of the mesh (so of its convex hull): the capsule is the smallest one found by
Nelder–Mead over its axis direction and offset, started from each principal axis of the hull surface; the box is
trimesh's minimum-volume oriented bounding box. The smaller volume wins (ties go to the capsule, which the capsule
distance kernel handles). Tightness is reported as the primitive's volume over the hull's. The result is rounded
to table resolution (1 µm, 1 µrad) and grown by 2 µm so it still encloses every vertex.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.optimize import minimize

from ...errors import InputError
from .primitives import Box, Capsule, Primitive, matrix_to_rpy


@dataclass(frozen=True)
class FitResult:
    """The chosen primitive and how it came about (volumes in m³)."""

    primitive: Primitive
    n_points: int
    hull_volume: float
    capsule_volume: float
    box_volume: float
    covered_inside: float  # fraction of the points inside the (rounded) primitive

    @property
    def volume_ratio(self) -> float:
        return self.primitive.volume / self.hull_volume if self.hull_volume > 0 else float("inf")


def _basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def enclosing_capsule(points: np.ndarray, origin: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Smallest capsule with axis line (origin, u) holding every point: segment ends a, b and radius R.

    R = max ρᵢ (distance of point i to the line); with sᵢ = √(R² − ρᵢ²) the half-chord of the end sphere at
    point i, the segment is [t₀, t₁] with t₀ = minᵢ(tᵢ + sᵢ), t₁ = maxᵢ(tᵢ − sᵢ) along u: the shortest one whose
    end spheres still reach every point beyond it. If t₀ > t₁ the capsule degenerates to a sphere.
    """
    # np.linalg.norm's own arithmetic, spelt out: the capsule search calls this ~10⁴ times per hand, where
    # norm's argument checks cost more than its sums
    rel = points - origin
    t = rel @ u
    d = rel - t[:, None] * u
    rho = np.sqrt(np.add.reduce(d * d, axis=1))
    R = float(rho.max())
    s = np.sqrt(np.maximum(R * R - rho * rho, 0.0))
    t0, t1 = float((t + s).min()), float((t - s).max())
    if t0 > t1:
        m = 0.5 * (t0 + t1)
        c = origin + m * u
        return c, c, float(np.linalg.norm(points - c, axis=1).max())
    return origin + t0 * u, origin + t1 * u, R


def _capsule_volume(a: np.ndarray, b: np.ndarray, r: float) -> float:
    d = b - a
    return float(np.pi * r * r * math.sqrt(d.dot(d)) + 4.0 / 3.0 * np.pi * r**3)  # |b - a| as np.linalg.norm


def fit_capsule(points: np.ndarray, *, starts: np.ndarray | None = None) -> Capsule:
    """Smallest-volume enclosing capsule (local search over direction and offset from each start axis)."""
    points = np.asarray(points, float)
    centre = 0.5 * (points.min(0) + points.max(0))
    if starts is None:
        starts = np.linalg.svd(points - points.mean(0), full_matrices=False)[2]
    best = None
    for u0 in starts:
        u0 = u0 / np.linalg.norm(u0)
        e1, e2 = _basis(u0)

        def unpack(x):
            u = u0 + x[0] * e1 + x[1] * e2
            return centre + x[2] * e1 + x[3] * e2, u / math.sqrt(u.dot(u))

        v0 = _capsule_volume(*enclosing_capsule(points, *unpack(np.zeros(4))))

        def volume(x):  # relative to the start, so the tolerances mean the same for every link size
            return _capsule_volume(*enclosing_capsule(points, *unpack(x))) / v0

        res = minimize(volume, np.zeros(4), method="Nelder-Mead",
                       options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000, "initial_simplex": _simplex()})
        if best is None or res.fun * v0 < best[0]:
            best = (res.fun * v0, enclosing_capsule(points, *unpack(res.x)))
    a, b, r = best[1]
    return Capsule(tuple(map(float, a)), tuple(map(float, b)), float(r))


def _simplex() -> np.ndarray:
    # direction steps ~0.3 rad, offset steps 2 mm: the scale of a finger link
    return np.vstack([np.zeros(4), np.diag([0.3, 0.3, 0.002, 0.002])])


def fit_box(points: np.ndarray) -> Box:
    """Minimum-volume oriented bounding box (trimesh.bounds.oriented_bounds, exact on the convex hull)."""
    to_origin, extents = trimesh.bounds.oriented_bounds(np.asarray(points, float))
    T = np.linalg.inv(to_origin)
    return Box(tuple(map(float, T[:3, 3])), tuple(map(float, extents)), matrix_to_rpy(T[:3, :3]))


# Tables store fits at 1 µm / 1 µrad: rounding moves a surface by < 0.9 µm (+0.1 µm from the angles over a
# 0.1 m part), so growing radii and half-sizes by 2 µm keeps every vertex enclosed.
DECIMALS, GROW = 6, 2e-6


def _round(v) -> tuple[float, ...]:
    return tuple(round(float(x), DECIMALS) + 0.0 for x in v)  # nearest double to the decimal; no -0.0


def rounded(p: Primitive) -> Primitive:
    """The primitive at table resolution, grown just enough to still enclose what it enclosed."""
    if isinstance(p, Capsule):
        return Capsule(_round(p.p0), _round(p.p1), _round([p.radius + GROW])[0], p.note)
    if isinstance(p, Box):
        return Box(_round(p.center), _round(np.asarray(p.size) + 2 * GROW), _round(p.rpy), p.note)
    raise TypeError(f"fits are capsules or boxes, got {type(p).__name__}")


def fit_primitive(points: np.ndarray, kind: str = "auto", note: str = "") -> FitResult:
    """Fit a capsule, a box, or (``auto``) whichever encloses the points with less volume."""
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise InputError(f"need an (N>=4, 3) array of mesh vertices in metres, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise InputError("mesh vertices contain NaN or inf")
    if kind not in ("auto", "capsule", "box"):
        raise InputError(f"primitive kind must be one of auto, capsule, box; got {kind!r}")
    hull = trimesh.convex.convex_hull(points)
    hv = np.asarray(hull.vertices)
    # PCA on even surface samples, not on raw vertices, so dense mesh regions do not tilt the axis
    samples = trimesh.sample.sample_surface(hull, 4000, seed=0)[0] if hull.area > 0 else hv
    starts = np.linalg.svd(samples - samples.mean(0), full_matrices=False)[2]
    cap = fit_capsule(hv, starts=starts) if kind in ("auto", "capsule") else None
    box = fit_box(hv) if kind in ("auto", "box") else None
    cv = cap.volume if cap else float("inf")
    bv = box.volume if box else float("inf")
    chosen = cap if cv <= bv else box
    chosen = rounded(type(chosen)(**{**chosen.__dict__, "note": note}))
    inside = float(np.mean(chosen.signed_distance(points) <= 0.0))
    return FitResult(chosen, len(points), float(abs(hull.volume)), cv, bv, inside)
