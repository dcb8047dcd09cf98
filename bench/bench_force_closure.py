"""Force closure: the QP verdict + hull-free margin against scipy's ConvexHull Ferrari–Canny, same wrenches, one run.

Input: N random contact sets (3–5 contacts on a 5 cm sphere or in a box, perturbed inward normals, μ ∈ [0.1, 1],
6-edge cones), the generator of tests/retarget/validation/test_validation_force_closure.py. Every method gets the same wrench
matrices. Times are per grasp (best of ``--repeat`` runs for the fast methods); ratio = ConvexHull / method.

Run: .venv/bin/python bench/bench_force_closure.py [--n 1000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "retarget", "validation"))

from test_validation_force_closure import EPS_BOUNDARY, random_contact_set  # noqa: E402

from retarget.validation.force_closure import (  # noqa: E402
    batch_wrenches,
    ferrari_canny_hull,
    force_closure,
    force_closure_batch,
    force_closure_wrenches_batch,
)


def best_of(fn, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(20251)
    sets = [random_contact_set(rng) for _ in range(args.n)]
    pts, nrm, mus = [s[0] for s in sets], [s[1] for s in sets], np.array([s[2] for s in sets])
    W, counts = batch_wrenches(pts, nrm, mus)
    Ws = [np.ascontiguousarray(W[b, :, : counts[b]]) for b in range(args.n)]

    t_hull, eps = best_of(lambda: np.array([ferrari_canny_hull(w) for w in Ws]), 1)
    t_cpp, res = best_of(lambda: force_closure_wrenches_batch(W, counts), args.repeat)
    t_full, res_full = best_of(lambda: force_closure_batch(pts, nrm, mus), args.repeat)
    t_single, single = best_of(lambda: [force_closure(p, n, mu) for p, n, mu in sets], 1)
    n_loop = min(args.n, 200)
    t_loop, res_loop = best_of(lambda: force_closure_wrenches_batch(W[:n_loop], counts[:n_loop], backend="daqp"), 1)
    n_osqp = min(args.n, 100)
    t_osqp, res_osqp = best_of(lambda: force_closure_wrenches_batch(W[:n_osqp], counts[:n_osqp], backend="osqp"), 1)

    per = lambda t, n=args.n: t / n * 1e3  # noqa: E731
    h = per(t_hull)
    rows = [
        ("scipy ConvexHull Ferrari-Canny (reference)", h, args.n),
        ("batched, C++ (Wolfe QP + polar-LP margin)", per(t_cpp), args.n),
        ("batched, C++, incl. cone/wrench construction", per(t_full), args.n),
        ("batched, Python loop over DAQP + C++ margin", per(t_loop, n_loop), n_loop),
        ("batched, Python loop over OSQP + C++ margin", per(t_osqp, n_osqp), n_osqp),
        ("single force_closure() (DAQP), per call", per(t_single), args.n),
    ]
    print(f"{args.n} contact sets, 3-5 contacts, 6-edge cones; time per grasp (ms), ratio = ConvexHull / method")
    print(f"{'method':52s} {'ms/grasp':>9s} {'ratio':>8s} {'grasps':>7s}")
    for name, ms, n in rows:
        print(f"{name:52s} {ms:9.4f} {h / ms:7.1f}x {n:7d}")

    boundary = np.abs(eps) <= EPS_BOUNDARY
    inside, outside = eps > EPS_BOUNDARY, eps < -EPS_BOUNDARY
    m = res.margin
    print()
    print(f"verdicts: {inside.sum()} inside, {outside.sum()} outside, {boundary.sum()} exact-boundary (|eps| <= 1e-12)")
    print(f"verdict mismatches vs eps > 0 (non-boundary sets): {int(np.sum(res.is_force_closure[~boundary] != inside[~boundary]))}"
          f"; boundary sets reported as not closure: {int(np.sum(~res.is_force_closure[boundary]))}/{boundary.sum()}")
    d_in = m[inside] - eps[inside]
    print(f"inside: margin - eps: min {d_in.min():.2e}, max {d_in.max():.2e}; equal to 1e-9 rel in "
          f"{np.mean(np.abs(d_in) <= 1e-9 * np.maximum(eps[inside], 1e-12)) * 100:.1f}% of sets; "
          f"corr {np.corrcoef(m[inside], eps[inside])[0, 1]:.6f}")
    print(f"outside: margin (= -distance to hull) vs eps (= -max facet violation): corr "
          f"{np.corrcoef(m[outside], eps[outside])[0, 1]:.4f}; margin <= eps in "
          f"{np.mean(m[outside] <= eps[outside] + 1e-12) * 100:.1f}%")
    sm = np.array([r.margin for r in single])
    print(f"single (DAQP) vs batched (C++): max |margin diff| {np.abs(sm - m).max():.2e}; "
          f"DAQP loop {np.abs(res_loop.margin - m[:n_loop]).max():.2e}; OSQP loop {np.abs(res_osqp.margin - m[:n_osqp]).max():.2e}")
    print(f"full batch (with wrench construction) equals kernel-only: {np.array_equal(res_full.verdict, res.verdict)}")


if __name__ == "__main__":
    main()
