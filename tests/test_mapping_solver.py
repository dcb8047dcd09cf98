"""The compiled LM kernel (cpp_ext/src/lm_solver.cpp) against its NumPy twin, and the IRLS opening of warm frames.

The kernel's speed-ups (allocation-free work arrays, Jacobian columns that are exactly zero skipped, a sparse
Cholesky in a fill-reducing order) are purely numerical: the twin does none of them (dense H, np.linalg.solve),
so equality with the twin to 1e-8 is what shows they change nothing but rounding.
"""
from __future__ import annotations

import numpy as np
import pytest
from _mapping_support import fk_targets, rule_correspondences, solver_bounds

from hands.robot import load_hand
from retarget.errors import RetargetError
from retarget.mapping import ProblemOptions, Retargeter, SolverOptions, build_problem
from retarget.mapping.costs import KeypointCost
from retarget.mapping.solvers import CompiledProblem, _solve_lm_numpy, solve_lm


def _sequence(hand, corr, T, rng, noise, margin):
    """A smooth joint path (so frames after the first are warm-started) with noisy FK targets."""
    q0, q1 = hand.random_q(rng, 2, margin=margin)
    qs = [q0 + (q1 - q0) * t / max(T - 1, 1) for t in range(T)]
    return np.array([np.concatenate([fk_targets(hand, corr, q, np.eye(4)) + rng.normal(0, noise, 3 * len(corr)),
                                     np.eye(4).ravel()]) for q in qs])


@pytest.fixture(scope="module")
def shadow_problems():
    hand = load_hand("shadow")
    corr = rule_correspondences(hand, "B")
    probs = {k: build_problem(hand, corr, ProblemOptions(wrist="free", keypoint_cost=KeypointCost(kernel=k)))
             for k in ("norm", "huber", "squared")}
    return hand, corr, probs


@pytest.mark.parametrize("kernel", ["norm", "huber", "squared"])
@pytest.mark.parametrize("irls", [0, 1, 3])
def test_compiled_kernel_equals_numpy_twin(shadow_problems, kernel, irls):
    """30 variables, bounds active (targets near the joint limits), warm frames: both models, every kernel."""
    hand, corr, probs = shadow_problems
    prob = probs[kernel]
    rng = np.random.default_rng(11)
    params = _sequence(hand, corr, 6, rng, noise=0.004, margin=0.0)
    x0 = np.concatenate([np.clip(np.full(hand.n_independent, 0.2), hand.lower_independent, hand.upper_independent),
                         np.zeros(6)])
    opts = SolverOptions(irls_iterations=irls, smoothness=1e-5, restarts=2)
    fast = solve_lm(prob, params, x0, opts, CompiledProblem(prob))
    assert fast.backend == "compiled"
    lo, hi = solver_bounds(prob)
    ref = _solve_lm_numpy(prob, params, x0, lo, hi, np.full(prob.n_var, 1e-5), opts)
    np.testing.assert_array_equal(fast.status, ref.status)
    np.testing.assert_array_equal(fast.iterations, ref.iterations)
    # Squared residuals: a well-conditioned problem, the two agree to rounding. Norm and Huber minima lie in flat
    # valleys (F changes by ~1e-11 along them), where rounding moves x by up to ~4e-8 rad; the kernel before
    # these speed-ups differed from the twin by as much (measured: 9e-9 norm, 4e-8 Huber) on this very case.
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-12 if kernel == "squared" else 2e-7)
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=1e-8)
    # the case is not trivial: some joint ends on a bound, and the frames take several iterations
    assert np.any((fast.x <= lo + 1e-12) | (fast.x >= hi - 1e-12))
    assert np.all(fast.iterations[1:] >= 2)


def test_cold_solves_ignore_the_irls_opening(shadow_problems):
    """Cold starts and restarts run the exact model whatever irls_iterations says: results are bit-identical."""
    hand, corr, probs = shadow_problems
    prob = probs["norm"]
    params = _sequence(hand, corr, 3, np.random.default_rng(5), noise=0.003, margin=0.1)
    x0 = np.zeros(prob.n_var)
    cp = CompiledProblem(prob)
    a = solve_lm(prob, params, x0, SolverOptions(warm_start=False, irls_iterations=0), cp)
    b = solve_lm(prob, params, x0, SolverOptions(warm_start=False, irls_iterations=5), cp)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    # ... and warm frames do use it (else the option would be dead)
    c = solve_lm(prob, params, x0, SolverOptions(irls_iterations=0), cp)
    d = solve_lm(prob, params, x0, SolverOptions(irls_iterations=5), cp)
    np.testing.assert_array_equal(c.x[0], d.x[0])
    assert not np.array_equal(c.x[1:], d.x[1:])


def test_irls_iterations_are_validated():
    with pytest.raises(RetargetError, match="irls_iterations must be >= 0"):
        SolverOptions(irls_iterations=-1)


def test_irls_opening_on_real_sequence_is_faster_at_the_same_error():
    """DexMV on Shadow (rule C, free wrist): one IRLS step per warm frame against the exact model throughout:
    far fewer iterations (measured 519 vs 685), every frame converged, keypoint error and objective unchanged."""
    from conftest import shared_path

    k = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"][:60]
    hand = load_hand("shadow")
    exact = Retargeter(hand, "C", wrist="free", solver_options=SolverOptions(irls_iterations=0)).map_sequence(k)
    fast = Retargeter(hand, "C", wrist="free", solver_options=SolverOptions(irls_iterations=1)).map_sequence(k)
    assert fast.converged.all() and exact.converged.all()
    it_fast, it_exact = fast.iterations[1:].sum(), exact.iterations[1:].sum()
    assert it_fast <= 0.8 * it_exact, (it_fast, it_exact)
    e_fast, e_exact = np.mean(fast.keypoint_error), np.mean(exact.keypoint_error)
    assert abs(e_fast - e_exact) < 0.05 * e_exact, (e_fast * 1e3, e_exact * 1e3)
    assert np.mean(fast.cost) <= 1.01 * np.mean(exact.cost)
