"""Force closure of a set of frictional point contacts: friction cones, wrenches, a QP verdict, a signed margin.

Method (UniFucGrasp, section "Force-closure validation"; symbols as there):
- friction cone at contact p_i with inward unit normal n_i and friction coefficient μ: half-angle α = arctan μ,
  discretised into k edges (default k = 6) f_ij = n_i cos α + sin α (t₁ cos 2πj/k + t₂ sin 2πj/k), with the
  tangent basis (t₁, t₂) built from a vector a not parallel to n_i (:func:`friction_cone_edges`);
- primitive wrenches w_ij = [f_ij ; (p_i − c) × f_ij / ρ] (:func:`contact_wrenches`), the grasp matrix
  G = [w_11 … w_mk] (6, m·k);
- force closure iff the origin is strictly inside conv{w_ij}.

The verdict and the margin:
- the QP  d = min ‖G λ‖  s.t. λ ≥ 0, Σλ = 1  (:func:`hull_distance_qp`: OSQP through qpsolvers, DAQP on its
  strictly convex dual, or Wolfe's min-norm-point active-set method in the C++ core for batches) is the
  distance from the origin to the hull;
- d > tol: outside, ``margin = −d`` (exact up to the solver tolerance);
- d ≤ tol: the origin is in the hull; it is strictly inside iff rank G = 6 and the inner radius r > tol, where r
  is the Ferrari–Canny radius ε = min over hull facets F of dist(0, aff F) (the largest ball about the origin in
  the hull), computed WITHOUT the hull (:func:`inner_radius`): every y in the polar P° = {y : Gᵀy ≤ 1} gives a
  supporting hyperplane {x : yᵀx = 1} at distance 1/‖y‖ ≥ ε, and ε = 1 / max_{y∈P°} ‖y‖. The C++ core
  maximises ‖y‖ locally: from each of the 8 best of 268 fixed directions u (lowest support value h(u)), a
  6-variable LP max uᵀy over P° (active-set method) gives a vertex of P°, then a climb moves to the adjacent
  vertex of largest norm while the norm grows (adjacent vertices of P° = adjacent facets of the hull).
  ``margin = r`` = 1/‖y_best‖: an upper bound on ε that equals ε when the climb reaches the nearest facet —
  in all 376 inside cases of the 1000 random sets of tests/retarget/validation/test_validation_force_closure.py, to 2e-13.

Torque reference (the issue leaves it open): c is the object's centre of mass when given (the contact module
passes it), else the contacts' centroid; ρ = max_i ‖p_i − c‖ unless ``torque_scale`` is given, so the verdict and
the margin do not depend on the length unit. Forces are unit cone edges, so the margin is dimensionless.
"""
from __future__ import annotations

import time
from ctypes import c_int
from dataclasses import dataclass, field
from functools import lru_cache

import daqp
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from hands.arrays import read_only

from .errors import SolverError, ValidationInputError

DEFAULT_K = 6
DEFAULT_TOL = 1e-9
N_STARTS = 8


# ------------------------------------------------------------------------------------------------ inputs
def _check_contacts(points, normals) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=float)
    n = np.asarray(normals, dtype=float)
    if p.ndim != 2 or p.shape[-1] != 3:
        raise ValidationInputError(f"contact points must have shape (m, 3), got {p.shape}")
    if n.shape != p.shape:
        raise ValidationInputError(f"contact normals must have the points' shape {p.shape}, got {n.shape}")
    if p.shape[0] == 0:
        raise ValidationInputError(
            "empty contact set: force closure needs at least one contact (the hand touches nothing)"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise ValidationInputError("contact points or normals contain NaN or inf")
    norm = np.linalg.norm(n, axis=1)
    if np.any(norm < 1e-12):
        raise ValidationInputError(f"contact normals {np.flatnonzero(norm < 1e-12).tolist()} have zero length")
    return p, n / norm[:, None]


def _check_mu_k(mu, k) -> tuple[float, int]:
    mu = float(mu)
    if not np.isfinite(mu) or mu < 0:
        raise ValidationInputError(f"friction coefficient mu must be finite and >= 0, got {mu}")
    if int(k) != k or k < 3:
        raise ValidationInputError(f"cone edge count k must be an integer >= 3, got {k}")
    return mu, int(k)


# ------------------------------------------------------------------------------------------------ formulas

def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent basis (t₁, t₂) of each unit normal n: t₁ = (a × n)/‖a × n‖, t₂ = n × t₁.

    a is the coordinate axis least aligned with n, so it is never parallel to n (UniFucGrasp: "choosing a vector
    not parallel to n").
    """
    n = np.asarray(normals, dtype=float)
    a = np.zeros_like(n)
    np.put_along_axis(a, np.argmin(np.abs(n), axis=-1)[..., None], 1.0, axis=-1)
    t1 = np.cross(a, n)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, np.cross(n, t1)


def friction_cone_edges(normals: np.ndarray, mu, k: int = DEFAULT_K) -> np.ndarray:
    """Edges f_j = n cos α + sin α (t₁ cos 2πj/k + t₂ sin 2πj/k), j = 0..k−1, of the linearised cone: (..., k, 3).

    Unit vectors; α = arctan μ (``mu`` a scalar or an array broadcasting against ``normals[..., 0]``). For μ = 0
    all k edges are n (a frictionless contact).
    """
    n = np.asarray(normals, dtype=float)
    alpha = np.arctan(np.asarray(mu, dtype=float))[..., None, None]
    t1, t2 = tangent_basis(n)
    theta = 2 * np.pi * np.arange(k) / k
    tang = np.cos(theta)[:, None] * t1[..., None, :] + np.sin(theta)[:, None] * t2[..., None, :]
    return np.cos(alpha) * n[..., None, :] + np.sin(alpha) * tang


def torque_reference(points: np.ndarray, center=None, torque_scale=None) -> tuple[np.ndarray, float]:
    """(c, ρ): c = ``center`` (e.g. the object's centre of mass) or the contacts' centroid; ρ = ``torque_scale``
    or max_i ‖p_i − c‖ (1 when every contact is at c)."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0) if center is None else np.asarray(center, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValidationInputError(f"center must be a finite (3,) point, got {c!r}")
    if torque_scale is None:
        rho = float(np.max(np.linalg.norm(p - c, axis=1)))
        rho = rho if rho > 1e-12 else 1.0
    else:
        rho = float(torque_scale)
        if not np.isfinite(rho) or rho <= 0:
            raise ValidationInputError(f"torque_scale must be finite and > 0, got {torque_scale}")
    return c, rho


def contact_wrenches(points: np.ndarray, edges: np.ndarray, center: np.ndarray, torque_scale) -> np.ndarray:
    """Grasp matrix G = [w_ij] (6, m·k) of primitive wrenches w_ij = [f_ij ; (p_i − c) × f_ij / ρ].

    ``points`` (m, 3), ``edges`` (m, k, 3) from :func:`friction_cone_edges`; column i·k + j is contact i, edge j.
    Leading batch dimensions are allowed: points (..., m, 3), edges (..., m, k, 3), center (..., 3), torque_scale
    (...) -> (..., 6, m·k).
    """
    p = np.asarray(points, dtype=float)
    f = np.asarray(edges, dtype=float)
    c = np.asarray(center, dtype=float)[..., None, :]
    rho = np.asarray(torque_scale, dtype=float)[..., None, None, None]
    tau = np.cross((p - c)[..., :, None, :], f) / rho
    w = np.concatenate([f, tau], axis=-1)  # (..., m, k, 6)
    return np.ascontiguousarray(np.swapaxes(w.reshape(w.shape[:-3] + (-1, 6)), -1, -2))


# ------------------------------------------------------------------------------------------------ QP
def available_solvers() -> tuple[str, ...]:
    import qpsolvers  # deferred: qpsolvers

    return tuple(qpsolvers.available_solvers)


DAQP_STATUS = {1: "optimal", 2: "optimal_soft", -1: "infeasible", -2: "cycling", -3: "unbounded",
               -4: "iteration_limit", -5: "nonconvex", -6: "overdetermined_initial_set"}


def hull_distance_qp(W: np.ndarray, solver: str = "daqp") -> tuple[float, np.ndarray, str, int]:
    """Distance d from the origin to conv W and the hull weights λ: returns (d, λ, status, iterations).

    - ``solver="daqp"`` (default, fastest): the dual QP  min ½‖u‖²  s.t.  Wᵀu ≥ 1  (6 variables, Hessian I, the
      strictly convex form DAQP needs: on the primal's semidefinite Hessian WᵀW it returns "unbounded" or stops
      1e-5 short). Feasible: the origin is outside, d = 1/‖u*‖, λ = the normalised multipliers (x* = Wλ is the
      closest hull point, u* = x*/d²). Infeasible (status "infeasible"): the origin is in the hull, d = 0.
      Called directly, since qpsolvers drops DAQP's exit flag and iteration count.
    - any other qpsolvers backend (e.g. "osqp"): the primal QP  min ½‖Wλ‖²  s.t.  λ ≥ 0, 1ᵀλ = 1; OSQP runs at
      1e-11 tolerances with polishing so its verdict is as sharp as DAQP's.
    """
    import qpsolvers  # deferred: qpsolvers

    W = np.asarray(W, dtype=float)
    N = W.shape[1]
    if solver == "daqp":
        u, _obj, flag, info = daqp.solve(
            np.eye(6), np.zeros(6), np.ascontiguousarray(W.T), np.full(N, 1e30), np.ones(N),
            np.zeros(N, dtype=c_int),
        )
        status = DAQP_STATUS.get(int(flag), f"daqp_exitflag_{int(flag)}")
        iters = int(info.get("iterations", -1))
        if flag == -1:
            return 0.0, np.full(N, np.nan), status, iters
        if flag <= 0:
            return float("nan"), np.full(N, np.nan), status, iters
        lam = np.abs(np.asarray(info["lam"], dtype=float))
        lam = lam / lam.sum() if lam.sum() > 0 else np.full(N, np.nan)
        return 1.0 / float(np.linalg.norm(u)), lam, status, iters
    if solver not in qpsolvers.available_solvers:
        raise SolverError(
            f"unknown or uninstalled QP solver {solver!r}; available: {', '.join(qpsolvers.available_solvers)}"
        )
    P, Aeq, opts = W.T @ W, np.ones((1, N)), {}
    if solver == "osqp":
        import scipy.sparse as sp  # deferred: scipy

        P, Aeq = sp.csc_matrix(P), sp.csc_matrix(Aeq)
        opts = dict(eps_abs=1e-11, eps_rel=1e-11, polishing=True, max_iter=200000, raise_error=False)
    prob = qpsolvers.Problem(P, np.zeros(N), None, None, Aeq, np.ones(1), np.zeros(N), None)
    sol = qpsolvers.solve_problem(prob, solver=solver, **opts)
    info = (sol.extras or {}).get("info")
    status = str(getattr(info, "status", "optimal" if sol.found else "failed"))
    iters = int(getattr(info, "iter", -1))
    if not sol.found or sol.x is None:
        return float("nan"), np.full(N, np.nan), status, iters
    lam = np.clip(sol.x, 0.0, None)
    lam /= lam.sum()
    return float(np.linalg.norm(W @ lam)), lam, status, iters


@lru_cache(maxsize=1)
def search_directions() -> np.ndarray:
    """The fixed start directions of the inner-radius search: ±e_i and 256 seeded Gaussian directions (268, 6)."""
    rng = np.random.default_rng(20250806)
    u = rng.normal(size=(256, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return read_only(np.vstack([np.eye(6), -np.eye(6), u]), dtype=None)


def _core():
    try:
        import retarget._core as _core
    except ImportError as exc:  # the package is installed without its compiled core
        raise SolverError(f"the C++ core retarget._core is not built ({exc}); run ./dev setup") from None
    return _core


def inner_radius(W: np.ndarray, n_starts: int = N_STARTS) -> tuple[float, int, str]:
    """Upper bound r ≥ ε on the Ferrari–Canny radius of conv W about the origin (see the module docstring).

    Returns (r, LP iterations, status): "ok"; "boundary" (a direction with h(u) ≤ 0 or an unbounded polar
    ray: the origin is not strictly inside, r = 0 or the most negative h(u)); "lp_iteration_limit" (r still a
    valid upper bound).
    """
    W = np.ascontiguousarray(np.asarray(W, dtype=float)[None])
    r, it, st = _core().fc_inner_radius_batch(W, np.array([W.shape[2]], dtype=np.int64), search_directions(),
                                                n_starts)
    return float(r[0]), int(it[0]), INNER_STATUS[int(st[0])]


INNER_STATUS = ("ok", "boundary", "lp_iteration_limit")
MNP_STATUS = ("optimal", "iteration_limit")


def wrench_rank(W: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Rank of each (…, 6, N) wrench matrix (singular values above rtol · the largest)."""
    s = np.linalg.svd(np.asarray(W, dtype=float), compute_uv=False)
    return np.sum(s > rtol * np.maximum(s[..., :1], 1e-300), axis=-1)


# ------------------------------------------------------------------------------------------------ reference
def ferrari_canny_hull(W: np.ndarray) -> float:
    """Reference: Ferrari–Canny ε from scipy's ConvexHull (Qhull) of the wrenches: ε = min over facets of
    −b (facet n·x + b ≤ 0, ‖n‖ = 1), i.e. the signed distance from the origin to the nearest facet plane.

    ε > 0 iff the origin is strictly inside. A flat hull (rank < 6, Qhull refuses it) returns 0.0.
    """
    try:
        hull = ConvexHull(np.asarray(W, dtype=float).T)
    except QhullError:
        return 0.0
    return float(np.min(-hull.equations[:, -1]))


# ------------------------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class ForceClosureResult:
    """Force closure of one contact set.

    ``margin`` > 0: closure, an upper bound on the Ferrari–Canny radius (= ``inner_radius``); < 0: the origin
    is outside the hull at distance −margin (= ``distance``); 0: on the boundary or the wrenches span < 6 dims.
    ``verdict`` is "closure", "outside", "boundary", "rank_deficient" or "solver_failed"; ``status`` and
    ``iterations`` are the QP solver's.
    """

    is_force_closure: bool
    margin: float
    verdict: str
    distance: float
    inner_radius: float
    status: str
    solver: str
    iterations: int
    inner_status: str
    lp_iterations: int
    rank: int
    n_contacts: int
    k: int
    mu: float
    center: np.ndarray
    torque_scale: float
    wrenches: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    seconds: float = 0.0

    def __post_init__(self) -> None:
        for name in ("center", "wrenches", "weights"):
            object.__setattr__(self, name, read_only(getattr(self, name), dtype=None))

    def to_dict(self) -> dict:
        return {
            "force_closure": bool(self.is_force_closure), "fc_margin": float(self.margin), "verdict": self.verdict,
            "distance": float(self.distance), "inner_radius": float(self.inner_radius), "status": self.status,
            "solver": self.solver, "iterations": int(self.iterations), "rank": int(self.rank),
            "n_contacts": int(self.n_contacts), "mu": self.mu, "k": self.k, "torque_scale": self.torque_scale,
        }


def _classify(d: float, rank: int, r: float, tol: float) -> tuple[str, float]:
    if not np.isfinite(d):
        return "solver_failed", float("nan")
    if d > tol:
        return "outside", -d
    if rank < 6:
        return "rank_deficient", 0.0
    if r <= tol:
        return "boundary", 0.0
    return "closure", r


def force_closure(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float,
    k: int = DEFAULT_K,
    center=None,
    torque_scale: float | None = None,
    *,
    solver: str = "daqp",
    tol: float = DEFAULT_TOL,
) -> ForceClosureResult:
    """Force closure of contacts ``points`` (m,3) with INWARD unit ``normals`` (m,3) (pointing into the object),
    friction coefficient ``mu``, ``k`` cone edges, torque reference ``center`` and scale ``torque_scale``.

    ``solver``: a qpsolvers backend for the distance QP ("daqp" default, "osqp"). ``tol`` is the distance below
    which the origin counts as in the hull, in wrench units (unit forces). See the module docstring.
    """
    t0 = time.perf_counter()
    p, n = _check_contacts(points, normals)
    mu, k = _check_mu_k(mu, k)
    c, rho = torque_reference(p, center, torque_scale)
    W = contact_wrenches(p, friction_cone_edges(n, mu, k if mu > 0 else 1), c, rho)
    d, lam, status, iters = hull_distance_qp(W, solver)
    rank = int(wrench_rank(W))
    r, lp_it, inner_st = 0.0, 0, "not_needed"
    if np.isfinite(d) and d <= tol and rank == 6:
        r, lp_it, inner_st = inner_radius(W)
        r = max(r, 0.0)
    verdict, margin = _classify(d, rank, r, tol)
    return ForceClosureResult(
        is_force_closure=verdict == "closure", margin=margin, verdict=verdict, distance=d, inner_radius=r,
        status=status, solver=solver, iterations=iters, inner_status=inner_st, lp_iterations=lp_it, rank=rank,
        n_contacts=p.shape[0], k=k, mu=mu, center=c, torque_scale=rho, wrenches=W, weights=lam,
        seconds=time.perf_counter() - t0,
    )


@dataclass(frozen=True)
class ForceClosureBatch:
    """Force closure of B contact sets; every array (B,), read-only. Fields as in :class:`ForceClosureResult`."""

    is_force_closure: np.ndarray
    margin: np.ndarray
    verdict: tuple[str, ...]
    distance: np.ndarray
    inner_radius: np.ndarray
    rank: np.ndarray
    iterations: np.ndarray
    status: tuple[str, ...]
    solver: str
    seconds: float

    def __post_init__(self) -> None:
        for name in ("is_force_closure", "margin", "distance", "inner_radius", "rank", "iterations"):
            object.__setattr__(self, name, read_only(getattr(self, name), dtype=None))

    def __len__(self) -> int:
        return len(self.margin)


def batch_wrenches(points, normals, mu, k: int = DEFAULT_K, centers=None, torque_scales=None):
    """Wrench matrices of B contact sets, padded: (W (B, 6, N_max), counts (B,)).

    ``points``/``normals``: (B, m, 3) arrays or sequences of (m_b, 3) arrays (contact counts may differ);
    ``mu`` scalar or (B,); ``centers`` None, (3,) or (B, 3); ``torque_scales`` None, scalar or (B,). Sets of the
    same size are built together (vectorised); frictionless sets (μ = 0) get one edge per contact.
    """
    if isinstance(points, np.ndarray) and points.ndim == 3:
        pts, nrm = list(points), list(np.asarray(normals, dtype=float))
        if len(nrm) != len(pts):
            raise ValidationInputError(f"normals must have the points' shape {points.shape}")
    else:
        pts, nrm = list(points), list(normals)
        if len(pts) != len(nrm):
            raise ValidationInputError(f"{len(pts)} point sets but {len(nrm)} normal sets")
    B = len(pts)
    if B == 0:
        raise ValidationInputError("empty batch: no contact sets given")
    _check_mu_k(0.0, k)
    mus = np.broadcast_to(np.asarray(mu, dtype=float), (B,))
    if not np.all(np.isfinite(mus)) or np.any(mus < 0):
        raise ValidationInputError(f"friction coefficients must be finite and >= 0; bad sets {np.flatnonzero(~(mus >= 0)).tolist()}")
    cen = None if centers is None else np.broadcast_to(np.asarray(centers, dtype=float), (B, 3))
    rho_in = None if torque_scales is None else np.broadcast_to(np.asarray(torque_scales, dtype=float), (B,))
    if cen is not None and not np.all(np.isfinite(cen)):
        raise ValidationInputError("centers contain NaN or inf")
    if rho_in is not None and not (np.all(np.isfinite(rho_in)) and np.all(rho_in > 0)):
        raise ValidationInputError("torque_scales must be finite and > 0")
    sizes = np.array([np.shape(p)[0] if np.ndim(p) == 2 else -1 for p in pts])
    groups: dict[tuple[int, bool], list[int]] = {}
    for b in range(B):
        groups.setdefault((int(sizes[b]), bool(mus[b] > 0)), []).append(b)
    kk = {True: int(k), False: 1}
    counts = np.array([sizes[b] * kk[bool(mus[b] > 0)] for b in range(B)], dtype=np.int64)
    W = np.zeros((B, 6, max(int(counts.max()), 1)))
    for (m, fric), idx in groups.items():
        try:
            p = np.asarray([pts[b] for b in idx], dtype=float)
            n = np.asarray([nrm[b] for b in idx], dtype=float)
        except ValueError:
            raise ValidationInputError(f"contact sets {idx[:10]} are not (m, 3) arrays of numbers") from None
        if m <= 0 or p.shape[1:] != (m, 3) or n.shape != p.shape:
            bad = [b for b in idx if np.shape(pts[b]) != np.shape(nrm[b]) or np.ndim(pts[b]) != 2 or m <= 0]
            if m == 0:
                raise ValidationInputError(f"contact sets {idx[:10]} are empty: force closure needs contacts")
            raise ValidationInputError(f"contact sets {bad[:10] or idx[:10]} must be (m, 3) points with (m, 3) normals")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
            bad = [b for b, pp, nn in zip(idx, p, n) if not (np.all(np.isfinite(pp)) and np.all(np.isfinite(nn)))]
            raise ValidationInputError(f"contact sets {bad[:10]} contain NaN or inf")
        norm = np.linalg.norm(n, axis=-1)
        if np.any(norm < 1e-12):
            raise ValidationInputError(f"contact sets {[idx[i] for i in np.flatnonzero((norm < 1e-12).any(1))[:10]]} have zero-length normals")
        n = n / norm[..., None]
        c = p.mean(axis=1) if cen is None else cen[idx]
        if rho_in is None:
            rho = np.linalg.norm(p - c[:, None], axis=-1).max(axis=1)
            rho = np.where(rho > 1e-12, rho, 1.0)
        else:
            rho = rho_in[idx]
        Wg = contact_wrenches(p, friction_cone_edges(n, mus[idx][:, None], kk[fric]), c, rho)
        W[idx, :, : Wg.shape[-1]] = Wg
    return W, counts


def force_closure_wrenches_batch(
    W: np.ndarray, counts: np.ndarray | None = None, *, backend: str = "cpp", tol: float = DEFAULT_TOL
) -> ForceClosureBatch:
    """Verdicts and margins of B padded wrench sets W (B, 6, N) with ``counts`` valid columns each.

    ``backend``: "cpp" (Wolfe's min-norm point in the C++ core, the same QP) or a qpsolvers name (a loop).
    """
    t0 = time.perf_counter()
    W = np.ascontiguousarray(W, dtype=float)
    if W.ndim != 3 or W.shape[1] != 6:
        raise ValidationInputError(f"wrenches must have shape (B, 6, N), got {W.shape}")
    B, _, N = W.shape
    counts = np.full(B, N, dtype=np.int64) if counts is None else np.ascontiguousarray(counts, dtype=np.int64)
    if counts.shape != (B,) or counts.min(initial=1) < 1 or counts.max(initial=1) > N:
        raise ValidationInputError(f"counts must be (B,) = ({B},) integers in 1..{N}")
    if not np.all(np.isfinite(W)):
        raise ValidationInputError("wrenches contain NaN or inf")
    core = _core()
    if backend == "cpp":
        d, _lam, iters, st = core.fc_min_norm_batch(W, counts)
        status = tuple(MNP_STATUS[int(s)] for s in st)
        solver = "wolfe_mnp_cpp"
    else:
        d, iters, status = np.empty(B), np.empty(B, dtype=np.int64), []
        for b in range(B):
            d[b], _, s, iters[b] = hull_distance_qp(W[b, :, : counts[b]], backend)
            status.append(s)
        status, solver = tuple(status), backend
    # Padding columns are zero: the rank of the valid block is the rank of the padded matrix.
    rank = wrench_rank(W)
    r = np.zeros(B)
    need = np.flatnonzero(np.isfinite(d) & (d <= tol) & (rank == 6))
    if need.size:
        rr, _, _ = core.fc_inner_radius_batch(np.ascontiguousarray(W[need]), counts[need], search_directions(),
                                               N_STARTS)
        r[need] = np.maximum(rr, 0.0)
    verdicts, margins = zip(*(_classify(float(d[b]), int(rank[b]), float(r[b]), tol) for b in range(B)))
    margins = np.array(margins)
    return ForceClosureBatch(
        is_force_closure=np.array([v == "closure" for v in verdicts]), margin=margins, verdict=tuple(verdicts),
        distance=np.asarray(d, dtype=float), inner_radius=r, rank=rank, iterations=np.asarray(iters), status=status,
        solver=solver, seconds=time.perf_counter() - t0,
    )


def force_closure_batch(
    points, normals, mu, k: int = DEFAULT_K, centers=None, torque_scales=None, *, backend: str = "cpp",
    tol: float = DEFAULT_TOL,
) -> ForceClosureBatch:
    """:func:`force_closure` for B contact sets at once (see :func:`batch_wrenches` for the input forms)."""
    W, counts = batch_wrenches(points, normals, mu, k, centers, torque_scales)
    return force_closure_wrenches_batch(W, counts, backend=backend, tol=tol)
