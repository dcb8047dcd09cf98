"""Cost terms of the keypoint mapping. Each term turns symbolic robot quantities into residual groups.

A residual group is a small vector r_g(x, p) with a kernel ρ and a weight w: the problem minimises
Σ_g w_g ρ(‖r_g‖). Kernels: ``"norm"`` (the paper's Σ w_i ‖v_H,i − v_R,i‖, smoothed as √(u² + ε²) − ε so it is
differentiable at zero), ``"squared"`` (u²) and ``"huber"`` (u²/(2δ) below δ, u − δ/2 above). Terms only build
CasADi expressions; the problem composes them and the solvers never see which term a group came from.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import RetargetError

KERNELS = {"squared": 0, "norm": 1, "huber": 2}


def kernel_code(kernel: str) -> int:
    try:
        return KERNELS[kernel]
    except KeyError:
        raise RetargetError(f"unknown cost kernel {kernel!r}; valid kernels: {', '.join(KERNELS)}") from None


@dataclass(frozen=True)
class ResidualGroup:
    name: str
    size: int
    kernel: str
    param: float  # ε of "norm", δ of "huber", unused for "squared"
    weight: float


def kernel_value(kernel: str, u2, c: float):
    """ρ(u) from u² (CasADi or NumPy), matching the C++ solver exactly."""
    sqrt = ca.sqrt if isinstance(u2, (ca.SX, ca.MX, ca.DM)) else np.sqrt
    if kernel == "squared":
        return u2
    if kernel == "norm":
        return sqrt(u2 + c * c) - c
    u = sqrt(u2 + 1e-300)
    if isinstance(u2, (ca.SX, ca.MX, ca.DM)):
        return ca.if_else(u <= c, u2 / (2 * c), u - 0.5 * c)
    return np.where(u <= c, u2 / (2 * c), u - 0.5 * c)


@dataclass
class Terms:
    """Residual expressions and their groups, in the order the solver sees them."""

    residuals: list = field(default_factory=list)
    groups: list[ResidualGroup] = field(default_factory=list)
    jacobians: list = field(default_factory=list)  # per residual: its Jacobian expression, or None (use AD)

    def add(self, name: str, r, kernel: str, param: float, weight: float, jacobian=None) -> None:
        kernel_code(kernel)
        n = int(r.numel())
        if n == 0:
            return
        self.residuals.append(ca.reshape(r, n, 1))
        self.groups.append(ResidualGroup(name, n, kernel, float(param), float(weight)))
        self.jacobians.append(jacobian)

    def stacked(self):
        return ca.vertcat(*self.residuals) if self.residuals else ca.SX(0, 1)

    def stacked_jacobian(self, x):
        """dr/dx: the given Jacobians where a term supplied one (chain rule through the kinematics' own point
        Jacobians, much smaller generated code than differentiating the forward kinematics again), AD elsewhere."""
        blocks = [ca.jacobian(r, x) if J is None else J for r, J in zip(self.residuals, self.jacobians)]
        return ca.vertcat(*blocks) if blocks else ca.SX(0, x.numel())


@dataclass(frozen=True)
class KeypointCost:
    """Σ_i w_i ρ(‖s·(v_H,i − v_H,wrist) + v_H,wrist − v_R,i(x)‖): robot points onto (scaled) human keypoints."""

    kernel: str = "norm"
    epsilon: float = 1e-3  # m: smoothing of the norm (ε) or Huber threshold δ; 1 mm keeps the LM fast (measured)
    weight: float = 1.0

    def build(self, terms: Terms, names: Sequence[str], robot_points, targets, point_weights: Sequence[float]) -> None:
        for i, (name, w) in enumerate(zip(names, point_weights)):
            r = robot_points[i, :].T - targets[i, :].T
            terms.add(f"keypoint:{name}", r, self.kernel, self.epsilon, self.weight * w)


@dataclass(frozen=True)
class HingeCost:
    """w · max(0, g)² for scalar expressions g (penetration, self-collision penalties).

    ``dg`` (rows of dg/dx), when given, becomes the Jacobian of the active rows (0 where g ≤ 0)."""

    weight: float

    def build(self, terms: Terms, name: str, g, dg=None) -> None:
        if g.numel():
            J = None if dg is None else ca.repmat(ca.if_else(g > 0, 1, 0), 1, dg.shape[1]) * dg
            terms.add(name, ca.fmax(g, 0), "squared", 0.0, self.weight, J)


@dataclass(frozen=True)
class RegularisationCost:
    """w · ‖x − x_ref‖² on a sub-vector (e.g. the free-wrist perturbation, which is 0 at the reference)."""

    weight: float

    def build(self, terms: Terms, name: str, x, x_ref) -> None:
        if self.weight > 0 and x.numel():
            terms.add(name, x - x_ref, "squared", 0.0, self.weight)
