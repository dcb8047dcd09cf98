"""Shape interpolation from the aligned base tool to the target tool (the non-learned stand-in for DeepSDF).

The paper interpolates DeepSDF latent codes; here the two signed-distance fields are interpolated on one grid:

    φ_α(x) = (1 − α) φ_base(A⁻¹ x) · s + α φ_target(x),    α = k / K, k = 0 … K,

A the alignment (x = s R p + t), both fields sampled on a common grid over the union of the two boxes (target
frame). Each field is the winding-number signed distance of :mod:`transfer.objects`, so open, non-watertight scans
(YCB) give a well-defined inside; the blend of two signed distances is not itself a distance, but its zero level
moves continuously from one surface to the other, and its gradient (trilinear, analytic) is what contact transport
projects along. Surfaces for pictures are extracted by marching cubes (libigl's).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TransferError
from .objects import SdfGrid, sample_on_grid

DEFAULT_SPACING = 0.004
DEFAULT_PADDING = 0.02


@dataclass(frozen=True)
class ShapeSequence:
    """φ_α on a common grid (target frame): base field, target field, the blend weights ``alphas`` (K+1,)."""

    origin: np.ndarray
    spacing: float
    base_values: np.ndarray
    target_values: np.ndarray
    alphas: np.ndarray

    def __len__(self) -> int:
        return len(self.alphas)

    def field(self, k: int) -> SdfGrid:
        """φ at step k (0 = aligned base, K = target) as an :class:`SdfGrid`."""
        if not -len(self) <= k < len(self):
            raise TransferError(f"shape step {k} out of range: valid 0..{len(self) - 1}")
        a = float(self.alphas[k])
        return SdfGrid(self.origin, self.spacing, (1 - a) * self.base_values + a * self.target_values)

    def surface(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V,3), faces (F,3)) of φ_k = 0 by marching cubes."""
        import igl  # deferred: igl

        g = self.field(k)
        n = g.values.shape
        axes = [g.origin[i] + g.spacing * np.arange(n[i]) for i in range(3)]
        GV = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3, order="F")
        S = np.ascontiguousarray(g.values.ravel(order="F"))
        V, F, _ = igl.marching_cubes(S, np.ascontiguousarray(GV), n[0], n[1], n[2], 0.0)
        return np.asarray(V), np.asarray(F)


def shape_sequence(base, target, alignment, steps: int = 5, spacing: float = DEFAULT_SPACING,
                   padding: float = DEFAULT_PADDING) -> ShapeSequence:
    """The K = ``steps`` interpolated fields from the aligned ``base`` to ``target`` (module docstring)."""
    if int(steps) < 1:
        raise TransferError(f"steps must be >= 1, got {steps}")
    R, t, s = alignment.R, alignment.t, alignment.scale
    corners = np.array([[x, y, z] for x in base.bounds[:, 0] for y in base.bounds[:, 1] for z in base.bounds[:, 2]])
    moved = alignment.apply(corners)
    lo = np.minimum(moved.min(axis=0), target.bounds[0]) - padding
    hi = np.maximum(moved.max(axis=0), target.bounds[1]) + padding
    n = np.ceil((hi - lo) / spacing).astype(int) + 1

    def base_sd(x):  # φ_base(A⁻¹ x) · s: the aligned (and scaled) base's signed distance in the target frame
        return s * base.signed_distance(((np.asarray(x) - t) @ R) / s)

    bv = sample_on_grid(base_sd, lo, spacing, n)
    tv = sample_on_grid(target.signed_distance, lo, spacing, n)
    return ShapeSequence(lo, float(spacing), bv, tv, np.linspace(0.0, 1.0, int(steps) + 1))
