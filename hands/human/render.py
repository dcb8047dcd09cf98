"""Depth images of capsules seen by a pinhole camera (ray-capsule intersection in NumPy).

Camera convention (OpenCV): x right, y down, z forward; pixel (u, v) = (column, row), K = [[fx, 0, cx],
[0, fy, cy], [0, 0, 1]]; the depth image holds z (not the distance along the ray), 0 where nothing is
hit. Used to test RGB-D keypoint recovery on the hand model with known intrinsics.
"""
from __future__ import annotations

import numpy as np

from hands.errors import InputError


def check_intrinsics(K) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InputError(f"camera intrinsics K must be a finite (3, 3) matrix, got shape {K.shape}")
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0):
        raise InputError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    return K


def pixel_rays(uv, K) -> np.ndarray:
    """(..., 3) rays K^-1 [u, v, 1] (z component 1, so a point at depth z is z * ray)."""
    uv = np.asarray(uv, dtype=float)
    K = check_intrinsics(K)
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def project_points(points_cam, K) -> np.ndarray:
    """(..., 2) pixel coordinates (u, v) of camera-frame points (..., 3); InputError if any z <= 0."""
    p = np.asarray(points_cam, dtype=float)
    K = check_intrinsics(K)
    if np.any(p[..., 2] <= 0):
        raise InputError("points behind or on the camera plane (z <= 0) cannot be projected")
    q = p @ K.T
    return q[..., :2] / q[..., 2:3]


def ray_capsule_depth(rays: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Entry parameter t (N, C) of rays o + t*rays from the origin into capsules [a, b] of radius r.

    ``rays`` (N, 3) need not be unit: with z component 1, t is the depth z. inf where there is no hit
    (or the origin is inside). The cylinder is solved in closed form, the end spheres likewise; the
    entry is the smallest positive root over the parts.
    """
    d = rays[:, None, :]  # (N, 1, 3)
    ba = (b - a)[None]  # (1, C, 3)
    oa = -a[None]
    baba = np.sum(ba * ba, -1)
    bard = np.sum(ba * d, -1)
    baoa = np.sum(ba * oa, -1)
    rdoa = np.sum(d * oa, -1)
    oaoa = np.sum(oa * oa, -1)
    rdrd = np.sum(d * d, -1)
    r2 = (r * r)[None]
    t_best = np.full(bard.shape, np.inf)
    # Cylinder: |(o + t d - a) x ba|^2 = r^2 |ba|^2, restricted to the segment's span.
    qa = baba * rdrd - bard ** 2
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa ** 2 - r2 * baba
    h = qb ** 2 - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-qb - np.sqrt(np.where(h >= 0, h, np.nan))) / qa
        y = baoa + t * bard
        ok = (h >= 0) & (qa > 1e-18) & (t > 0) & (y > 0) & (y < baba)
        t_best = np.where(ok, t, t_best)
        for centre in (a, b):
            oc = -centre[None]
            b2 = np.sum(d * oc, -1)
            c2 = np.sum(oc * oc, -1) - r2
            h2 = b2 ** 2 - rdrd * c2
            ts = (-b2 - np.sqrt(np.where(h2 >= 0, h2, np.nan))) / rdrd
            ok = (h2 >= 0) & (ts > 0)
            t_best = np.where(ok, np.minimum(t_best, ts), t_best)
    return t_best


def render_depth(segments, radii, K, width: int, height: int, chunk: int = 8192):
    """(depth (H, W) m, label (H, W) capsule index or -1) of capsules (C, 2, 3) in the camera frame.

    Only the pixels inside the capsules' projected bounding box are traced.
    """
    seg = np.asarray(segments, dtype=float)
    rad = np.asarray(radii, dtype=float)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3) or rad.shape != (seg.shape[0],):
        raise InputError(f"segments must be (C, 2, 3) with radii (C,), got {seg.shape} and {rad.shape}")
    K = check_intrinsics(K)
    depth = np.zeros((height, width))
    label = np.full((height, width), -1, dtype=int)
    ends = seg.reshape(-1, 3)
    if np.any(ends[:, 2] - np.repeat(rad, 2) <= 0):
        raise InputError("every capsule must be in front of the camera (z - radius > 0)")
    # Bounding box: project each end's sphere conservatively (the radius scaled at the sphere's front).
    uv = project_points(ends, K)
    margin = np.repeat(rad, 2) * max(K[0, 0], K[1, 1]) / (ends[:, 2] - np.repeat(rad, 2))
    u0 = int(max(0, np.floor(np.min(uv[:, 0] - margin))))
    u1 = int(min(width - 1, np.ceil(np.max(uv[:, 0] + margin))))
    v0 = int(max(0, np.floor(np.min(uv[:, 1] - margin))))
    v1 = int(min(height - 1, np.ceil(np.max(uv[:, 1] + margin))))
    if u1 < u0 or v1 < v0:
        return depth, label
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    pix = np.stack([uu.ravel(), vv.ravel()], axis=-1).astype(float)
    rays = pixel_rays(pix, K)
    a, b = seg[:, 0], seg[:, 1]
    zs = np.empty(len(pix))
    ls = np.empty(len(pix), dtype=int)
    for s in range(0, len(pix), chunk):
        t = ray_capsule_depth(rays[s:s + chunk], a, b, rad)
        k = np.argmin(t, axis=1)
        tk = t[np.arange(len(k)), k]
        zs[s:s + chunk] = np.where(np.isfinite(tk), tk, 0.0)
        ls[s:s + chunk] = np.where(np.isfinite(tk), k, -1)
    depth[v0:v1 + 1, u0:u1 + 1] = zs.reshape(uu.shape)
    label[v0:v1 + 1, u0:u1 + 1] = ls.reshape(uu.shape)
    return depth, label
