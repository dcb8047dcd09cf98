"""The mapping's self-collision term: which sphere pairs it penalises, its residuals and Jacobian, and its effect
on the validation's self-collision rate on real captured hands (LEAP, MediaPipe)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from hands.robot import load_hand
from retarget.errors import RetargetError
from retarget.mapping.geometry import hand_spheres
from retarget.mapping.problem import ProblemOptions, build_problem
from retarget.mapping.retargeter import mapping_spec
from retarget.mapping.rules import resolve_rule
from retarget.mapping.self_collision import (
    affine_basis,
    link_pair_overlap,
    self_collision_pairs,
    sphere_centres,
    sphere_gaps,
)
from retarget.validation.self_collision import (
    SelfCollisionChecker,
    rest_configuration,
    single_joint_limit_configurations,
)


@pytest.fixture(scope="module")
def leap():
    hand = load_hand("leap")
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    checker = SelfCollisionChecker(hand)
    return hand, spheres, checker, self_collision_pairs(hand, spheres, checker=checker)


def _link(spheres, a, b):
    return tuple(sorted((spheres[a].link, spheres[b].link)))


def test_pairs_follow_the_validation_and_skip_pairs_overlapping_at_rest(leap):
    hand, spheres, checker, sel = leap
    checked = set(checker.checked_link_pairs)
    pairs = np.asarray(sel.pairs)
    assert {_link(spheres, a, b) for a, b in pairs} <= checked
    radii = np.array([s.radius for s in spheres])
    gap_rest = sphere_gaps(sphere_centres(hand, spheres, rest_configuration(hand)), radii, pairs)
    assert np.all(gap_rest >= sel.margin_m)
    np.testing.assert_allclose(gap_rest, sel.rest_gap_m, atol=1e-12)
    assert np.all(sel.min_gap_m < sel.reach_m)
    # the known offender: LEAP's mcp_joint capsules overlap at rest though the servo boxes are 10 mm apart
    all_pairs = np.array([(a, b) for a in range(len(spheres)) for b in range(a + 1, len(spheres))
                          if _link(spheres, a, b) in checked])
    g_all = sphere_gaps(sphere_centres(hand, spheres, rest_configuration(hand)), radii, all_pairs)
    overlapping = {tuple(p) for p in all_pairs[g_all < sel.margin_m]}
    assert len(overlapping) == sel.n_overlap_at_rest > 0
    assert any("mcp_joint" in s for p in overlapping for s in _link(spheres, *p))
    assert not overlapping & {tuple(p) for p in pairs}
    # every candidate is accounted for by exactly one stage
    assert sel.n_candidates == sel.n_overlap_at_rest + sel.n_never_close + sel.n_never_deepest + len(sel)
    # counts measured for the built-in LEAP (3901 candidates -> 1212 pairs on 101 link pairs)
    assert 500 < len(sel) < 2000 and 60 < len(set(sel.link_pairs)) <= len(checked)


def test_palm_finger_pairs_are_penalised(leap):
    _, spheres, _, sel = leap
    links = set(sel.link_pairs)
    # the thumb ends in the palm in 57 % of MediaPipe frames without the term: the pair must be in it
    assert ("palm_lower", "thumb_dip") in links and ("palm_lower", "thumb_fingertip") in links
    palm = [p for p in sel.link_pairs if "palm_lower" in p]
    assert len(palm) > 50


def test_bad_arguments_raise(leap):
    hand, spheres, checker, _ = leap
    with pytest.raises(RetargetError, match="metres"):
        self_collision_pairs(hand, spheres, reach=10.0, checker=checker)  # millimetres
    with pytest.raises(RetargetError, match="margin"):
        self_collision_pairs(hand, spheres, margin=float("nan"), checker=checker)


def test_affine_basis_reconstructs_offsets():
    rng = np.random.default_rng(0)
    for dim in (0, 1, 2, 3):
        O = rng.normal(size=(12, dim)) @ rng.normal(size=(dim, 3)) + rng.normal(size=3) if dim else \
            np.tile(rng.normal(size=3), (4, 1))
        basis, lam = affine_basis(O)
        assert len(basis) == dim + 1
        np.testing.assert_allclose(lam @ O[basis], O, atol=1e-12)
        np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-12)


def _problem(hand, spheres):
    spec = mapping_spec(hand)
    _, corr = resolve_rule("C", spec.keypoint_frames, list(spec.fingers))
    return corr, build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=spheres, self_collision=True)


@pytest.mark.slow
def test_residuals_are_the_deepest_overlap_per_link_pair_and_jacobian_matches_fd(leap):
    hand, spheres, _, sel = leap
    corr, prob = _problem(hand, spheres)
    K = len(corr)
    radii = np.array([s.radius for s in spheres])
    pairs = np.asarray(sel.pairs)
    start = sum(g.size for g in prob.groups if g.name != "self_collision")
    assert [g.name for g in prob.groups][-1] == "self_collision"
    _, _, names = link_pair_overlap(spheres, sel, np.zeros((len(spheres), 3)),
                                    np.zeros((3 * len(spheres), prob.n_var)))
    palm_rows = np.array(["palm_lower" in nm for nm in names])
    rng = np.random.default_rng(3)
    active = palm_active = checked_fd = 0
    for _ in range(40):  # random poses until finger and palm rows have both been differentiated
        q = hand.random_q(rng)
        x = np.concatenate([hand.coupling.reduce(q)[0], np.zeros(6)])
        p = np.concatenate([rng.normal(0, 0.1, 3 * K), np.eye(4).ravel()])
        r, J = (np.asarray(v) for v in prob.residual_jacobian_fn(x, p))
        got = r.ravel()[start:]
        # independent value: NumPy max over each link pair's chosen sphere pairs of r_a + r_b + m − ‖c_a − c_b‖
        depth = -sphere_gaps(sphere_centres(hand, spheres, hand.coupling.expand(x[:hand.n_independent])),
                             radii, pairs) + sel.margin_m
        expect = {}
        for lp, dpt in zip(sel.link_pairs, depth):
            expect[lp] = max(expect.get(lp, -np.inf), dpt)
        want = np.maximum([expect[tuple(sorted(nm))] for nm in names], 0)
        np.testing.assert_allclose(got, want, atol=1e-12)
        new_palm = bool(np.any((got > 0) & palm_rows))
        if checked_fd >= 2 and not (new_palm and palm_active == 0):
            continue
        h = 1e-7
        Jfd = np.column_stack([
            (np.asarray(prob.residual_fn(x + h * e, p)).ravel() - np.asarray(prob.residual_fn(x - h * e, p)).ravel())
            / (2 * h) for e in np.eye(len(x))
        ])
        np.testing.assert_allclose(J[start:], Jfd[start:], atol=1e-7)
        checked_fd += 1
        active += int((got > 0).sum())
        palm_active += int(np.sum((got > 0) & palm_rows))
        if palm_active and checked_fd >= 3:
            break
    assert active > 5 and palm_active > 0  # finger and palm rows were exercised


def test_leap_mapping_with_the_term_collides_less_on_real_mediapipe():
    from retarget.mapping import ContactOptions, Retargeter

    hand = load_hand("leap")
    k = np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"][::40]
    checker = SelfCollisionChecker(hand)
    rates, errors = [], []
    for term in (False, True):
        # the compiled LM (gcc takes ~40-70 s for LEAP's term on a fresh cache, then it is cached on disk; IPOPT
        # over the symbolic problem was slower still: 230 s for these 16 frames)
        seq = Retargeter(hand, "C", wrist="free", contact=ContactOptions(self_collision=term)).map_sequence(k)
        rates.append(np.mean([checker.check(q).in_collision for q in seq.q]))
        errors.append(seq.summary()["mean_keypoint_error_mm"])
    assert rates[0] > 0.2  # the slice does collide without the term
    assert rates[1] <= rates[0] - 0.15, rates
    assert errors[1] < errors[0] + 10, errors  # the term costs accuracy, not an explosion


def test_culled_sampling_equals_the_scan_of_every_sample():
    """The frame-ball bound only skips samples that cannot matter: the same pairs and gaps as gaps of every
    candidate in every sample (the rule of self_collision_pairs' docstring, written out plainly)."""
    hand = load_hand("inspire")
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    checker = SelfCollisionChecker(hand)
    n, reach, margin = 300, 0.010, 1e-3
    sel = self_collision_pairs(hand, spheres, checker=checker, n_samples=n, reach=reach, margin=margin)
    checked = set(checker.checked_link_pairs)
    radii = np.array([s.radius for s in spheres])
    cand = np.array([(a, b) for a in range(len(spheres)) for b in range(a + 1, len(spheres))
                     if _link(spheres, a, b) in checked and (radii[a] > 0 or radii[b] > 0)])
    q_rest = rest_configuration(hand)
    cand = cand[sphere_gaps(sphere_centres(hand, spheres, q_rest), radii, cand) >= margin]
    limits = [q for _, _, q in single_joint_limit_configurations(hand, q_rest[hand.coupling.independent_index])]
    Q = np.vstack([q_rest[None], *(q[None] for q in limits), hand.random_q(np.random.default_rng(0), n)])
    g = sphere_gaps(sphere_centres(hand, spheres, Q), radii, cand)  # (samples, candidates): every one
    links = [_link(spheres, a, b) for a, b in cand]
    g_link = np.full_like(g, np.inf)
    for lp in set(links):
        on = np.array([x == lp for x in links])
        g_link[:, on] = g[:, on].min(axis=1, keepdims=True)
    keep = (g.min(axis=0) < reach) & np.any((g <= g_link) & (g_link < reach), axis=0)
    assert {tuple(p) for p in cand[keep]} == {tuple(p) for p in np.asarray(sel.pairs)} and keep.sum() > 20
    by_pair = dict(zip(map(tuple, cand[keep]), g.min(axis=0)[keep]))
    np.testing.assert_allclose(sel.min_gap_m, [by_pair[tuple(p)] for p in np.asarray(sel.pairs)], rtol=0, atol=1e-15)
