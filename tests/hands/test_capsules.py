"""Capsule-capsule signed distances: C++ core vs NumPy reference, optimality, analytic values, gradients,
symmetries, input validation, and the real hands (captured human keypoints, the Shadow hand vs MuJoCo)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import shared_path
from hands import collision as hc
from hands.errors import HandsError, InputError
from hands.keypoints import FINGER_KEYPOINTS

FIELDS = ("distance", "s", "t", "axis_points", "witness_points", "normal", "gradient")


# ------------------------------------------------------------------------------------------ case generator
def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def hard_cases(rng: np.random.Generator, n: int = 400, kinds=range(13)) -> np.ndarray:
    """(K, 2, 2, 3) segment pairs: generic plus every special configuration the kernel branches on."""
    kinds = np.asarray(list(kinds))
    L = 0.05
    out = []

    def A():
        return rng.normal(size=3) * L

    def D():
        return rng.normal(size=3) * L

    for _ in range(n):
        Ai, di = A(), D()
        Bi = Ai + di
        kind = rng.choice(kinds)
        if kind == 0:  # generic
            Aj, Bj = A(), A()
        elif kind == 1:  # parallel or antiparallel, offset
            Aj = Ai + rng.normal(size=3) * L
            Bj = Aj + rng.choice([-1, 1]) * rng.uniform(0.2, 2) * di
        elif kind == 2:  # collinear, overlapping or disjoint
            a, b = rng.uniform(-1.5, 2.5, 2)
            Aj, Bj = Ai + a * di, Ai + b * di
        elif kind == 3:  # axes intersect at interior points
            p = Ai + rng.uniform(0, 1) * di
            u, tau = D(), rng.uniform(0, 1)
            Aj, Bj = p - tau * u, p + (1 - tau) * u
        elif kind == 4:  # T-junction / shared endpoint
            p = Ai + rng.choice([0.0, 1.0, rng.uniform()]) * di
            Aj, Bj = p, p + D()
        elif kind == 5:  # segment i is a point
            Bi = Ai.copy()
            Aj, Bj = A(), A()
        elif kind == 6:  # both points (sometimes the same point)
            Bi = Ai.copy()
            Aj = Ai.copy() if rng.uniform() < 0.3 else A()
            Bj = Aj.copy()
        elif kind == 7:  # nearly parallel, crossing or offset
            th = 10.0 ** rng.uniform(-15, -3)
            e1 = _unit(di)
            e2 = _unit(np.cross(e1, rng.normal(size=3)))
            p = Ai + rng.uniform(-0.5, 1.5) * di + rng.choice([0.0, 1e-3, 1e-9]) * _unit(np.cross(e1, e2))
            u = (np.cos(th) * e1 + np.sin(th) * e2) * np.linalg.norm(di) * rng.uniform(0.3, 1.5)
            tau = rng.uniform(-0.5, 1.5)
            Aj, Bj = p - tau * u, p + (1 - tau) * u
        elif kind == 8:  # very short segment (below and above the degenerate threshold)
            Bi = Ai + di * 10.0 ** rng.uniform(-15, -9)
            Aj, Bj = A(), A()
        elif kind == 9:  # identical or reversed identical segments
            Aj, Bj = (Ai.copy(), Bi.copy()) if rng.uniform() < 0.5 else (Bi.copy(), Ai.copy())
        elif kind == 10:  # perpendicular with crossing projections
            e1 = _unit(di)
            e2 = _unit(np.cross(e1, rng.normal(size=3)))
            p = Ai + rng.uniform(-0.2, 1.2) * di + rng.normal() * 0.01 * _unit(np.cross(e1, e2))
            Aj, Bj = p - rng.uniform(0, 1) * L * e2, p + rng.uniform(0, 1) * L * e2
        elif kind == 11:  # point j on the axis of segment i
            Aj = Ai + rng.uniform(-0.5, 1.5) * di
            Bj = Aj.copy()
        else:  # integer-valued coordinates: exact ties between candidate edges
            Ai, Bi, Aj, Bj = (rng.integers(-2, 3, size=(4, 3)) * 0.01).astype(float)
        out.append([[Ai, Bi], [Aj, Bj]])
    return np.array(out)


def _pair_results(cases: np.ndarray, radii=None, reference=False, gradient=True):
    """Evaluates K independent pairs as K configurations of a 2-capsule model."""
    r = np.array([0.004, 0.007]) if radii is None else radii
    fn = hc.reference_capsule_pair_distances if reference else hc.capsule_pair_distances
    return fn(cases, r, [[0, 1]], gradient=gradient)


def _assert_same(a: hc.CapsuleDistances, b: hc.CapsuleDistances, tol=1e-12):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape, f
        np.testing.assert_allclose(x, y, rtol=0, atol=tol, err_msg=f)
    np.testing.assert_array_equal(a.flags, b.flags)
    np.testing.assert_array_equal(a.pairs, b.pairs)


# ----------------------------------------------------------------------------------- C++ == NumPy reference
def test_cpp_equals_numpy_reference_on_hard_cases():
    cases = hard_cases(np.random.default_rng(0), 3000)
    cpp, ref = _pair_results(cases), _pair_results(cases, reference=True)
    _assert_same(cpp, ref)
    # every branch was exercised
    flags = cpp.flags[:, 0]
    for flag in (hc.FLAG_PARALLEL, hc.FLAG_DEGENERATE, hc.FLAG_AXES_MEET):
        assert (flags & flag).sum() > 20, flag
    assert (flags == 0).sum() > 1000
    assert np.all((cpp.s >= 0) & (cpp.s <= 1) & (cpp.t >= 0) & (cpp.t <= 1))
    np.testing.assert_allclose(np.linalg.norm(cpp.normal, axis=-1), 1.0, atol=1e-14)


def test_cpp_equals_numpy_reference_many_capsules_batched():
    rng = np.random.default_rng(1)
    T, M = 40, 15
    seg = rng.normal(size=(T, M, 2, 3)) * 0.04
    seg[:, 3, 1] = seg[:, 3, 0]  # a sphere
    seg[:, 5] = seg[:, 4] + rng.normal(size=(T, 1, 3)) * 0.01  # parallel to capsule 4
    r = rng.uniform(0, 0.01, M)
    pairs = np.array([(i, j) for i in range(M) for j in range(M) if i != j])
    _assert_same(hc.capsule_pair_distances(seg, r, pairs), hc.reference_capsule_pair_distances(seg, r, pairs))


def test_cross_variant_equals_pair_variant_and_reference():
    rng = np.random.default_rng(2)
    T, Ma, Mb = 7, 5, 4
    sa = rng.normal(size=(T, Ma, 2, 3)) * 0.05
    sb = rng.normal(size=(T, Mb, 2, 3)) * 0.05
    ra, rb = rng.uniform(0, 0.01, Ma), rng.uniform(0, 0.01, Mb)
    cross = hc.capsule_cross_distances(sa, ra, sb, rb)
    assert cross.distance.shape == (T, Ma * Mb) and cross.gradient.shape == (T, Ma * Mb, 4, 3)
    _assert_same(cross, hc.reference_capsule_cross_distances(sa, ra, sb, rb))
    joint = hc.capsule_pair_distances(
        np.concatenate([sa, sb], axis=1), np.concatenate([ra, rb]), cross.pairs + np.array([0, Ma])
    )
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(cross, f), getattr(joint, f), err_msg=f)
    # a set without a configuration axis is shared by all configurations of the other
    shared = hc.capsule_cross_distances(sa, ra, sb[0], rb)
    _assert_same(shared, hc.reference_capsule_cross_distances(sa, ra, sb[0], rb))
    for c in range(T):
        one = hc.capsule_cross_distances(sa[c], ra, sb[0], rb)
        np.testing.assert_array_equal(shared.distance[c], one.distance)


def test_batched_equals_per_configuration():
    rng = np.random.default_rng(3)
    seg = rng.normal(size=(5, 6, 2, 3)) * 0.05
    r = np.full(6, 0.005)
    pairs = hc.non_adjacent_pairs([-1, 0, 1, 0, 3, 4])
    batch = hc.capsule_pair_distances(seg, r, pairs)
    for c in range(5):
        single = hc.capsule_pair_distances(seg[c], r, pairs)
        assert single.distance.shape == (len(pairs),)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[c], getattr(single, f))


# ---------------------------------------------------------------------------------------------- optimality
def test_closest_points_satisfy_kkt_conditions():
    """The squared gap is convex in (s, t) on [0,1]^2, so KKT certifies a global minimum, independently of
    how the kernel found it: dF/ds = 2 g.d_i must vanish inside, be >= 0 at s = 0 and <= 0 at s = 1."""
    cases = hard_cases(np.random.default_rng(4), 3000)
    res = _pair_results(cases)
    s, t = res.s[:, 0], res.t[:, 0]
    g = res.axis_points[:, 0, 0] - res.axis_points[:, 0, 1]
    di, dj = cases[:, 0, 1] - cases[:, 0, 0], cases[:, 1, 1] - cases[:, 1, 0]
    ds, dt = np.einsum("ki,ki->k", g, di), -np.einsum("ki,ki->k", g, dj)
    scale = np.linalg.norm(cases.reshape(len(cases), -1), axis=1) ** 2
    tol = 1e-12 * scale + 1e-10 * (np.linalg.norm(di, axis=1) + np.linalg.norm(dj, axis=1))
    degenerate = (res.flags[:, 0] & hc.FLAG_DEGENERATE) > 0
    for x, dx, name in ((s, ds, "s"), (t, dt, "t")):
        interior, at0, at1 = (x > 0) & (x < 1), x == 0, x == 1
        assert np.all(np.abs(dx[interior & ~degenerate]) <= tol[interior & ~degenerate]), name
        assert np.all(dx[at0] >= -tol[at0]), name
        assert np.all(dx[at1] <= tol[at1]), name
    # the axis points lie on their segments at the reported parameters
    np.testing.assert_allclose(res.axis_points[:, 0, 0], cases[:, 0, 0] + s[:, None] * di, atol=1e-15)
    np.testing.assert_allclose(res.axis_points[:, 0, 1], cases[:, 1, 0] + t[:, None] * dj, atol=1e-15)


def test_distances_equal_coal_on_random_cases():
    coal = pytest.importorskip("coal")
    rng = np.random.default_rng(5)
    cases = hard_cases(rng, 600)
    keep = np.linalg.norm(cases[:, :, 1] - cases[:, :, 0], axis=-1).min(axis=1) > 1e-4  # coal needs lz > 0
    cases = cases[keep]
    radii = np.array([0.003, 0.006])
    ours = _pair_results(cases, radii).distance[:, 0]

    def tf(A, B):
        z = _unit(B - A)
        x = _unit(np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0]))
        return coal.Transform3s(np.stack([x, np.cross(z, x), z], axis=1), 0.5 * (A + B)), np.linalg.norm(B - A)

    theirs = []
    for (Ai, Bi), (Aj, Bj) in cases:
        (Ti, Li), (Tj, Lj) = tf(Ai, Bi), tf(Aj, Bj)
        res = coal.DistanceResult()
        theirs.append(coal.distance(coal.Capsule(radii[0], Li), Ti, coal.Capsule(radii[1], Lj), Tj,
                                    coal.DistanceRequest(), res))
    theirs = np.array(theirs)
    separated = theirs > 0
    assert separated.sum() > 150 and (~separated).sum() > 150
    np.testing.assert_allclose(ours[separated], theirs[separated], rtol=0, atol=1e-12)
    # coal's penetration depth for crossing axes is iterative (seen: errors up to 3e-8 m)
    np.testing.assert_allclose(ours[~separated], theirs[~separated], rtol=0, atol=1e-7)


# ------------------------------------------------------------------------------------------ analytic values
def _one(Ai, Bi, Aj, Bj, ri=0.0, rj=0.0):
    seg = np.array([[Ai, Bi], [Aj, Bj]], dtype=float)
    res = hc.capsule_pair_distances(seg, np.array([ri, rj]), [[0, 1]])
    ref = hc.reference_capsule_pair_distances(seg, np.array([ri, rj]), [[0, 1]])
    _assert_same(res, ref)
    return res


def test_analytic_perpendicular_skew():
    h = 0.013
    r = _one([-1, 0, 0], [1, 0, 0], [0.2, -1, h], [0.2, 3, h], 0.002, 0.003)
    assert r.distance[0] == pytest.approx(h - 0.005, abs=1e-15)
    assert (r.s[0], r.t[0]) == (pytest.approx(0.6, abs=1e-15), pytest.approx(0.25, abs=1e-15))
    np.testing.assert_allclose(r.normal[0], [0, 0, -1], atol=1e-13)
    np.testing.assert_allclose(r.witness_points[0], [[0.2, 0, 0.002], [0.2, 0, h - 0.003]], atol=1e-15)
    np.testing.assert_allclose(r.gradient[0], np.outer([0.4, 0.6, -0.75, -0.25], [0, 0, -1]), atol=1e-13)
    assert r.flags[0] == 0


def test_analytic_endpoint_to_endpoint_and_point_to_segment():
    # skew segments whose closest points are two endpoints: distance |(2,0,1) - (3,1,1)|
    r = _one([0, 0, 0], [2, 0, 1], [3, 1, 1], [5, 1, 4])
    assert r.distance[0] == pytest.approx(np.sqrt(2.0), abs=1e-15)
    assert (r.s[0], r.t[0]) == (1.0, 0.0)
    # point (sphere) against a segment: perpendicular foot inside
    r = _one([0.5, 2, 0], [0.5, 2, 0], [0, 0, 0], [1, 0, 0], 0.1, 0.2)
    assert r.distance[0] == pytest.approx(2 - 0.3, abs=1e-15)
    assert r.t[0] == pytest.approx(0.5) and r.s[0] == 0.5
    assert r.flags[0] == hc.FLAG_DEGENERATE
    # two spheres
    r = _one([0, 0, 0], [0, 0, 0], [0.3, 0.4, 0], [0.3, 0.4, 0], 0.1, 0.1)
    assert r.distance[0] == pytest.approx(0.3, abs=1e-15)
    np.testing.assert_allclose(r.normal[0], [-0.6, -0.8, 0], atol=1e-15)
    np.testing.assert_allclose(r.gradient[0], np.outer([0.5, 0.5, -0.5, -0.5], [-0.6, -0.8, 0]), atol=1e-15)


def test_analytic_parallel_collinear_and_intersecting():
    # parallel, offset 0.02, overlap x in [0.5, 1]: midpoint of the overlap
    r = _one([0, 0, 0], [1, 0, 0], [0.5, 0.02, 0], [2, 0.02, 0], 0.001, 0.001)
    assert r.distance[0] == pytest.approx(0.018, abs=1e-15)
    assert r.flags[0] == hc.FLAG_PARALLEL
    assert r.s[0] == pytest.approx(0.75, abs=1e-15) and r.t[0] == pytest.approx(0.25 / 1.5, abs=1e-15)
    # antiparallel, disjoint along the line: nearest endpoints
    r = _one([0, 0, 0], [1, 0, 0], [3, 0.5, 0], [1.5, 0.5, 0])
    assert r.distance[0] == pytest.approx(np.hypot(0.5, 0.5), abs=1e-15)
    assert (r.s[0], r.t[0]) == (1.0, 1.0)
    # collinear with a gap of 0.5
    r = _one([0, 0, 0], [1, 0, 0], [1.5, 0, 0], [2, 0, 0], 0.1, 0.15)
    assert r.distance[0] == pytest.approx(0.25, abs=1e-15)
    # collinear overlapping: axes meet, normal is perpendicular to the segments
    r = _one([0, 0, 0], [1, 0, 0], [0.5, 0, 0], [3, 0, 0], 0.1, 0.2)
    assert r.distance[0] == pytest.approx(-0.3, abs=1e-15)
    assert r.flags[0] == hc.FLAG_PARALLEL | hc.FLAG_AXES_MEET
    assert abs(r.normal[0] @ [1, 0, 0]) < 1e-15 and np.linalg.norm(r.normal[0]) == pytest.approx(1)
    # crossing axes: d = -(r_i + r_j), normal = unit(d_i x d_j)
    r = _one([-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], 0.01, 0.02)
    assert r.distance[0] == pytest.approx(-0.03, abs=1e-15)
    assert r.flags[0] == hc.FLAG_AXES_MEET
    np.testing.assert_allclose(r.normal[0], [0, 0, 1], atol=1e-15)


def test_nearly_parallel_segments_keep_full_accuracy():
    """Lines at angle theta crossing at height h (known distance h), rotated at random: the cross-product
    formulation stays accurate down to theta = 1e-15 (a Gram-determinant a e - b^2 version loses ~1/theta^2)."""
    rng = np.random.default_rng(6)
    L = 0.05
    errs = []
    for th in 10.0 ** np.arange(-2.0, -16.0, -1.0):
        for h in (0.0, 1e-9, 3e-3):
            for _ in range(20):
                x0 = rng.uniform(-0.3, 0.3) * L
                u = np.array([np.cos(th), np.sin(th), 0.0]) * L
                seg = np.array([[[-L / 2, 0, 0], [L / 2, 0, 0]], [[x0, 0, h] - 0.5 * u, [x0, 0, h] + 0.5 * u]])
                seg = seg @ Rotation.random(random_state=rng).as_matrix().T + rng.normal(size=3) * 0.1
                errs.append(hc.capsule_pair_distances(seg, np.zeros(2), [[0, 1]]).distance[0] - h)
    assert np.abs(errs).max() < 1e-15


# ----------------------------------------------------------------------------------------------- gradients
def _fd_gradient(cases, radii, step=1e-7):
    """Central differences of d with respect to the 12 endpoint coordinates, (K, 4, 3)."""
    K = len(cases)
    out = np.empty((K, 4, 3))
    for q, (cap, end) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        for c in range(3):
            plus, minus = cases.copy(), cases.copy()
            plus[:, cap, end, c] += step
            minus[:, cap, end, c] -= step
            dp = _pair_results(plus, radii, gradient=False).distance[:, 0]
            dm = _pair_results(minus, radii, gradient=False).distance[:, 0]
            out[:, q, c] = (dp - dm) / (2 * step)
    return out


def test_gradient_matches_central_differences_where_smooth():
    rng = np.random.default_rng(7)
    # no integer grids (kind 12): their exact ties put weakly active bounds, where d is C1 but not C2,
    # within a step of many cases and spoil the finite differences
    cases = np.concatenate([hard_cases(rng, 1000, kinds=range(12)), hard_cases(rng, 1000, kinds=[0, 10])])
    radii = np.array([0.004, 0.002])
    res = _pair_results(cases, radii)
    di, dj = cases[:, 0, 1] - cases[:, 0, 0], cases[:, 1, 1] - cases[:, 1, 0]
    li, lj = np.linalg.norm(di, axis=1), np.linalg.norm(dj, axis=1)
    sin = np.linalg.norm(np.cross(di, dj), axis=1) / np.maximum(li * lj, 1e-300)
    gap = np.linalg.norm(res.axis_points[:, 0, 0] - res.axis_points[:, 0, 1], axis=1)
    # away from the non-smooth sets (parallel, touching axes, point-like segments) by more than the step
    smooth = (res.flags[:, 0] == 0) & (sin > 1e-2) & (gap > 1e-3) & (np.minimum(li, lj) > 1e-3)
    assert smooth.sum() > 800
    fd = _fd_gradient(cases[smooth], radii)
    np.testing.assert_allclose(res.gradient[smooth, 0], fd, rtol=1e-6, atol=1e-8)


def test_gradient_on_flagged_pairs_gives_rigid_motion_derivatives():
    """Where the gradient is a subgradient (parallel, point-like segments) the derivative for translating a
    whole capsule is still exact: sum of its two endpoint gradients = +/- n."""
    rng = np.random.default_rng(8)
    cases = hard_cases(rng, 3000)
    radii = np.array([0.004, 0.002])
    res = _pair_results(cases, radii)
    gap = np.linalg.norm(res.axis_points[:, 0, 0] - res.axis_points[:, 0, 1], axis=1)
    flagged = ((res.flags[:, 0] & (hc.FLAG_PARALLEL | hc.FLAG_DEGENERATE)) > 0) & (gap > 1e-3)
    assert flagged.sum() > 50
    c, g = cases[flagged], res.gradient[flagged, 0]
    step = 1e-7
    for cap in (0, 1):
        for k in range(3):
            plus, minus = c.copy(), c.copy()
            plus[:, cap, :, k] += step
            minus[:, cap, :, k] -= step
            fd = (_pair_results(plus, radii).distance[:, 0] - _pair_results(minus, radii).distance[:, 0]) / (2 * step)
            np.testing.assert_allclose(g[:, 2 * cap, k] + g[:, 2 * cap + 1, k], fd, rtol=1e-6, atol=1e-8)


def test_gradient_where_axes_meet_is_the_separating_direction():
    """Moving capsule i by h n (n the reported normal) separates crossing axes at unit rate."""
    rng = np.random.default_rng(9)
    cases = hard_cases(rng, 3000)
    res = _pair_results(cases)
    meet = (res.flags[:, 0] & hc.FLAG_AXES_MEET) > 0
    assert meet.sum() > 50
    h = 1e-6
    moved = cases[meet].copy()
    n = res.normal[meet, 0]
    moved[:, 0] += h * n[:, None, :]
    rate = (_pair_results(moved).distance[:, 0] - res.distance[meet, 0]) / h
    np.testing.assert_allclose(rate, 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("kqc,kc->k", res.gradient[meet, 0, :2], n), 1.0, atol=1e-14)


# ---------------------------------------------------------------------------------------------- symmetries
def _well_conditioned(cases, res):
    """Pairs whose s, t, n are well-conditioned: not flagged, not nearly parallel (s, t slide along the
    lines), axes not nearly touching (n = gap / |gap| is rounding noise)."""
    di, dj = cases[:, 0, 1] - cases[:, 0, 0], cases[:, 1, 1] - cases[:, 1, 0]
    li, lj = np.linalg.norm(di, axis=1), np.linalg.norm(dj, axis=1)
    sin = np.linalg.norm(np.cross(di, dj), axis=1) / np.maximum(li * lj, 1e-300)
    gap = np.linalg.norm(res.axis_points[:, 0, 0] - res.axis_points[:, 0, 1], axis=1)
    ok = (res.flags[:, 0] == 0) & (sin > 1e-4) & (gap > 1e-6) & (np.minimum(li, lj) > 1e-6)
    assert ok.sum() > len(cases) // 6
    return ok


def test_swapping_the_pair_and_reversing_segments():
    rng = np.random.default_rng(10)
    cases = hard_cases(rng, 1000)
    res = _pair_results(cases)
    # the distance is symmetric everywhere; s, t and n only where they are well-conditioned
    np.testing.assert_allclose(res.distance, _pair_results(cases[:, ::-1], np.array([0.007, 0.004])).distance,
                               atol=1e-15)
    cases = cases[_well_conditioned(cases, res)]
    radii = np.array([0.004, 0.007])
    a = _pair_results(cases, radii)
    b = _pair_results(cases[:, ::-1], radii[::-1])
    np.testing.assert_allclose(a.distance, b.distance, atol=1e-15)
    np.testing.assert_allclose(a.s, b.t, atol=1e-9)
    np.testing.assert_allclose(a.normal, -b.normal, atol=1e-9)
    np.testing.assert_allclose(a.gradient[:, :, [2, 3, 0, 1]], b.gradient, atol=1e-9)
    rev = _pair_results(cases[:, :, ::-1], radii)
    np.testing.assert_allclose(a.distance, rev.distance, atol=1e-15)
    np.testing.assert_allclose(a.s, 1 - rev.s, atol=1e-9)
    np.testing.assert_allclose(a.gradient[:, :, [1, 0, 3, 2]], rev.gradient, atol=1e-9)


def test_parallel_midpoint_choice_is_symmetric():
    rng = np.random.default_rng(11)
    for _ in range(50):
        Ai, di = rng.normal(size=(2, 3)) * 0.05
        Aj = Ai + rng.normal(size=3) * 0.02
        Bj = Aj + rng.choice([-1, 1]) * rng.uniform(0.5, 2) * di
        case = np.array([[[Ai, Ai + di], [Aj, Bj]]])
        a, b = _pair_results(case), _pair_results(case[:, ::-1])
        assert a.flags[0, 0] & hc.FLAG_PARALLEL
        np.testing.assert_allclose(a.distance, b.distance, atol=1e-15)
        np.testing.assert_allclose(a.s, b.t, atol=1e-12)
        np.testing.assert_allclose(a.axis_points[:, :, ::-1], b.axis_points, atol=1e-14)


def test_rigid_motion_invariance():
    rng = np.random.default_rng(12)
    cases = hard_cases(rng, 800)
    R = Rotation.random(random_state=rng).as_matrix()
    p = rng.normal(size=3) * 0.2
    a = _pair_results(cases)
    b = _pair_results(cases @ R.T + p)
    np.testing.assert_allclose(a.distance, b.distance, atol=1e-14)
    ok = _well_conditioned(cases, a)
    np.testing.assert_allclose(a.normal[ok] @ R.T, b.normal[ok], atol=1e-8)
    np.testing.assert_allclose(a.witness_points[ok] @ R.T + p, b.witness_points[ok], atol=1e-12)


# ----------------------------------------------------------------------------------------- pairs of a tree
def test_non_adjacent_pairs_of_a_chain_and_a_tree():
    chain = hc.non_adjacent_pairs([-1, 0, 1, 2])
    np.testing.assert_array_equal(chain, [[0, 2], [0, 3], [1, 3]])
    assert not chain.flags.writeable
    # palm 0 with two fingers (1-2, 3-4); capsules 0,1 on the palm, one each on links 1..4
    pairs = hc.non_adjacent_pairs([-1, 0, 1, 0, 3], capsule_links=[0, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(
        pairs, [[0, 3], [0, 5], [1, 3], [1, 5], [2, 4], [2, 5], [3, 4], [3, 5]]
    )
    sib = hc.non_adjacent_pairs([-1, 0, 1, 0, 3], capsule_links=[0, 0, 1, 2, 3, 4], exclude_siblings=True)
    assert [2, 4] not in sib.tolist() and [3, 5] in sib.tolist()


def _human_bones():
    """Links = the 21 keypoints (link 0 the wrist, no capsule); capsule k-1 is the bone ending at keypoint k."""
    parents = np.full(21, -1)
    for chain in FINGER_KEYPOINTS.values():
        for prev, k in zip((0,) + chain[:-1], chain):
            parents[k] = prev
    return parents


def test_non_adjacent_pairs_human_hand_has_165_pairs():
    parents = _human_bones()
    pairs = hc.non_adjacent_pairs(parents, capsule_links=np.arange(1, 21), exclude_siblings=True)
    assert len(pairs) == 190 - 15 - 10  # minus chain neighbours, minus the five bones meeting at the wrist


@pytest.mark.parametrize(
    "parents, links, match",
    [
        ([-1, 0, 5], None, r"parents\[2\] = 5"),
        ([-1, 1], None, r"parents\[1\] = 1"),
        ([1, 0], None, "cycle"),
        ([-1, 0.5], None, "integer"),
        ([-1, 0], [0, 2], r"capsule_links\[1\] = 2"),
    ],
)
def test_non_adjacent_pairs_rejects_bad_trees(parents, links, match):
    with pytest.raises(InputError, match=match):
        hc.non_adjacent_pairs(parents, links)


# ------------------------------------------------------------------------------------------ input checking
def _ok():
    return np.zeros((3, 2, 3)) + np.arange(3)[:, None, None] * 0.01, np.full(3, 0.005), [[0, 1], [1, 2]]


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda s, r, p: (s[:, 0], r, p), r"shape \(M, 2, 3\) or \(T, M, 2, 3\)"),
        (lambda s, r, p: (s.astype(complex), r, p), "real numeric"),
        (lambda s, r, p: (np.where(s == s.max(), np.nan, s), r, p), "non-finite"),
        (lambda s, r, p: (s * 1000 + 200, r, p), "millimetres"),
        (lambda s, r, p: (s, r[:2], p), r"radii must have shape \(3,\)"),
        (lambda s, r, p: (s, -r, p), "negative"),
        (lambda s, r, p: (s, r * 1000, p), "millimetres"),
        (lambda s, r, p: (s, np.array([np.inf, 0, 0]), p), "not finite"),
        (lambda s, r, p: (s, r, [[0, 3]]), "outside 0..2"),
        (lambda s, r, p: (s, r, [[1, 1]]), "with itself"),
        (lambda s, r, p: (s, r, [[0.0, 1.0]]), "integer"),
        (lambda s, r, p: (s, r, [0, 1]), r"shape \(P, 2\)"),
    ],
)
def test_bad_input_raises_one_clear_error(mutate, match):
    s, r, p = mutate(*_ok())
    with pytest.raises(InputError, match=match) as info:
        hc.capsule_pair_distances(s, r, p)
    assert isinstance(info.value, HandsError) and isinstance(info.value, ValueError)


def test_cross_variant_rejects_mismatched_batches():
    s = np.zeros((4, 2, 2, 3))
    with pytest.raises(InputError, match="4 configurations and segments_b 3"):
        hc.capsule_cross_distances(s, np.zeros(2), np.zeros((3, 2, 2, 3)), np.zeros(2))


def test_results_are_frozen_read_only_and_shaped():
    s, r, p = _ok()
    res = hc.capsule_pair_distances(s, r, p, gradient=False)
    assert res.gradient is None and res.distance.shape == (2,) and res.witness_points.shape == (2, 2, 3)
    for f in ("distance", "s", "t", "axis_points", "witness_points", "normal", "flags", "pairs"):
        assert not getattr(res, f).flags.writeable, f
    with pytest.raises(AttributeError):
        res.distance = None
    assert res.min_distance == pytest.approx(np.sqrt(3) * 0.01 - 0.01, abs=1e-15)  # three spheres
    lean = hc.capsule_pair_distances(s, r, p, points=False)
    assert lean.axis_points is None and lean.witness_points is None and lean.gradient.shape == (2, 4, 3)
    np.testing.assert_array_equal(lean.distance, res.distance)
    empty = hc.capsule_pair_distances(s[None].repeat(3, 0), r, np.zeros((0, 2), dtype=int))
    assert empty.distance.shape == (3, 0) and np.all(np.isinf(empty.min_distance))


def test_core_rejects_out_of_range_pairs_directly():
    from hands import _core

    with pytest.raises(IndexError):
        _core.capsule_pair_distances(np.zeros((1, 2, 2, 3)), np.zeros(2), np.array([[0, 2]]), True, True)


# --------------------------------------------------------------------------------------------- real data
def test_human_hand_bones_on_captured_keypoints():
    """The 20 bone capsules of 621 captured MediaPipe hands: C++ == NumPy, KKT-optimal, and consistent
    with the keypoints (a bone contains its keypoints, so d <= min endpoint distance - r_i - r_j)."""
    kp = np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"]
    parents = _human_bones()
    seg = np.stack([kp[:, parents[1:]], kp[:, 1:]], axis=2)  # (621, 20, 2, 3)
    radii = np.full(20, 0.008)
    pairs = hc.non_adjacent_pairs(parents, np.arange(1, 21), exclude_siblings=True)
    cpp = hc.capsule_pair_distances(seg, radii, pairs)
    _assert_same(cpp, hc.reference_capsule_pair_distances(seg, radii, pairs))
    assert cpp.distance.shape == (621, 165)
    i, j = pairs[:, 0], pairs[:, 1]
    ends = np.linalg.norm(seg[:, i, :, None] - seg[:, j, None, :], axis=-1).min(axis=(-1, -2)) - 0.016
    assert np.all(cpp.distance <= ends + 1e-15)
    # the index and middle distal bones (capsules 7, 11: the bones ending at keypoints 8, 12) run side by
    # side: their axes are typically 0-5 cm apart
    k = next(p for p, (a, b) in enumerate(pairs) if (a, b) == (7, 11))
    assert 0.0 < np.median(cpp.distance[:, k] + 0.016) < 0.05


def test_shadow_hand_capsules_equal_mujoco_geom_distance():
    """Shadow hand (MuJoCo Menagerie): its 10 capsule and 3 sphere collision geoms at random joint angles;
    distances for every non-adjacent pair equal MuJoCo's mj_geomDistance, gradients match FD."""
    mujoco = pytest.importorskip("mujoco")
    xml = shared_path("data", "hands_mjcf", "shadow_hand", "right_hand.xml")
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    geoms = [g for g in range(m.ngeom)
             if m.geom_contype[g] and int(m.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                                                               int(mujoco.mjtGeom.mjGEOM_SPHERE))]
    assert len(geoms) == 13
    parents = m.body_parentid.copy()
    parents[0] = -1
    pairs = hc.non_adjacent_pairs(parents, m.geom_bodyid[geoms])
    radii = m.geom_size[geoms, 0]
    half = np.where(m.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE, m.geom_size[geoms, 1], 0.0)
    rng = np.random.default_rng(13)
    T = 30
    segs, theirs = np.empty((T, len(geoms), 2, 3)), np.empty((T, len(pairs)))
    fromto = np.zeros(6)
    for c in range(T):
        d.qpos[:] = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        mujoco.mj_kinematics(m, d)
        axis = d.geom_xmat[geoms].reshape(-1, 3, 3)[:, :, 2]
        segs[c, :, 0] = d.geom_xpos[geoms] - half[:, None] * axis
        segs[c, :, 1] = d.geom_xpos[geoms] + half[:, None] * axis
        for k, (i, j) in enumerate(pairs):
            theirs[c, k] = mujoco.mj_geomDistance(m, d, geoms[i], geoms[j], 1.0, fromto)
    ours = hc.capsule_pair_distances(segs, radii, pairs)
    np.testing.assert_allclose(ours.distance, theirs, rtol=0, atol=1e-12)
    assert (ours.distance < 0).any() and (ours.distance > 0).any()  # random poses do self-collide
    # gradient on real poses (smooth pairs) vs central differences of the endpoints
    smooth = ours.flags == 0
    cases = np.stack([segs[:, pairs[:, 0]], segs[:, pairs[:, 1]]], axis=2)[smooth]
    fd = _fd_gradient(cases, np.zeros(2))
    np.testing.assert_allclose(ours.gradient[smooth], fd, rtol=1e-6, atol=1e-7)
