"""PCA/SVD alignment of a base tool to a target tool of the same class, with the pitfalls handled.

Both tools are represented by area-weighted surface samples (so a scan's dense or sparse regions do not bias the
statistics). With centroids c_s (base, "source") and c_t (target), covariances C_s, C_t and their eigenvectors as
columns V_s, V_t (by decreasing eigenvalue), the paper's alignment is

    R₀ = V_t D V_sᵀ,    T₀ = c_t − R₀ c_s,    p_target = R₀ p_base + T₀,

(the paper writes R₀ = V_s V_t⁻¹ for the opposite direction of the map). D = diag(±1, ±1, ±1) is the eigenvector
sign ambiguity: an eigenvector is only defined up to sign, so 8 sign patterns fit the covariances equally, of which
the 4 with det R₀ = +1 are proper rotations; the one whose aligned base agrees best with the target's shape
(smallest Chamfer distance) is taken.

Near-equal eigenvalues (relative gap below ``symmetry_tolerance``): the two axes spanning that plane are not
defined by the covariance (a cup, a bottle of round section), so candidates add rotations about the remaining,
well-defined axis (every 10°); when all three are near equal, the 24 rotations of the cube. Among candidates whose
Chamfer distance is within ``tie_tolerance`` of the best, the smallest rotation (closest to R = I) wins: for a
symmetric tool the shapes cannot tell the angle, and the least rotation keeps the grasp where it was instead of
spinning or flipping it.

Optional refinement: trimmed point-to-point ICP (nearest neighbours with scipy's cKDTree; pairs farther than 3×
their median are dropped, robust to holes and partial scans), by Kabsch or, with ``scale=True``, Umeyama's
similarity (p_target = s R p_base + t). The residual is the symmetric Chamfer distance (mean of the two mean
nearest-neighbour distances, metres); a residual above ``max(5 mm, 5 % of the target's size)`` means the shapes do
not match (another class): :class:`AlignmentWarning` is issued and ``plausible`` is False.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from hands.arrays import read_only

from .errors import TransferError

SYMMETRY_TOLERANCE = 0.08
TIE_TOLERANCE = 0.0005  # m
RESIDUAL_FLOOR = 0.005  # m
RESIDUAL_FRACTION = 0.05


class AlignmentWarning(UserWarning):
    """The aligned base does not match the target (high Chamfer residual): probably not the same class."""



@dataclass(frozen=True)
class Alignment:
    """p_target = scale · R p_base + t. Arrays read-only.

    T_target_base (4,4) the rigid part [R | t] (scale separate); residual (m, symmetric Chamfer after the final
    step), residual_pca (m, before ICP); signs (3,) the chosen D; symmetric_axes the index pairs of near-equal
    eigenvalues; n_candidates; icp_iterations; plausible (residual below the threshold), threshold (m).
    """

    R: np.ndarray
    t: np.ndarray
    scale: float
    residual: float
    residual_pca: float
    signs: np.ndarray
    symmetric_axes: tuple[tuple[int, int], ...]
    n_candidates: int
    icp_iterations: int
    plausible: bool
    threshold: float
    centroid_base: np.ndarray
    centroid_target: np.ndarray
    axes_base: np.ndarray
    axes_target: np.ndarray
    variances_base: np.ndarray
    variances_target: np.ndarray

    def __post_init__(self):
        for n in ("R", "t", "signs", "centroid_base", "centroid_target", "axes_base", "axes_target",
                  "variances_base", "variances_target"):
            object.__setattr__(self, n, read_only(getattr(self, n)))

    @property
    def T_target_base(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.t
        T.setflags(write=False)
        return T

    @property
    def residual_mm(self) -> float:
        return 1e3 * self.residual

    def apply(self, points) -> np.ndarray:
        """Base-frame points (..., 3) into the target's frame."""
        p = np.asarray(points, float)
        return self.scale * p @ self.R.T + self.t

    def apply_directions(self, vectors) -> np.ndarray:
        return np.asarray(vectors, float) @ self.R.T


def surface_samples(obj, n: int = 3000, seed: int = 0) -> np.ndarray:
    """(n,3) area-weighted surface samples of a ToolObject (or an (N,3) array passed through)."""
    if isinstance(obj, np.ndarray) or isinstance(obj, (list, tuple)):
        p = np.asarray(obj, float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 10 or not np.all(np.isfinite(p)):
            raise TransferError(f"alignment points must be a finite (N>=10, 3) array, got shape {p.shape}")
        return p

    if not hasattr(obj, "mesh"):
        raise TransferError(f"align needs ToolObjects or (N,3) point arrays, got {type(obj).__name__}")
    pts, _ = trimesh.sample.sample_surface(obj.mesh, int(n), seed=seed)
    return np.asarray(pts, float)


def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid (3,), eigenvectors (3,3) as columns by decreasing eigenvalue, eigenvalues (3,))."""
    c = points.mean(axis=0)
    lam, V = np.linalg.eigh(np.cov((points - c).T))
    o = np.argsort(lam)[::-1]
    return c, V[:, o], lam[o]


def chamfer(a: np.ndarray, b: np.ndarray, tree_a: cKDTree | None = None, tree_b: cKDTree | None = None) -> float:
    """Symmetric Chamfer distance (m): ½ (mean_a min_b ‖a−b‖ + mean_b min_a ‖a−b‖)."""
    ta = cKDTree(a) if tree_a is None else tree_a
    tb = cKDTree(b) if tree_b is None else tree_b
    return 0.5 * float(tb.query(a)[0].mean() + ta.query(b)[0].mean())


def _near_equal(lam: np.ndarray, tol: float) -> list[tuple[int, int]]:
    return [(i, i + 1) for i in range(2) if (lam[i] - lam[i + 1]) / max(lam[i], 1e-18) < tol]


def _fit_similarity(src: np.ndarray, dst: np.ndarray, scale: bool):
    """Kabsch (or Umeyama with scale) of dst ≈ s R src + t."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    A, B = src - cs, dst - cd
    U, S, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(A * A)) if scale else 1.0
    return R, s, cd - s * R @ cs


def icp(src: np.ndarray, dst: np.ndarray, R: np.ndarray, t: np.ndarray, s: float = 1.0, scale: bool = False,
        iterations: int = 40, tol: float = 1e-7, tree_dst: cKDTree | None = None):
    """Trimmed point-to-point ICP from (R, t, s): returns (R, t, s, iterations used)."""
    tree = cKDTree(dst) if tree_dst is None else tree_dst
    prev = np.inf
    it = 0
    for it in range(1, iterations + 1):
        moved = s * src @ R.T + t
        d, j = tree.query(moved)
        keep = d <= 3.0 * max(np.median(d), 1e-9)
        R, s, t = _fit_similarity(src[keep], dst[j[keep]], scale)
        err = float(d[keep].mean())
        if abs(prev - err) < tol:
            break
        prev = err
    return R, t, s, it


def _candidate_rotations(Vs, Vt, pairs):
    """Proper rotations R₀ = V_t D V_sᵀ (4 sign patterns), widened by rotations about a well-defined axis (one
    near-equal pair) or by the 24 cube rotations (all three near equal)."""
    base = []
    for d in itertools.product((1.0, -1.0), repeat=3):
        D = np.diag(d)
        R = Vt @ D @ Vs.T
        if np.linalg.det(R) > 0:
            base.append((R, np.array(d)))
    if not pairs:
        return base
    if len(pairs) == 1:
        k = ({0, 1, 2} - set(pairs[0])).pop()
        axis = Vt[:, k]
        out = []
        for R, d in base:
            for ang in np.deg2rad(np.arange(0, 360, 10)):
                out.append((Rotation.from_rotvec(ang * axis).as_matrix() @ R, d))
        return out
    cube = Rotation.create_group("O").as_matrix()
    return [(Vt @ C @ Vt.T @ R, d) for R, d in base[:1] for C in cube]


def align(base, target, *, icp_refine: bool = True, scale: bool = False, n_points: int = 3000, seed: int = 0,
          symmetry_tolerance: float = SYMMETRY_TOLERANCE, tie_tolerance: float = TIE_TOLERANCE,
          warn: bool = True) -> Alignment:
    """Align ``base`` onto ``target`` (ToolObjects or (N,3) surface points): see the module docstring."""
    P = surface_samples(base, n_points, seed)
    Q = surface_samples(target, n_points, seed + 1)
    cs, Vs, ls = principal_frame(P)
    ct, Vt, lt = principal_frame(Q)
    if ls[-1] <= 0 or lt[-1] <= 0:
        raise TransferError("alignment needs three-dimensional shapes (a flat or degenerate point set was given)")
    pairs = sorted(set(_near_equal(ls, symmetry_tolerance)) | set(_near_equal(lt, symmetry_tolerance)))
    s0 = float(np.sqrt(lt.sum() / ls.sum())) if scale else 1.0
    tq = cKDTree(Q)
    scored = []
    for R, d in _candidate_rotations(Vs, Vt, pairs):
        t = ct - s0 * R @ cs
        moved = s0 * P @ R.T + t
        scored.append((chamfer(moved, Q, tree_b=tq), R, d, t))
    best = min(c[0] for c in scored)
    ties = [c for c in scored if c[0] <= best + tie_tolerance]
    # least rotation among the shape-equivalent candidates (module docstring)
    res0, R, d, t = min(ties, key=lambda c: np.linalg.norm(Rotation.from_matrix(c[1]).as_rotvec()))
    s, iters = s0, 0
    if icp_refine:
        R, t, s, iters = icp(P, Q, R, t, s0, scale, tree_dst=tq)
    res = chamfer(s * P @ R.T + t, Q, tree_b=tq)
    size = float(np.linalg.norm(Q.max(axis=0) - Q.min(axis=0)))
    thr = max(RESIDUAL_FLOOR, RESIDUAL_FRACTION * size)
    plausible = res <= thr
    if warn and not plausible:
        warnings.warn(f"alignment residual {1e3 * res:.1f} mm exceeds {1e3 * thr:.1f} mm: the target does not "
                      f"match the base's shape (another class?); a transfer would not be meaningful",
                      AlignmentWarning, stacklevel=2)
    return Alignment(R=R, t=t, scale=s, residual=res, residual_pca=res0, signs=d, symmetric_axes=tuple(pairs),
                     n_candidates=len(scored), icp_iterations=iters, plausible=plausible, threshold=thr,
                     centroid_base=cs, centroid_target=ct, axes_base=Vs, axes_target=Vt, variances_base=ls,
                     variances_target=lt)
