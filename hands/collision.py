"""Capsule-capsule signed distances with gradients, for self-collision of hand models.

A capsule is a segment ``A -> B`` swept by a ball of radius ``r``; its signed distance to another is
``d = |c_i - c_j| - r_i - r_j`` where ``c_i``, ``c_j`` are the closest points of the two segments (axes);
``d < 0`` is penetration depth. Everything is in metres, in whatever frame the segments are given (the
results are in that same frame).

The public functions validate their input and call the C++ core (``hands._core``, kernel in
``cpp_ext/include/segment_distance.hpp``). ``reference_*`` are a vectorised NumPy transcription of the same
algorithm, operation for operation, used by the tests (C++ == NumPy to 1e-12) and the benchmark.

Gradient (envelope theorem): with ``n = (c_i - c_j) / |c_i - c_j|`` and the closest-point parameters
``s, t`` held fixed, ``dd/dA_i = (1-s) n``, ``dd/dB_i = s n``, ``dd/dA_j = -(1-t) n``, ``dd/dB_j = -t n``
(and ``dd/dr_i = dd/dr_j = -1``). It is exact wherever the closest points are unique and distinct. The
places where it is only one valid subgradient are flagged per pair (see :data:`FLAG_PARALLEL`,
:data:`FLAG_DEGENERATE`, :data:`FLAG_AXES_MEET` and :attr:`CapsuleDistances.exact_gradient`).

Accuracy: every candidate the kernel evaluates is a feasible pair of points, so the distance is never
below the true one by more than rounding, and it stays accurate (~1e-17 m on hand-sized input) for nearly
parallel segments too. Two quantities are ill-conditioned by nature, not by the kernel: ``s, t`` (and the
closest points) slide along nearly parallel segments, and ``n = (c_i - c_j) / |c_i - c_j|`` is rounding
noise when the axes nearly touch (only an exact 0 is flagged).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import _core
from .arrays import read_only
from .errors import InputError

__all__ = [
    "CapsuleDistances",
    "FLAG_PARALLEL",
    "FLAG_DEGENERATE",
    "FLAG_AXES_MEET",
    "capsule_pair_distances",
    "capsule_cross_distances",
    "non_adjacent_pairs",
    "reference_capsule_pair_distances",
    "reference_capsule_cross_distances",
    "closest_segment_parameters",
]

#: The segments are parallel (sin angle <= 1e-13): the closest points form an interval; the middle of the
#: overlap is returned and the gradient is the one at that choice.
FLAG_PARALLEL: int = int(_core.CAPSULE_FLAG_PARALLEL)
#: A segment is shorter than 1e-12 of the pair's length scale and is treated as its midpoint (s or t = 1/2):
#: its two endpoints share the gradient half and half.
FLAG_DEGENERATE: int = int(_core.CAPSULE_FLAG_DEGENERATE)
#: The axes touch (|c_i - c_j| = 0), so the normal is a convention: unit(d_i x d_j), or for parallel or
#: point-like axes a unit vector perpendicular to the longer segment (e_x when both are points).
FLAG_AXES_MEET: int = int(_core.CAPSULE_FLAG_AXES_MEET)

_DEGENERATE_REL: float = float(_core.CAPSULE_DEGENERATE_REL)
_PARALLEL_REL: float = float(_core.CAPSULE_PARALLEL_REL)

# Unit guards: hand geometry in metres has coordinates well under 100 m and radii well under 1 m; larger
# values are almost surely millimetres.
MAX_ABS_COORDINATE_M = 100.0
MAX_RADIUS_M = 1.0


@dataclass(frozen=True)
class CapsuleDistances:
    """Signed distances of capsule pairs, batched over configurations.

    Shapes have a leading ``T`` (configurations) only when the input segments had one; ``P`` is the
    number of pairs. All arrays are read-only.

    pairs:          (P, 2) int64, capsule indices (i, j) of each pair (for the cross variant, i indexes set a
                    and j set b).
    distance:       (T, P) signed distance d = |c_i - c_j| - r_i - r_j, metres (negative = penetration).
    s, t:           (T, P) closest-point parameters in [0, 1] on segment i (A_i + s (B_i - A_i)) and j.
    axis_points:    (T, P, 2, 3) the closest points c_i, c_j on the two segments (None if not requested).
    witness_points: (T, P, 2, 3) the closest points on the two capsule surfaces, c_i - r_i n and c_j + r_j n
                    (None if not requested).
    normal:         (T, P, 3) unit vector from c_j to c_i (the direction that increases d when moving i).
    flags:          (T, P) uint8, bitwise OR of FLAG_PARALLEL, FLAG_DEGENERATE, FLAG_AXES_MEET (0 = smooth).
    gradient:       (T, P, 4, 3) dd/d(A_i, B_i, A_j, B_j), or None when not requested.
    """

    pairs: np.ndarray
    distance: np.ndarray
    s: np.ndarray
    t: np.ndarray
    axis_points: np.ndarray | None
    witness_points: np.ndarray | None
    normal: np.ndarray
    flags: np.ndarray
    gradient: np.ndarray | None

    @property
    def exact_gradient(self) -> np.ndarray:
        """(T, P) bool: the gradient is the true derivative (closest points unique and distinct)."""
        return self.flags == 0

    @property
    def min_distance(self) -> np.ndarray | float:
        """Smallest signed distance over the pairs (per configuration when batched); +inf without pairs."""
        if self.distance.shape[-1] == 0:
            out = np.full(self.distance.shape[:-1], np.inf)
        else:
            out = self.distance.min(axis=-1)
        return float(out) if out.ndim == 0 else read_only(out, None, copy=False)


# ----------------------------------------------------------------------------------------------- public API
def capsule_pair_distances(
    segments: np.ndarray, radii: np.ndarray, pairs: np.ndarray, *, gradient: bool = True, points: bool = True
) -> CapsuleDistances:
    """Signed distances (with closest points and gradients) of the listed capsule pairs.

    segments: (M, 2, 3) or (T, M, 2, 3) endpoints A, B of the M capsule axes, metres (T configurations).
    radii:    (M,) capsule radii, metres, >= 0 (the same in every configuration).
    pairs:    (P, 2) integer indices (i, j), i != j, into the M capsules (see :func:`non_adjacent_pairs`).
    gradient: also return dd/d(A_i, B_i, A_j, B_j) (T, P, 4, 3).
    points:   also return the axis and witness points (T, P, 2, 3) each. For many configurations the
              kernel is bound by writing its outputs, so leave out what you do not use.
    """
    seg, batched = _check_segments(segments, "segments")
    r = _check_radii(radii, seg.shape[1], "radii")
    pr = _check_pairs(pairs, seg.shape[1])
    out = _core.capsule_pair_distances(seg, r, pr, bool(gradient), bool(points))
    return _result(pr, out, batched)


def capsule_cross_distances(
    segments_a: np.ndarray,
    radii_a: np.ndarray,
    segments_b: np.ndarray,
    radii_b: np.ndarray,
    *,
    gradient: bool = True,
    points: bool = True,
) -> CapsuleDistances:
    """Signed distances of every capsule of set a against every capsule of set b.

    segments_a: (Ma, 2, 3) or (T, Ma, 2, 3); segments_b: (Mb, 2, 3) or (T, Mb, 2, 3), metres. A set given
    without a configuration axis (or with T = 1) is shared by every configuration of the other.
    radii_a (Ma,), radii_b (Mb,), metres. Pair k = i * Mb + j; ``pairs`` lists (i, j). ``gradient`` and
    ``points`` as in :func:`capsule_pair_distances`.
    """
    sa, ra, sb, rb, batched = _check_cross(segments_a, radii_a, segments_b, radii_b)
    out = _core.capsule_cross_distances(sa, ra, sb, rb, bool(gradient), bool(points))
    return _result(_cross_pairs(sa.shape[1], sb.shape[1]), out, batched)


def non_adjacent_pairs(
    parents: Sequence[int] | np.ndarray,
    capsule_links: Sequence[int] | np.ndarray | None = None,
    *,
    exclude_siblings: bool = False,
) -> np.ndarray:
    """Capsule pairs (i < j) worth checking for self-collision in a kinematic tree.

    parents:          (L,) parent link index of each link, -1 for a root.
    capsule_links:    (M,) the link each capsule is attached to; default: capsule k is link k (M = L).
    exclude_siblings: also skip links with the same parent. Use it when capsules are bones between
                      keypoints (the human hand: the five metacarpal bones all start at the wrist, so they
                      touch by construction), not for robot links that hang off a palm at separate joints.

    Pairs on the same link or on a parent-child pair of links are excluded (they touch at their joint).
    Returns (P, 2) int64, read-only, in lexicographic order.
    """
    par = _check_parents(parents)
    n_links = par.shape[0]
    if capsule_links is None:
        links = np.arange(n_links, dtype=np.int64)
    else:
        links = np.asarray(capsule_links)
        if links.ndim != 1 or not (np.issubdtype(links.dtype, np.integer) or links.size == 0):
            raise InputError(f"capsule_links must be a 1-D integer array (M,), got shape {links.shape} "
                             f"dtype {links.dtype}")
        links = links.astype(np.int64)
        bad = (links < 0) | (links >= n_links)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(f"capsule_links[{k}] = {links[k]} is not a link index; valid: 0..{n_links - 1}")
    i, j = np.triu_indices(links.shape[0], k=1)
    li, lj = links[i], links[j]
    keep = (li != lj) & (par[li] != lj) & (par[lj] != li)
    if exclude_siblings:
        keep &= ~((par[li] == par[lj]) & (par[li] >= 0))
    return read_only(np.stack([i[keep], j[keep]], axis=1), np.int64)


# ------------------------------------------------------------------------------------ NumPy reference
def reference_capsule_pair_distances(
    segments: np.ndarray, radii: np.ndarray, pairs: np.ndarray, *, gradient: bool = True, points: bool = True
) -> CapsuleDistances:
    """Vectorised NumPy version of :func:`capsule_pair_distances` (same algorithm; for tests and benchmarks)."""
    seg, batched = _check_segments(segments, "segments")
    r = _check_radii(radii, seg.shape[1], "radii")
    pr = _check_pairs(pairs, seg.shape[1])
    i, j = pr[:, 0], pr[:, 1]
    out = _reference_outputs(seg[:, i, 0], seg[:, i, 1], r[i], seg[:, j, 0], seg[:, j, 1], r[j], gradient, points)
    return _result(pr, out, batched)


def reference_capsule_cross_distances(
    segments_a: np.ndarray, radii_a: np.ndarray, segments_b: np.ndarray, radii_b: np.ndarray, *,
    gradient: bool = True, points: bool = True
) -> CapsuleDistances:
    """Vectorised NumPy version of :func:`capsule_cross_distances`."""
    sa, ra, sb, rb, batched = _check_cross(segments_a, radii_a, segments_b, radii_b)
    pr = _cross_pairs(sa.shape[1], sb.shape[1])
    T = max(sa.shape[0], sb.shape[0])
    i, j = pr[:, 0], pr[:, 1]
    Xa = np.broadcast_to(sa[:, i], (T, len(i), 2, 3))
    Xb = np.broadcast_to(sb[:, j], (T, len(j), 2, 3))
    out = _reference_outputs(Xa[:, :, 0], Xa[:, :, 1], ra[i], Xb[:, :, 0], Xb[:, :, 1], rb[j], gradient, points)
    return _result(pr, out, batched)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # Written out so the summation order equals the C++ kernel's.
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack(
        [
            x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1],
            x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2],
            x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0],
        ],
        axis=-1,
    )


def _squared_gap(Ai, di, s, Aj, dj, t):
    g = (Ai + s[..., None] * di) - (Aj + t[..., None] * dj)
    return _dot(g, g)


def closest_segment_parameters(Ai, Bi, Aj, Bj) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest-point parameters (s, t) of segments A_i + s d_i and A_j + t d_j, and the flags (NumPy).

    Minimises |c_i(s) - c_j(t)|^2 over [0, 1]^2 (arrays (..., 3) in, (...) out). Non-parallel proper
    segments: the line-line optimum s* = ((A_j - A_i) x d_j) . n / |n|^2 with n = d_i x d_j, and
    t* = (b s* + f) / e with b = d_i . d_j, f = d_j . (A_i - A_j), e = |d_j|^2, if it lies in the square;
    else the smallest of the four endpoint-to-segment distances (the minimum of a convex quadratic is
    then on an edge). Parallel: the middle of the overlap.
    A point-like segment: its midpoint. Mirrors ``closest_segment_segment`` in segment_distance.hpp.
    """
    di, dj = Bi - Ai, Bj - Aj
    r, w = Ai - Aj, Aj - Ai
    a, e, b, c, f = _dot(di, di), _dot(dj, dj), _dot(di, dj), _dot(di, r), _dot(dj, r)
    scale = a + e
    point_i = a <= _DEGENERATE_REL * scale
    point_j = e <= _DEGENERATE_REL * scale
    n = _cross(di, dj)
    nn = _dot(n, n)
    proper = ~point_i & ~point_j
    parallel = proper & (nn <= _PARALLEL_REL * a * e)
    general = proper & ~parallel
    # Lanes where a divisor is zero are never selected; the placeholder 1.0 only avoids warnings.
    a_ = np.where(point_i, 1.0, a)
    e_ = np.where(point_j, 1.0, e)
    nn_ = np.where(general, nn, 1.0)

    s = np.full(a.shape, 0.5)
    t = np.full(a.shape, 0.5)
    only_i = point_i & ~point_j
    only_j = point_j & ~point_i
    t = np.where(only_i, np.clip((f + 0.5 * b) / e_, 0.0, 1.0), t)
    s = np.where(only_j, np.clip((0.5 * b - c) / a_, 0.0, 1.0), s)

    t0, t1 = f / e_, (f + b) / e_
    lo = np.maximum(np.minimum(t0, t1), 0.0)
    hi = np.minimum(np.maximum(t0, t1), 1.0)
    t_par = np.clip(0.5 * (lo + hi), 0.0, 1.0)
    s_par = np.clip((t_par * b - c) / a_, 0.0, 1.0)
    s = np.where(parallel, s_par, s)
    t = np.where(parallel, t_par, t)

    s_in = _dot(_cross(w, dj), n) / nn_
    t_in = (b * s_in + f) / e_  # t from s keeps nearly parallel pairs on the valley of minima
    inside = (s_in >= 0.0) & (s_in <= 1.0) & (t_in >= 0.0) & (t_in <= 1.0)
    zeros, ones = np.zeros(a.shape), np.ones(a.shape)
    cand_s = np.stack([zeros, ones, np.clip(-c / a_, 0.0, 1.0), np.clip((b - c) / a_, 0.0, 1.0)])
    cand_t = np.stack([np.clip(f / e_, 0.0, 1.0), np.clip((f + b) / e_, 0.0, 1.0), zeros, ones])
    gaps = np.stack([_squared_gap(Ai, di, cand_s[q], Aj, dj, cand_t[q]) for q in range(4)])
    best = np.argmin(gaps, axis=0)[None]  # first minimum, like the C++ strict-< scan
    s_edge = np.take_along_axis(cand_s, best, axis=0)[0]
    t_edge = np.take_along_axis(cand_t, best, axis=0)[0]
    s = np.where(general, np.where(inside, s_in, s_edge), s)
    t = np.where(general, np.where(inside, t_in, t_edge), t)

    flags = np.where(point_i | point_j, FLAG_DEGENERATE, 0) | np.where(parallel, FLAG_PARALLEL, 0)
    return s, t, flags.astype(np.uint8)


def _contact_normal(gap, dist, di, dj, a, e, flags):
    """Unit vector from c_j to c_i, with the documented convention where the axes touch."""
    touching = ~(dist > 0.0)
    n = gap / np.where(touching, 1.0, dist)[..., None]
    if not touching.any():
        return n, flags
    flags = flags | np.where(touching, FLAG_AXES_MEET, 0).astype(np.uint8)
    m = _cross(di, dj)
    mm = _dot(m, m)
    use_m = ((flags & (FLAG_PARALLEL | FLAG_DEGENERATE)) == 0) & (mm > 0.0)
    u = np.where((a >= e)[..., None], di, dj)
    uu = np.where(a >= e, a, e)
    kmin = np.argmin(np.abs(u), axis=-1)  # first minimum, like the C++ scan
    ek = np.eye(3)[kmin]
    p = _cross(u, ek)
    pn = np.sqrt(_dot(p, p))
    perp = p / np.where(pn > 0.0, pn, 1.0)[..., None]
    fallback = np.where(
        use_m[..., None],
        m / np.where(use_m, np.sqrt(mm), 1.0)[..., None],
        np.where((uu > 0.0)[..., None], perp, np.array([1.0, 0.0, 0.0])),
    )
    return np.where(touching[..., None], fallback, n), flags


def _reference_outputs(Ai, Bi, ri, Aj, Bj, rj, gradient, points):
    """The kernel's output tuple computed with NumPy, segments (T, P, 3), radii (P,)."""
    s, t, flags = closest_segment_parameters(Ai, Bi, Aj, Bj)
    di, dj = Bi - Ai, Bj - Aj
    ci = Ai + s[..., None] * di
    cj = Aj + t[..., None] * dj
    gap = ci - cj
    dist = np.sqrt(_dot(gap, gap))
    n, flags = _contact_normal(gap, dist, di, dj, _dot(di, di), _dot(dj, dj), flags)
    distance = dist - ri - rj
    axis = witness = grad = None
    if points:
        axis = np.stack([ci, cj], axis=-2)
        witness = np.stack([ci - ri[:, None] * n, cj + rj[:, None] * n], axis=-2)
    if gradient:
        wts = np.stack([1.0 - s, s, -(1.0 - t), -t], axis=-1)
        grad = wts[..., None] * n[..., None, :]
    return distance, s, t, axis, witness, n, flags, grad


# ----------------------------------------------------------------------------------------------- helpers

def _result(pairs: np.ndarray, out: tuple, batched: bool) -> CapsuleDistances:
    distance, s, t, points, witness, normal, flags, grad = out

    def fix(x):
        if x is None:
            return None
        x = np.asarray(x)
        if not batched:
            x = x[0]
        if not x.flags.c_contiguous:
            x = np.ascontiguousarray(x)
        return read_only(x, None, copy=False)

    return CapsuleDistances(
        pairs=read_only(pairs, np.int64),
        distance=fix(distance),
        s=fix(s),
        t=fix(t),
        axis_points=fix(points),
        witness_points=fix(witness),
        normal=fix(normal),
        flags=fix(np.asarray(flags, dtype=np.uint8)),
        gradient=fix(grad),
    )


def _check_cross(segments_a, radii_a, segments_b, radii_b) -> tuple:
    """(segments_a, radii_a, segments_b, radii_b, batched) checked for a cross-distance query."""
    sa, ba = _check_segments(segments_a, "segments_a")
    sb, bb = _check_segments(segments_b, "segments_b")
    if sa.shape[0] != sb.shape[0] and 1 not in (sa.shape[0], sb.shape[0]):
        raise InputError(
            f"segments_a has {sa.shape[0]} configurations and segments_b {sb.shape[0]}: they must be equal, "
            "or one set must have a single configuration (shared by all)"
        )
    ra = _check_radii(radii_a, sa.shape[1], "radii_a")
    rb = _check_radii(radii_b, sb.shape[1], "radii_b")
    return sa, ra, sb, rb, ba or bb


def _cross_pairs(ma: int, mb: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(ma, dtype=np.int64), np.arange(mb, dtype=np.int64), indexing="ij")
    return np.stack([i.ravel(), j.ravel()], axis=1)


def _check_segments(x, name: str) -> tuple[np.ndarray, bool]:
    arr = np.asarray(x)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim not in (3, 4) or arr.shape[-2:] != (2, 3):
        raise InputError(
            f"{name} must have shape (M, 2, 3) or (T, M, 2, 3) (endpoints A, B of M segments), got {arr.shape}"
        )
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name} contains a non-finite value (NaN or inf) at index {tuple(int(k) for k in bad)}")
    if arr.size and np.abs(arr).max() > MAX_ABS_COORDINATE_M:
        raise InputError(
            f"{name} has a coordinate of {np.abs(arr).max():.4g} m: positions must be in metres "
            f"(|x| <= {MAX_ABS_COORDINATE_M:g}); values this large are almost surely millimetres"
        )
    batched = arr.ndim == 4
    return (arr if batched else arr[None]), batched


def _check_radii(x, m: int, name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.shape != (m,):
        raise InputError(f"{name} must have shape ({m},) (one radius per capsule), got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise InputError(f"{name}[{int(np.flatnonzero(~np.isfinite(arr))[0])}] is not finite")
    if (arr < 0).any():
        k = int(np.flatnonzero(arr < 0)[0])
        raise InputError(f"{name}[{k}] = {arr[k]:g} is negative; radii must be >= 0 (metres)")
    if arr.size and arr.max() > MAX_RADIUS_M:
        raise InputError(
            f"{name} has a radius of {arr.max():.4g} m: radii must be in metres (<= {MAX_RADIUS_M:g}); "
            "values this large are almost surely millimetres"
        )
    return arr


def _check_pairs(x, m: int) -> np.ndarray:
    arr = np.asarray(x)
    if arr.shape in ((0,), (0, 2)):
        return np.zeros((0, 2), dtype=np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"pairs must be integer capsule indices, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"pairs must have shape (P, 2), got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    bad = (arr < 0) | (arr >= m)
    if bad.any():
        p = int(np.argwhere(bad)[0][0])
        raise InputError(f"pairs[{p}] = {arr[p].tolist()} has an index outside 0..{m - 1} ({m} capsules)")
    same = arr[:, 0] == arr[:, 1]
    if same.any():
        p = int(np.flatnonzero(same)[0])
        raise InputError(f"pairs[{p}] = {arr[p].tolist()} pairs a capsule with itself")
    return arr


def _check_parents(parents) -> np.ndarray:
    par = np.asarray(parents)
    if par.ndim != 1 or not (np.issubdtype(par.dtype, np.integer) or par.size == 0):
        raise InputError(f"parents must be a 1-D integer array (L,), -1 for roots; got shape {par.shape} "
                         f"dtype {par.dtype}")
    par = par.astype(np.int64)
    n = par.shape[0]
    bad = (par < -1) | (par >= n) | (par == np.arange(n))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"parents[{k}] = {par[k]} is not a parent link; valid: -1 (root) or 0..{n - 1} "
                         "other than the link itself")
    # A tree has no cycle: walking up from any link reaches a root within n steps.
    node = np.arange(n)
    for _ in range(n):
        node = np.where(node >= 0, par[np.maximum(node, 0)], -1)
    if (node >= 0).any():
        k = int(np.flatnonzero(node >= 0)[0])
        raise InputError(f"parents has a cycle through link {k}: it is not a kinematic tree")
    return par
