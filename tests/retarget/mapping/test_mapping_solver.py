"""The compiled LM kernel (cpp_ext/src/lm_solver.cpp) against its NumPy twin, and the IRLS opening of warm frames.

The kernel's speed-ups (allocation-free work arrays, Jacobian columns that are exactly zero skipped, a sparse
Cholesky in a fill-reducing order) are purely numerical: the twin does none of them (dense H, np.linalg.solve),
so equality with the twin to 1e-8 is what shows they change nothing but rounding.
"""
from __future__ import annotations

import numpy as np
import pytest

from _mapping_support import fk_targets, rule_correspondences, solver_bounds
from conftest import shared_path
from hands.robot import load_hand
from retarget.errors import RetargetError
from retarget.mapping import MappingOptions, ProblemOptions, Retargeter, SolverOptions, build_problem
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
    # Results, not paths: iteration counts and which stopping test fired depend on rounding (they differed on an
    # AMD EPYC, 21/14 against 25/12 iterations, at the same solution), so only convergence is compared.
    np.testing.assert_array_equal(fast.status <= 2, ref.status <= 2)
    assert np.all(fast.status <= 2)
    # Squared residuals: well conditioned, the minimiser is sharp and x agrees. Norm and Huber minima lie in flat
    # valleys (F changes by ~1e-11 along them: joints the matched points leave nearly free) where rounding and
    # the stopping point move x by up to milliradians; what both minimise, the cost, and where the robot's
    # points end (the residuals) agree.
    if kernel == "squared":
        np.testing.assert_allclose(fast.x, ref.x, atol=1e-8)
    # the solvers stop once a step lowers F by less than cost_tolerance·(F + 1): two stopping points differ by
    # at most about that (measured: 3e-7 at F = 0.024)
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=0, atol=opts.cost_tolerance * (1 + ref.cost.max()))
    # where the robot's points end: to rounding for squared residuals; in the flat valleys of the robust kernels
    # a cost change of 3e-7 moved them by up to 0.27 mm (measured), so 0.5 mm
    np.testing.assert_allclose(fast.residuals, ref.residuals, atol=1e-8 if kernel == "squared" else 5e-4)
    # the case is not trivial: some joint ends on a bound, and the frames take several iterations
    assert np.any((fast.x <= lo + 1e-12) | (fast.x >= hi - 1e-12))
    assert np.all(fast.iterations[1:] >= 2)


@pytest.fixture(scope="module")
def inspire_object_problem():
    """Inspire, rule C, fixed wrist, self-collision on, and a box across the fingertip targets of a grasp pose."""
    from retarget.mapping.geometry import hand_spheres
    from retarget.mapping.retargeter import mapping_spec

    hand = load_hand("inspire")
    corr = rule_correspondences(hand, "C")
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    rng = np.random.default_rng(3)
    qs = hand.random_q(rng, 4, margin=0.15)
    tips = [i for i, c in enumerate(corr) if c.keypoint.endswith("_tip")]
    frames = []
    for q in qs:
        tgt = fk_targets(hand, corr, q, np.eye(4))
        T_wo = np.eye(4)
        T_wo[:3, 3] = tgt.reshape(-1, 3)[tips[1]]  # the box sits on the index tip target: the term must act
        frames.append(np.concatenate([tgt, np.eye(4).ravel(), np.linalg.inv(T_wo).ravel()]))
    prob = build_problem(hand, corr, ProblemOptions(), spheres=spheres, object_parts=_two_boxes(), self_collision=True)
    return hand, prob, np.array(frames)


def _two_boxes():
    """Two boxes as one object (a union of convex parts), so the min over parts is exercised."""
    import trimesh

    from retarget.mapping import ConvexParts

    return ConvexParts.from_meshes([trimesh.creation.box((0.03, 0.03, 0.03)), trimesh.creation.box((0.01, 0.06, 0.01))])


def test_penetration_rows_skip_only_links_clear_of_the_object(inspire_object_problem):
    """Without self-collision the C++ core skips a link whose spheres a plane keeps clear of the object: its rows
    (at the x the solver reaches in one step from many starts, far from and deep in the two boxes) equal the NumPy
    twin's, which scans every sphere, to 1e-12."""
    from retarget.mapping.geometry import hand_spheres
    from retarget.mapping.retargeter import mapping_spec
    from retarget.mapping.solvers import evaluate_problem

    hand, _, params = inspire_object_problem
    prob = build_problem(hand, rule_correspondences(hand, "C"), ProblemOptions(),
                         spheres=hand_spheres(hand, mapping_spec(hand).fingers), object_parts=_two_boxes(),
                         self_collision=False)
    compiled = CompiledProblem(prob)
    lo, hi = solver_bounds(prob)
    rng = np.random.default_rng(11)
    rt = prob.runtime
    active = 0
    for p in params:
        for _ in range(6):
            x0 = lo + rng.uniform(0, 1, prob.n_var) * (hi - lo)
            sol = solve_lm(prob, p[None], x0, SolverOptions(max_iterations=1, restarts=0, warm_start=False), compiled)
            r_np, _ = evaluate_problem(prob, sol.x[0], p)
            np.testing.assert_allclose(sol.residuals[0], r_np, rtol=0, atol=1e-12)
            active += int((r_np[rt.n_generated:rt.n_generated + rt.penetration_rows] > 0).sum())
    assert active > 0  # some links were near the boxes (rows active), the others skipped


def test_runtime_rows_equal_the_symbolic_objective(inspire_object_problem):
    """The penetration and self-collision rows the C++ kernel computes at run time (from link poses, planes as
    data) equal the NumPy twin's and the whole objective written in CasADi SX, and their Jacobians equal SX's."""
    from retarget.mapping.solvers import evaluate_problem

    hand, prob, params = inspire_object_problem
    names = [g.name for g in prob.groups]
    assert "penetration" in names and "self_collision" in names
    sol = solve_lm(prob, params, np.zeros(prob.n_var), SolverOptions(restarts=2), CompiledProblem(prob))
    assert sol.backend == "compiled"
    k = prob.runtime.n_generated
    active = 0
    for t in range(len(params)):
        r_sx, J_sx = (np.asarray(v) for v in prob.residual_jacobian_fn(sol.x[t], params[t]))
        r_np, J_np = evaluate_problem(prob, sol.x[t], params[t])
        np.testing.assert_allclose(sol.residuals[t], r_sx.ravel(), atol=1e-12)  # C++ rows
        np.testing.assert_allclose(r_np, r_sx.ravel(), atol=1e-12)
        np.testing.assert_allclose(J_np, J_sx, atol=1e-10)
        active += int(np.count_nonzero(sol.residuals[t, k:] > 0))
        # and away from the solution, where more rows are active
        x = sol.x[t] + np.random.default_rng(t).normal(0, 0.05, prob.n_var)
        x = np.clip(x, prob.lower, prob.upper)
        r_sx, J_sx = (np.asarray(v) for v in prob.residual_jacobian_fn(x, params[t]))
        r_np, J_np = evaluate_problem(prob, x, params[t])
        np.testing.assert_allclose(r_np, r_sx.ravel(), atol=1e-12)
        np.testing.assert_allclose(J_np, J_sx, atol=1e-10)
        active += int(np.count_nonzero(r_np[k:] > 0))
    assert active >= 4, active  # the hinge rows were exercised, not only the keypoints


def test_compiled_and_numpy_twin_agree_with_an_object(inspire_object_problem):
    hand, prob, params = inspire_object_problem
    opts = SolverOptions(restarts=2)
    x0 = np.zeros(prob.n_var)
    fast = solve_lm(prob, params, x0, opts, CompiledProblem(prob))
    lo, hi = solver_bounds(prob)
    ref = _solve_lm_numpy(prob, params, x0, lo, hi, np.zeros(prob.n_var), opts)
    np.testing.assert_array_equal(fast.status <= 2, ref.status <= 2)
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-5)


def test_a_new_object_compiles_nothing(inspire_object_problem):
    """The compiled library depends on hand, rule and wrist mode only: another object (or none, with
    self-collision), margin or weight reuses it; and it is small."""
    import trimesh

    from retarget.mapping import ConvexParts

    hand, prob, params = inspire_object_problem
    first = CompiledProblem(prob)
    other = ConvexParts.from_meshes([trimesh.creation.icosphere(radius=0.04)])
    prob2 = build_problem(hand, prob.correspondences, ProblemOptions(penetration_weight=3e3, penetration_margin=1e-3),
                          spheres=prob.spheres, object_parts=other, self_collision=True)
    prob3 = build_problem(hand, prob.correspondences, ProblemOptions(), spheres=prob.spheres, self_collision=True)
    for p2 in (prob2, prob3):
        again = CompiledProblem(p2)
        assert again.library.path == first.library.path and not again.library.compiled_now
    assert first.library.source.stat().st_size < 1_000_000  # hand-only code: ~0.2 MB, ~1 s of gcc
    plain = build_problem(hand, prob.correspondences, ProblemOptions())  # no spheres: the object-free kernel
    assert CompiledProblem(plain).library.path != first.library.path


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
    exact = Retargeter(hand, "C", wrist="free", options=MappingOptions(solver_options=SolverOptions(irls_iterations=0))).map_sequence(k)
    fast = Retargeter(hand, "C", wrist="free", options=MappingOptions(solver_options=SolverOptions(irls_iterations=1))).map_sequence(k)
    assert fast.converged.all() and exact.converged.all()
    it_fast, it_exact = fast.iterations[1:].sum(), exact.iterations[1:].sum()
    assert it_fast <= 0.8 * it_exact, (it_fast, it_exact)
    e_fast, e_exact = np.mean(fast.keypoint_error), np.mean(exact.keypoint_error)
    assert abs(e_fast - e_exact) < 0.05 * e_exact, (e_fast * 1e3, e_exact * 1e3)
    assert np.mean(fast.cost) <= 1.01 * np.mean(exact.cost)


def test_shift_lengths_in_the_core_equal_numpy():
    """The contact correction's closed-form shift lengths (C++ core) against the NumPy reference, on a union of
    parts with spheres inside, outside and between them."""
    import trimesh

    from hands import _core
    from retarget.mapping import ConvexParts
    from retarget.mapping.contact import _fibonacci_directions, _shift_lengths, _shift_lengths_numpy

    a = trimesh.creation.box((0.04, 0.04, 0.1))
    b = trimesh.creation.icosphere(radius=0.03)
    b.apply_translation([0.05, 0, 0])
    parts = ConvexParts.from_meshes([a, b])
    rng = np.random.default_rng(0)
    U = _fibonacci_directions(300)
    for _ in range(5):
        c = rng.uniform(-0.06, 0.08, (12, 3))
        goal = rng.uniform(0.0, 0.012, 12)
        ref = _shift_lengths_numpy(c, goal, parts, U)
        n, d, starts = parts.stacked_planes
        exact = _core.shift_lengths(c, goal, n, d, starts, U, prune=False)
        assert np.isfinite(ref).any() and (ref > 0).any()
        np.testing.assert_allclose(exact, ref, rtol=1e-12, atol=1e-15)
        pruned = _shift_lengths(c, goal, parts, U)  # what palm_shift uses: the same argmin and minimum
        assert np.argmin(pruned) == np.argmin(ref)
        assert pruned.min() == pytest.approx(ref.min(), rel=1e-12, abs=1e-15)
        assert np.all(pruned <= ref + 1e-15)


def test_palm_shift_in_the_core_equals_the_numpy_loop():
    """The contact correction's whole frame loop (C++ core: grid, the previous frame's direction, two local rounds)
    against its NumPy reference, on the DexMV capture's proximal joints in the bottle's hull and on random spheres
    in a three-part union (parts cleared by some spheres only, frames all clear, a non-finite frame): the same
    shifts to 1e-12 m (the search's choices coincide)."""
    import trimesh

    from retarget.mapping import ConvexParts
    from retarget.mapping.contact import PROXIMAL_KEYPOINTS, _palm_shift_numpy, palm_shift
    from transfer.objects import load_object

    z = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    k = z["keypoints_cam"][40:80]
    T = np.tile(np.eye(4), (len(k), 1, 1))
    T[:, :3, :] = z["mustard_pose_cam"][40:80]
    T_ow = np.linalg.inv(T)
    c = np.einsum("tij,tkj->tki", T_ow[:, :3, :3], k[:, PROXIMAL_KEYPOINTS]) + T_ow[:, None, :3, 3]
    bottle = ConvexParts.from_meshes([load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj")).mesh])
    r = np.full(len(PROXIMAL_KEYPOINTS), 0.009)
    got, ref = palm_shift(c, r, bottle), _palm_shift_numpy(c, r, bottle)
    assert (np.linalg.norm(ref, axis=1) > 0.005).sum() >= 20  # the capture is inside: real shifts
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    meshes = [trimesh.creation.icosphere(subdivisions=2, radius=0.03).apply_translation([0.045 * j, 0, 0])
              for j in range(3)]
    parts = ConvexParts.from_meshes(meshes, max_faces=64)
    rng = np.random.default_rng(5)
    c = rng.uniform([-0.04, -0.03, -0.03], [0.13, 0.03, 0.03], (12, 20, 3))
    c[3] += 1.0  # a frame whose spheres all clear
    c[7, 2] = np.nan  # a non-finite frame
    radii = rng.uniform(0.002, 0.01, 20)
    got, ref = palm_shift(c, radii, parts), _palm_shift_numpy(c, radii, parts)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert (got[3] == 0).all() and np.isnan(got[7]).all() and (np.linalg.norm(got, axis=1) > 0.01).sum() >= 8


def test_the_kernel_compiles_while_the_pairs_are_sampled(tmp_path, monkeypatch):
    """With self-collision, build_problem hands its kernel to ``on_kernel`` before it samples the pairs, and the
    retargeter's background compile (solvers.start_compile) leaves the library that CompiledProblem then loads
    from the cache: built once, in an empty cache."""
    import retarget.mapping.problem as problem_module
    from retarget.mapping.geometry import hand_spheres
    from retarget.mapping.retargeter import mapping_spec
    from retarget.mapping.solvers import start_compile

    monkeypatch.setenv("RETARGET_CACHE_DIR", str(tmp_path))
    hand = load_hand("inspire")
    events, threads = [], []
    sample = problem_module.self_collision_pairs

    def recorded_sampling(*a, **kw):
        events.append("pairs")
        return sample(*a, **kw)

    def prefetch(fn):
        events.append("kernel")
        threads.append(start_compile(fn))

    monkeypatch.setattr(problem_module, "self_collision_pairs", recorded_sampling)
    prob = build_problem(hand, rule_correspondences(hand, "C"), ProblemOptions(),
                         spheres=hand_spheres(hand, mapping_spec(hand).fingers), self_collision=True,
                         on_kernel=prefetch)
    assert events == ["kernel", "pairs"]
    threads[0].join(timeout=300)
    compiled = CompiledProblem(prob)
    assert compiled.backend == "compiled" and not compiled.library.compiled_now
    assert compiled.library.path.parent.parent == tmp_path
