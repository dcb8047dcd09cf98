"""Force closure: cone/wrench formulas, analytic cases, 1000 random contact sets against scipy ConvexHull ε."""
from __future__ import annotations

import numpy as np
import pytest

from retarget import force_closure
from retarget.validation.errors import SolverError, ValidationInputError
from retarget.validation.force_closure import (
    batch_wrenches,
    contact_wrenches,
    ferrari_canny_hull,
    force_closure_batch,
    friction_cone_edges,
    hull_distance_qp,
    tangent_basis,
    torque_reference,
)

# Reference ε of a contact set whose origin lies exactly on the hull boundary is rounding noise (±1e-16);
# those sets are compared as "boundary", everything else by the sign of ε.
EPS_BOUNDARY = 1e-12


def random_contact_set(rng: np.random.Generator):
    """3-5 contacts: on a 5 cm sphere with perturbed inward normals, or in a box with roughly inward normals."""
    m = int(rng.integers(3, 6))
    if rng.random() < 0.5:
        u = rng.normal(size=(m, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        p, n = 0.05 * u, -u + 0.3 * rng.normal(size=(m, 3))
    else:
        p = rng.uniform(-0.05, 0.05, size=(m, 3))
        n = -p / np.linalg.norm(p, axis=1, keepdims=True) + 0.8 * rng.normal(size=(m, 3))
    return p, n / np.linalg.norm(n, axis=1, keepdims=True), float(rng.uniform(0.1, 1.0))


def sphere_points(dirs, r=0.04):
    d = np.asarray(dirs, dtype=float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return r * d, -d


# ------------------------------------------------------------------------------------------------ formulas
def test_cone_edges_make_half_angle_arctan_mu_and_span_the_tangent_circle():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[:3] = np.eye(3)  # axis-aligned normals: the helper vector must still not be parallel
    t1, t2 = tangent_basis(n)
    for a, b in ((t1, t2), (t1, n), (t2, n)):
        np.testing.assert_allclose(np.sum(a * b, axis=1), 0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(t1, axis=1), 1, atol=1e-14)
    np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-14)  # right-handed (t1, t2, n)
    mu, k = 0.7, 6
    f = friction_cone_edges(n, mu, k)
    assert f.shape == (50, 6, 3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 1, atol=1e-14)
    np.testing.assert_allclose(np.einsum("mkd,md->mk", f, n), np.cos(np.arctan(mu)), atol=1e-14)
    # consecutive edges are 2π/k apart around n
    tang = f - np.cos(np.arctan(mu)) * n[:, None]
    cosang = np.einsum("mkd,mkd->mk", tang, np.roll(tang, -1, axis=1)) / np.sin(np.arctan(mu)) ** 2
    np.testing.assert_allclose(cosang, np.cos(2 * np.pi / k), atol=1e-12)


def test_wrench_is_force_and_scaled_moment_about_the_reference():
    p = np.array([[0.03, 0.0, 0.0], [0.0, 0.02, 0.01]])
    n = np.array([[-1.0, 0, 0], [0, -1.0, 0]])
    c, rho = torque_reference(p)
    np.testing.assert_allclose(c, p.mean(0))
    assert rho == pytest.approx(np.linalg.norm(p - c, axis=1).max())
    f = friction_cone_edges(n, 0.5, 4)
    W = contact_wrenches(p, f, c, rho)
    assert W.shape == (6, 8)
    np.testing.assert_allclose(W[:3, 5], f[1, 1])
    np.testing.assert_allclose(W[3:, 5], np.cross(p[1] - c, f[1, 1]) / rho, atol=1e-15)
    c2, rho2 = torque_reference(p, center=np.zeros(3), torque_scale=0.1)
    assert rho2 == 0.1 and np.all(c2 == 0)


# ------------------------------------------------------------------------------------------------ analytic
def test_two_opposing_frictionless_contacts_are_not_closure():
    p, n = sphere_points([[1, 0, 0], [-1, 0, 0]])
    r = force_closure(p, n, mu=0.0)
    assert not r.is_force_closure and r.verdict == "rank_deficient" and r.margin == 0.0
    assert r.distance < 1e-12 and r.rank == 1  # the origin is in the (flat) hull, not inside it


def test_two_opposing_contacts_with_friction_cannot_resist_torque_about_their_axis():
    p, n = sphere_points([[1, 0, 0], [-1, 0, 0]])
    r = force_closure(p, n, mu=1.0)
    assert not r.is_force_closure and r.rank == 5 and r.verdict == "rank_deficient"


def test_frictionless_contacts_on_a_sphere_are_never_closure():
    # all normals pass through the centre: no contact force makes a moment about it
    p, n = sphere_points(np.vstack([np.eye(3), -np.eye(3)]))
    r = force_closure(p, n, mu=0.0, center=np.zeros(3))
    assert not r.is_force_closure and r.rank == 3


@pytest.mark.parametrize(
    "name,dirs,mu",
    [
        ("three at 120 deg on the equator", [[1, 0, 0], [-0.5, 0.866025403784, 0], [-0.5, -0.866025403784, 0]], 0.5),
        ("tetrahedron", [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], 0.3),
        ("octahedron", np.vstack([np.eye(3), -np.eye(3)]), 0.2),
    ],
)
def test_contacts_with_friction_on_a_sphere_in_symmetric_configurations_are_closure(name, dirs, mu):
    p, n = sphere_points(dirs)
    r = force_closure(p, n, mu=mu, center=np.zeros(3))
    eps = ferrari_canny_hull(r.wrenches)
    assert r.is_force_closure and r.verdict == "closure", name
    assert r.margin == pytest.approx(eps, rel=1e-9, abs=1e-12), name
    assert r.distance < 1e-9 and r.rank == 6


def test_three_equator_contacts_lose_closure_when_friction_vanishes_and_margin_grows_with_mu():
    p, n = sphere_points([[1, 0, 0], [-0.5, 0.866025403784, 0], [-0.5, -0.866025403784, 0]])
    margins = [force_closure(p, n, mu=mu, center=np.zeros(3)).margin for mu in (0.0, 0.2, 0.5, 1.0)]
    assert margins[0] <= 0
    assert 0 < margins[1] < margins[2] < margins[3]


def test_contacts_all_on_one_side_are_outside_with_the_exact_distance():
    # three contacts pushing along +z only (normals +z): no wrench has a negative force z component
    p = np.array([[0.0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]])
    n = np.tile([0.0, 0, 1.0], (3, 1))
    r = force_closure(p, n, mu=0.5)
    assert r.verdict == "outside" and r.margin < 0
    # the hull's closest point to the origin: check it against the KKT condition of the QP
    x = r.wrenches @ r.weights
    assert np.linalg.norm(x) == pytest.approx(-r.margin, rel=1e-9)
    assert np.min(r.wrenches.T @ x) >= x @ x - 1e-10


def test_margin_does_not_depend_on_the_length_unit():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p, n, mu = random_contact_set(rng)
        a, b = force_closure(p, n, mu), force_closure(p * 1000.0, n, mu)
        assert a.verdict == b.verdict
        assert a.margin == pytest.approx(b.margin, rel=1e-7, abs=1e-10)


# ------------------------------------------------------------------------------------------------ ground truth
@pytest.fixture(scope="module")
def random_sets():
    rng = np.random.default_rng(20251)
    sets = [random_contact_set(rng) for _ in range(1000)]
    W, counts = batch_wrenches([s[0] for s in sets], [s[1] for s in sets], np.array([s[2] for s in sets]))
    eps = np.array([ferrari_canny_hull(W[b, :, : counts[b]]) for b in range(len(sets))])
    return sets, W, counts, eps


def test_qp_verdict_equals_convexhull_on_1000_random_contact_sets(random_sets):
    sets, W, counts, eps = random_sets
    res = [force_closure(p, n, mu) for p, n, mu in sets]
    verdict = np.array([r.is_force_closure for r in res])
    margin = np.array([r.margin for r in res])
    boundary = np.abs(eps) <= EPS_BOUNDARY
    inside, outside = eps > EPS_BOUNDARY, eps < -EPS_BOUNDARY
    # both verdicts occur often: the test can fail either way
    assert 200 < inside.sum() < 800 and outside.sum() > 200
    assert np.array_equal(verdict[~boundary], inside[~boundary])
    # exact-boundary sets (3 contacts, a cone that misses the contacts' plane): not closure, margin 0
    assert all(res[i].verdict in ("boundary", "rank_deficient") for i in np.flatnonzero(boundary))
    assert np.all(margin[boundary] == 0.0)
    # inside: the margin is an upper bound on ε and (here) equal to it in every case
    assert np.all(margin[inside] >= eps[inside] - 1e-12)
    np.testing.assert_allclose(margin[inside], eps[inside], rtol=1e-9, atol=1e-12)
    # outside: margin = −distance to the hull; ε = −(distance to the most violated facet plane) ≥ it in
    # magnitude ordering: dist(0, hull) ≥ max facet violation, so margin ≤ ε, and both rank the sets alike
    assert np.all(margin[outside] <= eps[outside] + 1e-12)
    assert np.corrcoef(margin[outside], eps[outside])[0, 1] > 0.95
    assert all(r.status in ("optimal", "infeasible") for r in res)


def test_batched_cpp_equals_single_qp_on_the_random_sets(random_sets):
    sets, W, counts, eps = random_sets
    batch = force_closure_batch([s[0] for s in sets], [s[1] for s in sets], np.array([s[2] for s in sets]))
    single = [force_closure(p, n, mu) for p, n, mu in sets[:300]]
    assert list(batch.verdict[:300]) == [r.verdict for r in single]
    np.testing.assert_allclose(batch.margin[:300], [r.margin for r in single], atol=1e-10)
    np.testing.assert_allclose(batch.distance[:300], [r.distance for r in single], atol=1e-10)
    boundary = np.abs(eps) <= EPS_BOUNDARY
    assert np.array_equal(batch.is_force_closure[~boundary], eps[~boundary] > 0)
    assert not batch.margin.flags.writeable


def test_osqp_backend_agrees_with_daqp_on_the_distance(random_sets):
    sets, W, counts, eps = random_sets
    for b in range(40):
        Wb = W[b, :, : counts[b]]
        d1, lam1, st1, _ = hull_distance_qp(Wb, "daqp")
        d2, lam2, st2, it2 = hull_distance_qp(Wb, "osqp")
        assert st1 in ("optimal", "infeasible") and "solved" in st2 and it2 > 0
        assert d2 == pytest.approx(d1, abs=1e-7)
        assert lam2.min() >= 0 and lam2.sum() == pytest.approx(1)
    batch = force_closure_batch([s[0] for s in sets[:40]], [s[1] for s in sets[:40]],
                                np.array([s[2] for s in sets[:40]]), backend="osqp")
    ref = force_closure_batch([s[0] for s in sets[:40]], [s[1] for s in sets[:40]], np.array([s[2] for s in sets[:40]]))
    assert list(batch.verdict) == list(ref.verdict)


def test_batch_accepts_contact_sets_of_different_sizes_and_frictionless_sets():
    rng = np.random.default_rng(5)
    sets = [random_contact_set(rng) for _ in range(30)]
    mus = np.array([0.0 if i % 5 == 0 else s[2] for i, s in enumerate(sets)])
    batch = force_closure_batch([s[0] for s in sets], [s[1] for s in sets], mus)
    for i, (p, n, _) in enumerate(sets):
        r = force_closure(p, n, mus[i])
        assert batch.verdict[i] == r.verdict and batch.margin[i] == pytest.approx(r.margin, abs=1e-10)


# ------------------------------------------------------------------------------------------------ bad input
def test_empty_contact_set_is_a_clear_error():
    with pytest.raises(ValidationInputError, match="empty contact set"):
        force_closure(np.zeros((0, 3)), np.zeros((0, 3)), 0.5)
    with pytest.raises(ValidationInputError, match="empty"):
        force_closure_batch([np.zeros((0, 3))], [np.zeros((0, 3))], 0.5)


@pytest.mark.parametrize(
    "points,normals,mu,k,match",
    [
        (np.full((3, 3), np.nan), np.ones((3, 3)), 0.5, 6, "NaN"),
        (np.zeros((3, 3)), np.zeros((3, 3)), 0.5, 6, "zero length"),
        (np.zeros((3, 2)), np.ones((3, 2)), 0.5, 6, r"shape \(m, 3\)"),
        (np.zeros((3, 3)), np.ones((2, 3)), 0.5, 6, "normals must have"),
        (np.zeros((3, 3)), np.ones((3, 3)), -0.1, 6, "mu must be"),
        (np.zeros((3, 3)), np.ones((3, 3)), 0.5, 2, "k must be"),
    ],
)
def test_bad_contact_input_names_the_problem(points, normals, mu, k, match):
    with pytest.raises(ValidationInputError, match=match):
        force_closure(points, normals, mu, k)


def test_unknown_solver_lists_the_available_ones():
    p, n = sphere_points([[1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    with pytest.raises(SolverError, match="available: .*daqp"):
        force_closure(p, n, 0.5, solver="gurobi-nonexistent")
