"""Which sphere pairs the mapping's self-collision term penalises (:func:`self_collision_pairs`).

The term (in :func:`retarget.mapping.problem.build_problem`) is Σ_(a,b) w·max(0, r_a + r_b + m − ‖c_a − c_b‖)²
over the pairs chosen here. The spheres only approximate the links (capsules fitted around boxes are fatter than
the boxes), so pairing every sphere with every other both penalises contacts that do not exist (spheres that
overlap at rest keep the penalty on at every frame and drag the hand) and produces thousands of pairs whose
generated code a C compiler cannot digest in reasonable time. The selection follows the validation
(:class:`retarget.validation.self_collision.SelfCollisionChecker`), so the term penalises what the check flags.

The term has one residual per link pair (:func:`link_pair_overlap`), the deepest overlap among that link
pair's sphere pairs, so its generated code grows with the sphere pairs only through a few scalar operations each
(the n-wide Jacobian row is formed once per link pair): a per-sphere-pair residual made gcc run for more than
15 minutes on Shadow's pairs.
"""
from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hands.arrays import read_only

from ..errors import RetargetError
from ..validation.self_collision import SelfCollisionChecker, rest_configuration, single_joint_limit_configurations
from .geometry import Sphere

DEFAULT_REACH_M = 0.010
DEFAULT_SAMPLES = 2000


@dataclass(frozen=True)
class SelfCollisionPairs:
    """The chosen sphere pairs and how each stage of the rule narrowed them (see :func:`self_collision_pairs`).

    ``pairs`` (n, 2) sphere indices (a < b); ``link_pairs`` the (link_a, link_b) pair of each row;
    ``rest_gap_m`` the surface gap ‖c_a − c_b‖ − r_a − r_b of each chosen pair at the rest pose and
    ``min_gap_m`` the smallest gap over the samples. Counts: ``n_candidates`` sphere pairs on a checked link
    pair (point–point pairs left out), ``n_overlap_at_rest`` dropped for overlapping within the margin at rest,
    ``n_never_close`` dropped for staying farther than ``reach_m`` in every sample, ``n_never_deepest`` dropped
    (of the rest) for never being their link pair's closest sphere pair in a sample where it is within reach."""

    pairs: np.ndarray
    link_pairs: tuple[tuple[str, str], ...]
    rest_gap_m: np.ndarray
    min_gap_m: np.ndarray
    n_candidates: int
    n_overlap_at_rest: int
    n_never_close: int
    n_never_deepest: int
    n_checked_link_pairs: int
    margin_m: float
    reach_m: float
    n_samples: int
    seed: int

    def __len__(self) -> int:
        return len(self.pairs)

    def summary(self) -> str:
        return (f"{len(self.pairs)} sphere pairs on {len(set(self.link_pairs))}/{self.n_checked_link_pairs} checked "
                f"link pairs: {self.n_candidates} candidates, {self.n_overlap_at_rest} overlap at rest (gap < "
                f"{self.margin_m * 1e3:g} mm), {self.n_never_close} never within {self.reach_m * 1e3:g} mm in "
                f"{self.n_samples} samples, {self.n_never_deepest} never the closest of their link pair")


def sphere_gaps(centres: np.ndarray, radii: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Surface gap g_ab = ‖c_a − c_b‖ − r_a − r_b of each pair (negative: the spheres overlap).

    ``centres`` (..., S, 3) in one frame, ``radii`` (S,), ``pairs`` (n, 2) -> (..., n)."""
    d = np.linalg.norm(centres[..., pairs[:, 0], :] - centres[..., pairs[:, 1], :], axis=-1)
    return d - radii[pairs[:, 0]] - radii[pairs[:, 1]]


def sphere_centres(hand, spheres: Sequence[Sphere], q: np.ndarray) -> np.ndarray:
    """Sphere centres c_j(q) in the hand's root frame for full configurations q (..., n) -> (..., S, 3)."""
    frames = sorted({s.frame for s in spheres})
    idx = np.array([frames.index(s.frame) for s in spheres])
    off = np.array([s.offset for s in spheres], float)
    T = hand.fk(q, frames)  # (..., F, 4, 4)
    T = np.take(T, idx, axis=-3)
    R, t = T[..., :3, :3], T[..., :3, 3]
    return np.einsum("...ij,...j->...i", R, off) + t


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def self_collision_pairs(
    hand,
    spheres: Sequence[Sphere],
    *,
    margin: float = 1e-3,
    reach: float = DEFAULT_REACH_M,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    checker=None,
) -> SelfCollisionPairs:
    """The sphere pairs the self-collision term penalises. Sphere pair (a, b) is kept when all hold:

    1. its links (l_a, l_b) are a pair the validation checks (``SelfCollisionChecker(hand).checked_link_pairs``:
       not the same or adjacent bodies, not intersecting at rest, not a joint stop). This includes palm–finger
       and same-finger non-adjacent pairs (e.g. a thumb tip against the palm), exactly where the check looks;
    2. not both are points (r_a = r_b = 0: mesh or box-corner samples bound no volume against each other);
    3. at the rest pose (:func:`retarget.validation.self_collision.rest_configuration`) the gap
       g_ab = ‖c_a − c_b‖ − r_a − r_b is at least the term's margin m, i.e. the penalty
       max(0, r_a + r_b + m − ‖c_a − c_b‖) is off at rest. Spheres overlapping there do so because the fitted
       capsules are fatter than the links (the validation found the links apart at rest): penalising them would
       pull every frame away from a pose the check accepts;
    4. g_ab < ``reach`` (default 10 mm) in at least one of ``n_samples`` (default 2000) configurations drawn
       uniformly within the independent joints' limits (seeded by ``seed``; the rest pose and every single-joint
       limit pose are added). Pairs that never come that close cannot meet in practice and only cost code;
    5. in at least one of those samples it is the closest sphere pair of its link pair while that gap is below
       ``reach``: the term's residual is the link pair's deepest overlap (:func:`link_pair_overlap`), so a pair
       that is never the deepest one never shapes it.

    ``checker``: an existing SelfCollisionChecker of ``hand`` (built otherwise). Returns the pairs with the
    counts of every stage; results are cached per hand and arguments (the sampling takes a second or two).
    """
    spheres = tuple(spheres)
    if not (np.isfinite(margin) and 0 <= margin <= 0.02):
        raise RetargetError(f"margin must be a distance in metres in [0, 0.02] (e.g. 1e-3 for 1 mm), got {margin!r}")
    if not (np.isfinite(reach) and 0 < reach <= 0.2):
        raise RetargetError(f"reach must be a distance in metres in (0, 0.2] (e.g. 0.01 for 10 mm), got {reach!r}")
    if int(n_samples) != n_samples or n_samples < 0:
        raise RetargetError(f"n_samples must be a whole number >= 0, got {n_samples!r}")
    key = (spheres, float(margin), float(reach), int(n_samples), int(seed))
    per_hand = _CACHE.setdefault(hand, {})
    if key in per_hand:
        return per_hand[key]

    checker = SelfCollisionChecker(hand) if checker is None else checker
    checked = set(checker.checked_link_pairs)
    radii = np.array([s.radius for s in spheres], float)
    cand = [(a, b) for a in range(len(spheres)) for b in range(a + 1, len(spheres))
            if tuple(sorted((spheres[a].link, spheres[b].link))) in checked and (radii[a] > 0 or radii[b] > 0)]
    cand = np.array(cand, int).reshape(-1, 2)
    n_candidates = len(cand)

    q_rest = rest_configuration(hand)
    rest_gap = sphere_gaps(sphere_centres(hand, spheres, q_rest), radii, cand)
    off_at_rest = rest_gap >= margin
    n_overlap = int(np.count_nonzero(~off_at_rest))
    cand, rest_gap = cand[off_at_rest], rest_gap[off_at_rest]

    limits = [q for _, _, q in single_joint_limit_configurations(hand, q_rest[hand.coupling.independent_index])]
    rng = np.random.default_rng(seed)
    Q = np.vstack([q_rest[None], *(q[None] for q in limits)]
                  + ([hand.random_q(rng, int(n_samples))] if n_samples else []))
    lp_names = [tuple(sorted((spheres[a].link, spheres[b].link))) for a, b in cand]
    lp_id = np.unique(lp_names, axis=0, return_inverse=True)[1].ravel() if len(cand) else np.zeros(0, int)
    order = np.argsort(lp_id, kind="stable")  # the pairs come out grouped by link pair
    cand, rest_gap, lp_id = cand[order], rest_gap[order], lp_id[order]
    min_gap, deepest = _sample_gaps(hand, spheres, radii, cand, lp_id, rest_gap, Q, reach)
    close = min_gap < reach
    n_never_close = int(np.count_nonzero(~close))
    close &= deepest
    pairs = cand[close]
    out = SelfCollisionPairs(
        pairs=read_only(pairs, int),
        link_pairs=tuple(tuple(sorted((spheres[a].link, spheres[b].link))) for a, b in pairs),
        rest_gap_m=read_only(rest_gap[close]), min_gap_m=read_only(min_gap[close]),
        n_candidates=n_candidates, n_overlap_at_rest=n_overlap, n_never_close=n_never_close, n_never_deepest=int(np.count_nonzero(~close)) - n_never_close,
        n_checked_link_pairs=len(checked), margin_m=float(margin), reach_m=float(reach),
        n_samples=int(n_samples), seed=int(seed),
    )
    per_hand[key] = out
    return out


def _sample_gaps(hand, spheres, radii, cand, lp_id, rest_gap, Q, reach):
    """(``cand`` sorted by its link-pair id ``lp_id``.) Each candidate's smallest gap over the configurations Q (from ``rest_gap`` on), and whether it is ever its
    link pair's closest candidate while that gap is below ``reach``.

    Most link pairs are far apart in most samples, so per frame a ball holding its spheres bounds every gap
    from below: ‖c_a − c_b‖ − r_a − r_b ≥ ‖C_fa − C_fb‖ − R_fa − R_fb. A link pair's sphere gaps are computed only
    in the samples where one of its frame pairs' bounds is below ``reach``. The result is the same as over all
    samples: a gap below ``reach`` (the only ones that can change a choice) is never skipped, and a skipped
    sample cannot hold a link pair's closest gap below ``reach``; ``min_gap`` is exact wherever it is < reach."""
    min_gap = rest_gap.copy()
    deepest = np.zeros(len(cand), bool)
    if not len(cand):
        return min_gap, deepest
    frames = sorted({s.frame for s in spheres})
    f_of = np.array([frames.index(s.frame) for s in spheres])
    off = np.array([s.offset for s in spheres], float)
    ball_c = np.zeros((len(frames), 3))
    ball_r = np.zeros(len(frames))
    for f in range(len(frames)):
        on = f_of == f
        ball_c[f] = 0.5 * (off[on].min(0) + off[on].max(0))
        ball_r[f] = float((np.linalg.norm(off[on] - ball_c[f], axis=1) + radii[on]).max())
    fp = np.sort(np.stack([f_of[cand[:, 0]], f_of[cand[:, 1]]], axis=1), axis=1)
    fp_pairs, fp_id = np.unique(fp, axis=0, return_inverse=True)
    fp_id = fp_id.ravel()
    # one forward kinematics for the spheres and the balls (appended as points)
    balls_as = [Sphere(frames[f], tuple(ball_c[f]), 0.0) for f in range(len(frames))]
    everything = sphere_centres(hand, [*spheres, *balls_as], Q)
    centres, balls = everything[:, :len(spheres)], everything[:, len(spheres):]
    bound = (np.linalg.norm(balls[:, fp_pairs[:, 0]] - balls[:, fp_pairs[:, 1]], axis=-1)
             - ball_r[fp_pairs[:, 0]] - ball_r[fp_pairs[:, 1]])  # (samples, frame pairs)
    near = bound < reach
    starts = np.flatnonzero(np.r_[True, np.diff(lp_id) != 0])  # candidates come sorted by link pair
    for k0, k1 in zip(starts, [*starts[1:], len(cand)]):
        rows = np.flatnonzero(near[:, np.unique(fp_id[k0:k1])].any(axis=1))
        if not len(rows):
            continue
        used, local = np.unique(cand[k0:k1], return_inverse=True)  # the link pair's spheres, pairs among them
        g = sphere_gaps(centres[rows[:, None], used], radii[used], local.reshape(-1, 2))  # (rows, candidates)
        min_gap[k0:k1] = np.minimum(min_gap[k0:k1], g.min(axis=0))
        g_link = g.min(axis=1, keepdims=True)
        deepest[k0:k1] |= np.any((g <= g_link) & (g_link < reach), axis=0)
    return min_gap, deepest


def affine_basis(offsets: np.ndarray, tol: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Indices of at most 4 offsets spanning the affine hull of ``offsets`` (m, 3), and each offset's affine
    coordinates λ (m, k) in them: o_j = Σ_k λ_jk o_(basis k), Σ_k λ_jk = 1 (greedy farthest point, line, plane)."""
    O = np.asarray(offsets, float)
    basis = [0]
    for _ in range(3):
        B = O[basis]
        A = np.vstack([B.T, np.ones(len(basis))])  # affine coordinates: [o; 1] = A λ
        lam = np.linalg.lstsq(A, np.vstack([O.T, np.ones(len(O))]), rcond=None)[0]
        err = np.linalg.norm(A @ lam - np.vstack([O.T, np.ones(len(O))]), axis=0)
        if err.max() <= tol:
            return np.array(basis), lam.T
        basis.append(int(np.argmax(err)))
    A = np.vstack([O[basis].T, np.ones(len(basis))])
    return np.array(basis), np.linalg.solve(A, np.vstack([O.T, np.ones(len(O))])).T


def link_pair_groups(spheres: Sequence[Sphere], pairs) -> dict[tuple[str, str], list[tuple[int, int]]]:
    """The chosen sphere pairs grouped by frame pair (f_a <= f_b, a on f_a), in order of first appearance: one
    residual per group, the order the SX term and the run-time kernels share."""
    groups: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for a, b in np.asarray(pairs, int).reshape(-1, 2):
        key = (spheres[a].frame, spheres[b].frame)
        if key[0] > key[1]:
            key, a, b = key[::-1], b, a
        groups.setdefault(key, []).append((int(a), int(b)))
    return groups


def link_pair_overlap(spheres: Sequence[Sphere], selection: SelfCollisionPairs, centres, jacobians):
    """Self-collision residuals, one per link pair (l, l') with chosen sphere pairs, and their Jacobian rows.

        g_ll' = max_(a,b) [r_a + r_b + m − ‖c_a − c_b‖]   over the chosen pairs a ∈ l, b ∈ l'
        ∂g_ll'/∂x = −u*ᵀ (J_a* − J_b*),   u* = (c_a* − c_b*)/‖c_a* − c_b*‖ at the deepest pair (a*, b*)

    (the mapping penalises w·max(0, g_ll')²). ``centres`` (S, 3) and ``jacobians`` (3S, n) are the symbolic
    sphere centres c_j(x) and point Jacobians J_j(x) in one frame. A sphere's centre is p_f + R_f o_j on its frame
    f, affine in the offset o_j, so J_j = Σ_k λ_jk J_(basis k) over at most 4 spheres of f spanning its offsets
    (:func:`affine_basis`): the deepest pair is chosen among 3-vectors and λ constants and the n-wide row is
    formed once per link pair. Returns (g (L, 1), dg (L, n)) CasADi SX and the link pairs' names."""
    pairs = np.asarray(selection.pairs)
    centres, jacobians = ca.SX(centres), ca.SX(jacobians)
    frames = sorted({spheres[j].frame for j in np.unique(pairs)}) if len(pairs) else []
    on_frame = {f: [j for j in range(len(spheres)) if spheres[j].frame == f] for f in frames}
    basis, lam = {}, {}
    for f, idx in on_frame.items():
        b, l = affine_basis(np.array([spheres[j].offset for j in idx]))
        basis[f] = [idx[k] for k in b]
        lam.update({j: l[i] for i, j in enumerate(idx)})
    groups = link_pair_groups(spheres, pairs)
    g_out, dg_out, names = [], [], []
    n = jacobians.shape[1]
    for (fa, fb), members in groups.items():
        # each link pair is its own C function (called, not inlined): gcc's time grows faster than linearly
        # with a function's length, so many small functions compile far faster than one long one
        sa = sorted({a for a, _ in members})
        sb = sorted({b for _, b in members})
        rows_a = [r for j in basis[fa] for r in range(3 * j, 3 * j + 3)]
        rows_b = [r for j in basis[fb] for r in range(3 * j, 3 * j + 3)]
        # only the joints that move either link (a finger link's Jacobian is zero in other fingers' columns): the
        # called function cannot see the caller's structural zeros, so they are left out of its arguments
        cols = [c for c in range(n) if c in _moving_columns(jacobians, rows_a + rows_b)]
        Ca, Cb = ca.SX.sym("ca", len(sa), 3), ca.SX.sym("cb", len(sb), 3)
        JA, JB = ca.SX.sym("JA", len(rows_a), len(cols)), ca.SX.sym("JB", len(rows_b), len(cols))
        best = None
        for a, b in members:
            diff = Ca[sa.index(a), :].T - Cb[sb.index(b), :].T
            d = ca.sqrt(ca.dot(diff, diff) + 1e-18)
            g = spheres[a].radius + spheres[b].radius + selection.margin_m - d
            v = ca.vertcat(g, diff, ca.DM(lam[a]), ca.DM(lam[b]))
            # the deepest pair wins; strict > keeps the first on ties, so the choice is deterministic
            best = v if best is None else ca.if_else(g > best[0], v, best)
        ka, kb = len(basis[fa]), len(basis[fb])
        g, diff = best[0], best[1:4]
        la, lb = best[4:4 + ka], best[4 + ka:4 + ka + kb]
        u = diff / ca.sqrt(ca.dot(diff, diff) + 1e-18)
        # ∂g/∂x = −Σ_k λa_k uᵀ J_Ak + Σ_k λb_k uᵀ J_Bk: fold λ into u first (3 products per basis sphere)
        coef = ca.vertcat(*[-la[k] * u for k in range(ka)], *[lb[k] * u for k in range(kb)])
        row = coef.T @ ca.vertcat(JA, JB)
        fn = ca.Function(f"self_collision_{len(g_out)}", [Ca, Cb, JA, JB], [g, row], {"never_inline": True})
        g, row_cols = fn(centres[sa, :], centres[sb, :], jacobians[rows_a, cols], jacobians[rows_b, cols])
        row = ca.SX.zeros(1, n)
        row[0, cols] = row_cols
        g_out.append(g)
        dg_out.append(row)
        names.append((spheres[members[0][0]].link, spheres[members[0][1]].link))
    if not g_out:
        return ca.SX(0, 1), ca.SX(0, jacobians.shape[1]), ()
    return ca.vertcat(*g_out), ca.vertcat(*dg_out), tuple(names)


def _moving_columns(jacobians, rows) -> set[int]:
    """Columns of ``jacobians`` (SX) with a non-zero entry in any of ``rows``."""
    sub = jacobians[rows, :]
    return {c for c in range(sub.shape[1]) if any(not sub[i, c].is_zero() for i in range(sub.shape[0]))}


