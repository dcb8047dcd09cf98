"""RGB-D capture: 3-D keypoints in the camera frame from 2-D pixel keypoints, a depth image and K.

Back-projection of pixel (u, v) at depth z: p = z K^-1 [u, v, 1] (OpenCV camera, z forward).

Robust depth read (:func:`read_depth`): the valid depths (finite, inside ``depth_range``) in a
(2w+1)^2 window around the pixel; holes are skipped, and at an edge, where the window mixes the
keypoint's surface with what lies behind or in front of it, only the surface of the keypoint's own pixel
is kept: the values within ``foreground_band`` of the nearest valid samples. A least-squares plane
through them, evaluated at the keypoint's sub-pixel position, is the read (it averages noise and does
not round the pixel). No valid value -> the keypoint is invalid, with the reason recorded.

Keypoints lie inside the hand: the depth read at a keypoint's pixel is the skin in front of it.
``surface_offset`` sets how far behind the skin, along the viewing ray, the keypoint is placed:
    "capsule" (default)  the keypoint is placed where the viewing ray first enters the capsules of the
                         hand model that meet at it exactly at the skin read (bisection along the ray,
                         the neighbours at their current estimates, ``iterations`` Gauss-Seidel sweeps);
                         exact when the keypoint's own joint is what the camera sees there. Where it is
                         not (a bone runs towards the camera and hides the joint, or the bone to the
                         parent comes out more than ``length_tolerance`` off the model's length: another
                         finger in front), the keypoint is put on its ray one model bone length behind
                         its parent, and flagged (``over_joint`` False, ``from_bone_length`` True);
    "radius"             the capsule radius at the keypoint (right for a ray perpendicular to the bone);
    a float or (21,)     metres, given by the caller (0 gives the skin points).

Palm centre (UniFucGrasp): its pixel is the mean of the wrist and four MCP pixels; the palm is flat and
seen whole, so its depth is read with a wider window and placed ``palm_offset`` (default: the palm
capsules' radius) behind the skin. It replaces the wrist in the palm normal n = (p_ring - p_palm) x
(p_index - p_palm), returned with the keypoints; with ``wrist="palm_plane"`` the wrist keypoint is
moved along its viewing ray to the model's height over the plane through p_palm normal to n, for
captures where the wrist's own depth (at the hand's border, often on the sleeve) cannot be trusted.
The model used (radii, bone lengths) is ``model`` scaled by ``global_scale``: the template hand by
default, a fitted subject's (HumanHandModel(template_bone_lengths=fit.bone_lengths, ...)) for best
results. Occlusion by other fingers or objects is only detected through the bone lengths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.errors import InputError, UnknownNameError

from ._ops import NP
from .frames import palm_normal
from .model import BONES, CAPSULES, HumanHandModel, keypoint_radii
from .render import check_intrinsics, pixel_rays, ray_capsule_depth

SURFACE_OFFSETS = ("capsule", "radius")
WRIST_MODES = ("depth", "palm_plane")


@dataclass(frozen=True)
class RGBDKeypoints:
    """positions (21, 3) m camera frame (NaN where invalid); surface (21, 3) the skin points read;
    depth_read (21,) m; valid (21,); reasons (21,) "" or why a keypoint is invalid; palm_centre (3,);
    palm_normal (3,) unit, n of UniFucGrasp (out of the back of a right hand); offsets (21,) m used;
    over_joint (21,) True where, in the recovered geometry, the skin seen at the keypoint's pixel lies
    over the keypoint's own joint (within 1.5 radii of it along the bone). False means the camera sees
    a bone running towards the keypoint (or another part of the hand): the depth then does not fix the
    keypoint; from_bone_length (21,) True where the keypoint was then placed on its ray one model bone
    length from its parent instead (also when the skin gave a bone more than ``length_tolerance`` off
    the model's length: another finger in front)."""

    positions: np.ndarray
    surface: np.ndarray
    depth_read: np.ndarray
    valid: np.ndarray
    reasons: tuple[str, ...]
    palm_centre: np.ndarray
    palm_normal: np.ndarray
    offsets: np.ndarray
    over_joint: np.ndarray
    from_bone_length: np.ndarray


def read_depth(depth, uv, window: int = 2, foreground_band: float = 0.01,
               depth_range: tuple[float, float] = (0.05, 10.0)):
    """(z (N,), ok (N,), reasons tuple): robust depth (m) at sub-pixel positions uv (N, 2).

    In the (2w+1)^2 window: valid values only (holes skipped), then only the surface of the keypoint's
    own pixel (within ``foreground_band`` of the valid samples nearest to it, so that an edge mixes in
    neither the background nor an occluder), then a
    least-squares plane z = a + b du + c dv evaluated at the keypoint's sub-pixel position (one pass
    rejecting residuals beyond 3 robust sigmas); with fewer than 6 samples, their median.
    """
    D = np.asarray(depth, dtype=float)
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    H, W = D.shape
    z = np.full(len(uv), np.nan)
    ok = np.zeros(len(uv), dtype=bool)
    reasons = []
    for n, (u, v) in enumerate(uv):
        if not (np.isfinite(u) and np.isfinite(v)):
            reasons.append("pixel is NaN")
            continue
        c, r = int(round(u)), int(round(v))
        if not (0 <= c < W and 0 <= r < H):
            reasons.append(f"pixel ({u:.1f}, {v:.1f}) outside the {W}x{H} image")
            continue
        r0, c0 = max(0, r - window), max(0, c - window)
        patch = D[r0:r + window + 1, c0:c + window + 1]
        vv, uu = np.mgrid[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]]
        keep = np.isfinite(patch) & (patch >= depth_range[0]) & (patch <= depth_range[1])
        if not keep.any():
            reasons.append(f"no valid depth within {window} px (hole)")
            continue
        vals, du, dv = patch[keep], uu[keep] - u, vv[keep] - v
        # The surface the keypoint's own pixel sees: the samples near the closest valid ones' depth.
        d2 = du ** 2 + dv ** 2
        ref = np.median(vals[d2 <= d2.min() + 1e-9])
        same = np.abs(vals - ref) <= foreground_band
        vals, du, dv = vals[same], du[same], dv[same]
        z[n], ok[n] = _plane_at_centre(vals, du, dv), True
        reasons.append("")
    return z, ok, tuple(reasons)


def _plane_at_centre(vals, du, dv) -> float:
    if vals.size < 6:
        return float(np.median(vals))
    A = np.stack([np.ones_like(du), du, dv], axis=1)
    keep = np.ones(vals.size, dtype=bool)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(A[keep], vals[keep], rcond=None)
        res = vals - A @ coef
        sigma = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        new = np.abs(res) <= max(3 * sigma, 1e-5)
        if new.sum() < 6 or np.array_equal(new, keep):
            break
        keep = new
    return float(coef[0])


def _offset_behind_skin(k, s_dist, unit_k, pos, ia, ib, radii, max_extra: float = 0.12, steps: int = 40):
    """Distance o behind the skin point (at s_dist along the unit ray) at which keypoint k sits.

    The keypoint's capsules (their other ends at the current estimates) must be first entered by the
    ray exactly at the skin: entry(o) = s_dist. Below o = max radius the keypoint's own end sphere
    would stick out in front of the skin, so the smallest root is searched by bisection on
    [r_max, r_max + max_extra]; it is r_max when the sphere is what the camera sees.
    """
    r_max = float(np.max(radii))
    ray = unit_k[None]

    def entry(o):
        x = pos.copy()
        x[k] = (s_dist + o) * unit_k
        return float(np.min(ray_capsule_depth(ray, x[ia], x[ib], radii)[0]))

    tol = 1e-7
    if entry(r_max) >= s_dist - tol:
        return r_max
    lo, hi = r_max, r_max + max_extra
    if entry(hi) < s_dist - tol:
        return r_max  # no consistent placement (occluded by its own neighbours' estimates): keep the sphere
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if entry(mid) >= s_dist - tol:
            hi = mid
        else:
            lo = mid
    return hi


_CA = np.array([c[1] for c in CAPSULES])
_CB = np.array([c[2] for c in CAPSULES])
_PALM_CAPS = np.array([i for i, c in enumerate(CAPSULES)
                       if c[0].startswith("palm") or (c[1] == 0)])  # wrist-to-CMC/MCP rays and the MCP row
_PALM_CAPS_A, _PALM_CAPS_B = _CA[_PALM_CAPS], _CB[_PALM_CAPS]


def _over_joint(surface, pos, ok, cap_r, reach: float = 1.5) -> np.ndarray:
    """(21,) whether each skin point lies over its keypoint's joint (see RGBDKeypoints.over_joint)."""
    out = np.zeros(21, dtype=bool)
    for k in np.flatnonzero(ok):
        caps = np.flatnonzero(((_CA == k) | (_CB == k)) & ok[_CA] & ok[_CB])
        if caps.size == 0:
            continue
        a, b = pos[_CA[caps]], pos[_CB[caps]]
        ab = b - a
        t = np.clip(np.sum((surface[k] - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0, 1)
        foot = a + t[:, None] * ab
        gap = np.linalg.norm(surface[k] - foot, axis=-1) - cap_r[caps]  # distance of the skin to each surface
        c = int(np.argmin(np.abs(gap)))
        out[k] = np.linalg.norm(foot[c] - pos[k]) <= reach * float(np.max(cap_r[caps]))
    return out


_CHAINS = ((0, 1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20))


def _chain_lengths(model, global_scale, chain):
    by_pair = {(i, j): b for b, (_, i, j) in enumerate(BONES)}
    return [model.template_bone_lengths[by_pair[(i, j)]] * global_scale for i, j in zip(chain[:-1], chain[1:])]


def _ray_sphere_behind(unit, centre, radius, skin_dist):
    """Smallest distance t >= skin_dist along a unit ray with |t unit - centre| = radius, or None."""
    b = float(unit @ centre)
    disc = b * b - float(centre @ centre) + radius * radius
    if disc < 0:
        return None
    roots = [r for r in (b - np.sqrt(disc), b + np.sqrt(disc)) if r >= skin_dist]
    return min(roots) if roots else None


def _wrist_from_mcps(unit, pos, model, global_scale):
    """The point on the wrist's ray whose distances to the four MCPs best match the model's palm rays."""
    L = model.template_bone_lengths * global_scale
    mcps, lengths = pos[[5, 9, 13, 17]], L[[4, 8, 12, 16]]
    best, best_cost = None, np.inf
    for m, length in zip(mcps, lengths):
        b = float(unit @ m)
        disc = b * b - float(m @ m) + length * length
        for t in ((b - np.sqrt(disc), b + np.sqrt(disc)) if disc >= 0 else (b,)):
            x = t * unit
            cost = float(np.sum((np.linalg.norm(mcps - x, axis=1) - lengths) ** 2))
            if t > 0 and cost < best_cost:
                best, best_cost = x, cost
    return best


def backproject_keypoints(pixels_uv, depth, K, *, depth_scale: float = 1.0, window: int = 3,
                          surface_offset="capsule", model: HumanHandModel | None = None,
                          global_scale: float = 1.0, iterations: int = 4, palm_window: int = 4,
                          palm_offset: float | None = None, wrist: str = "depth",
                          foreground_band: float = 0.01, length_tolerance: float = 0.2) -> RGBDKeypoints:
    """3-D keypoints (camera frame, metres) from 2-D keypoints (21, 2), a depth image (H, W) and K.

    ``depth_scale`` converts the image's values to metres (0.001 for a uint16 image in millimetres); a
    depth image that still looks like millimetres (median > 20 m) is an InputError saying so. ``model``
    and ``global_scale`` give the capsule radii for the surface offsets (template hand by default).
    """
    uv = np.asarray(pixels_uv, dtype=float)
    if uv.shape != (21, 2):
        raise InputError(f"pixels_uv must have shape (21, 2) (u = column, v = row), got {uv.shape}")
    D = np.asarray(depth)
    if D.ndim != 2:
        raise InputError(f"depth must be a (H, W) image, got shape {D.shape}")
    K = check_intrinsics(K)
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"depth_scale must be positive, got {depth_scale}")
    D = D.astype(float) * depth_scale
    good = D[np.isfinite(D) & (D > 0)]
    if good.size and np.median(good) > 20.0:
        raise InputError(f"median depth {np.median(good):.4g} m: the image looks like millimetres; "
                         "pass depth_scale=0.001")
    if wrist not in WRIST_MODES:
        raise UnknownNameError("wrist mode", wrist, WRIST_MODES)
    if isinstance(surface_offset, str) and surface_offset not in SURFACE_OFFSETS:
        raise UnknownNameError("surface offset", surface_offset, SURFACE_OFFSETS)
    model = HumanHandModel() if model is None else model
    cap_r = np.asarray(model.capsule_radii) * global_scale
    kp_r = keypoint_radii(model.capsule_radii) * global_scale

    z, ok, reasons = read_depth(D, uv, window, foreground_band)
    rays = pixel_rays(uv, K)
    unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    surface = z[:, None] * rays
    if isinstance(surface_offset, str):
        offsets = kp_r.copy()
    else:
        offsets = np.broadcast_to(np.asarray(surface_offset, dtype=float), (21,)).copy()
    pos = surface + offsets[:, None] * unit

    by_length = np.zeros(21, dtype=bool)
    if surface_offset == "capsule":
        ca_idx = np.array([c[1] for c in CAPSULES])
        cb_idx = np.array([c[2] for c in CAPSULES])
        incident = [np.flatnonzero((ca_idx == k) | (cb_idx == k)) for k in range(21)]
        for _ in range(max(0, int(iterations))):
            for k in np.flatnonzero(ok):  # Gauss-Seidel: each keypoint with its neighbours' latest estimate
                caps = [c for c in incident[k] if ok[ca_idx[c]] and ok[cb_idx[c]]]
                if caps:
                    offsets[k] = _offset_behind_skin(k, float(np.linalg.norm(surface[k])), unit[k], pos,
                                                     ca_idx[caps], cb_idx[caps], cap_r[caps])
                    pos[k] = surface[k] + offsets[k] * unit[k]
            # A keypoint whose depth the skin does not fix (a bone runs towards it, or another finger is in
            # front so that its bone comes out too short or long): on its ray, a bone length from its parent.
            over = _over_joint(surface, pos, ok, cap_r)
            by_length[:] = False
            for chain in _CHAINS:
                for parent, k, length in zip(chain[:-1], chain[1:], _chain_lengths(model, global_scale, chain)):
                    if not (ok[k] and ok[parent]):
                        continue
                    off_length = abs(np.linalg.norm(pos[k] - pos[parent]) - length) > length_tolerance * length
                    if not over[k] or off_length:
                        t = _ray_sphere_behind(unit[k], pos[parent], length, float(np.linalg.norm(surface[k])))
                        if t is not None:
                            offsets[k] = t - float(np.linalg.norm(surface[k]))
                            pos[k] = t * unit[k]
                            by_length[k] = True

    over = _over_joint(surface, pos, ok, cap_r) & ~by_length

    # Palm centre from the mean palm pixel, read wider; the palm normal with it in place of the wrist.
    palm_idx = [0, 5, 9, 13, 17]
    uv_palm = np.mean(uv[palm_idx], axis=0)
    zp, okp, rp = read_depth(D, uv_palm[None], palm_window, foreground_band)
    ray_p = pixel_rays(uv_palm, K)
    unit_p = ray_p / np.linalg.norm(ray_p)
    palm_c = np.full(3, np.nan)
    if okp[0]:
        skin_p = zp[0] * ray_p
        if palm_offset is not None:
            palm_c = skin_p + float(palm_offset) * unit_p
        elif np.all(ok[palm_idx[1:]]) and (ok[0] or wrist == "palm_plane"):
            # The keypoints' centroid, projected on the palm ray, placed behind the measured skin by
            # the model's depth of the centroid under the palm capsules' surface.
            est = pos.copy()
            if not ok[0]:  # provisional wrist: on its ray, the model's palm-ray lengths from the MCPs
                est[0] = _wrist_from_mcps(unit[0], pos, model, global_scale)
            c_est = np.mean(est[palm_idx], axis=0)
            t_in = np.min(ray_capsule_depth(unit_p[None], est[_PALM_CAPS_A], est[_PALM_CAPS_B],
                                            cap_r[_PALM_CAPS])[0])
            depth_below = float(unit_p @ c_est) - t_in
            if np.isfinite(depth_below) and depth_below > 0:
                palm_c = skin_p + depth_below * unit_p
        else:
            rp = ("palm keypoints invalid, give palm_offset",)
    n = palm_normal(NP, palm_c, pos[5], pos[13]) if ok[5] and ok[13] else np.full(3, np.nan)
    n = n / np.linalg.norm(n) if np.all(np.isfinite(n)) else np.full(3, np.nan)
    ok = ok.copy()
    reasons = list(reasons)
    if wrist == "palm_plane":
        denom = float(unit[0] @ n) if np.all(np.isfinite(n)) else 0.0
        if abs(denom) > 1e-6:
            # The wrist sits h_w off the plane through the palm centre normal to n (the palm arches); the
            # palm is rigid in the model, so h_w is the model's, whatever the finger angles.
            tmpl = model.keypoints_base(np.zeros(21), model.template_bone_lengths * global_scale,
                                        model.template_palm_angles)
            t_c = np.mean(tmpl[[0, 5, 9, 13, 17]], axis=0)
            t_n = palm_normal(NP, t_c, tmpl[5], tmpl[13])
            h_w = float((tmpl[0] - t_c) @ (t_n / np.linalg.norm(t_n)))
            pos[0] = (float(palm_c @ n + h_w) / denom) * unit[0]
            ok[0], reasons[0] = True, ""
        else:
            ok[0] = False
            reasons[0] = "palm plane unavailable: " + (rp[0] or "index/ring MCP invalid or plane along the ray")

    pos = np.where(ok[:, None], pos, np.nan)
    out = [pos, surface, z, ok, palm_c, n, offsets]
    for a in out:
        a.setflags(write=False)
    over.setflags(write=False)
    by_length.setflags(write=False)
    return RGBDKeypoints(pos, surface, z, ok, tuple(reasons), palm_c, n, offsets, over, by_length)
