"""Fitting the human hand model onto an object: the one optimiser behind grasp synthesis and contact transport.

Unknowns z = (omega (3), t (3), theta (21)): the global pose T_object_wrist = [R0 Exp(omega) | t] (R0 a fixed
start rotation, so omega starts at 0) and the 21 joint angles of :class:`hands.human.HumanHandModel`; the bone
lengths and palm directions are fixed (the subject's hand). Everything is in the object's frame, metres.

Residual rows (stacked, least squares), each with its weight (m⁻¹-free: all rows are metres or radians):

contact      w_c (sd(p_i) − r_i − ε)       hand sample i (a point on a bone axis, capsule radius r_i) touches
                                           the surface: its capsule surface lies on the object's zero level;
target       w_t (p_i − g_i)               hand sample i reaches a given point g_i (transported contacts);
penetration  w_p max(r_j + ε − sd(p_j), 0) every hand sample j (keypoints and points along every capsule) stays
                                           out of the object by its capsule radius;
L_self       w_s max(δ_ij − ‖h_i − h_j‖, 0) over the self-collision pairs of :mod:`hands.human.self_collision`
                                           (the paper's L_self as hinge rows: their squares are minimised and
                                           the loss itself is reported);
limits       w_l viol(θ)                   viol = max(lo − θ, 0) + max(θ − hi, 0), the anatomical limits;
prior        w_a (θ − θ_ref), w_x (pose − pose_ref)  a posture (grasp type) and, when warm-starting, the
                                           previous pose (keeps a transported grasp from jumping).

ε (``clearance``, 0.5 mm) keeps the capsules just off the surface: between samples a capsule's straight side
would otherwise cut into convex parts (measured: 0.2 cm³ of penetration volume at ε = 0 on the drill).
sd is the object's signed distance (:meth:`transfer.objects.ToolObject.sdf_grid`, or any
:class:`transfer.objects.SdfGrid`, e.g. an interpolated shape). The keypoints' Jacobian is exact (CasADi
differentiates the model's own forward kinematics, :func:`hands.human.fit.frame_kinematics`); samples along capsules are fixed linear combinations of
keypoints, so their Jacobians follow. Solver: scipy.optimize.least_squares, 'lm' (MINPACK; the hinges are
piecewise smooth). Not 'trf': its per-iteration SVD goes through the multithreaded BLAS, which on this shared
2-core machine took 0.35 s a call instead of 1.5 ms single-threaded.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from hands.arrays import read_only
from hands.human.angles import N_ANGLES
from hands.human.fit import frame_kinematics
from hands.human.model import CAPSULES, HumanHandModel
from hands.human.self_collision import default_pair_weights, default_thresholds, self_collision_loss

from .errors import TransferError

N_Z = 6 + N_ANGLES
SAMPLE_SPACING = 0.008  # m: the largest gap between penetration samples along a capsule (hand_samples)
TOUCH_TOLERANCE = 0.004  # m: a contact sample whose capsule surface is within 4 mm of the object surface touches



def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues' rotation Exp(ω) (3,3)."""
    w = np.asarray(w, dtype=float)
    th = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-9:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th ** 2 * (K @ K)


def hand_samples(model: HumanHandModel, lengths=None, palm_angles=None,
                 scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """(S (N,21), radii (N,), names): points on the hand's bone axes as combinations of the 21 keypoints.

    The 21 keypoints first (radius: the largest capsule meeting there), then points along every capsule of
    :data:`hands.human.model.CAPSULES` (its radius) at fractions k/n, n a multiple of 4 with spacing at most
    SAMPLE_SPACING (a capsule's straight side between samples 8 mm apart sags at most ~0.3 mm into a 25 mm
    cylinder; at 20 mm, the palm's 82 mm metacarpals with 3 samples, it cut 2 mm into the hammer). Names are
    ``kp<k>`` and ``<capsule>@<fraction>`` (e.g. ``index_middle@0.5``)."""
    L = model.template_bone_lengths * scale if lengths is None else np.asarray(lengths, float)
    pa = model.template_palm_angles if palm_angles is None else np.asarray(palm_angles, float)
    kp0 = model.keypoints_base(np.zeros(N_ANGLES), L, pa)
    r_kp = model.keypoint_radii(scale)
    rows, radii, names = [np.eye(21)], [np.asarray(r_kp)], [f"kp{k}" for k in range(21)]
    for (name, a, b, _), r in zip(CAPSULES, model.capsule_radii * scale):
        n = 4 * int(np.ceil(np.linalg.norm(kp0[b] - kp0[a]) / (4 * SAMPLE_SPACING)))
        for k in range(1, n):
            u = k / n
            s = np.zeros(21)
            s[a], s[b] = 1 - u, u
            rows.append(s[None])
            radii.append([r])
            names.append(f"{name}@{u:g}")
    return np.vstack(rows), np.concatenate(radii), tuple(names)


@dataclass(frozen=True)
class FitWeights:
    """Weights of the residual blocks (module docstring); all rows are in metres or radians."""

    contact: float = 1.0
    target: float = 1.0
    penetration: float = 10.0
    self_collision: float = 3.0
    limits: float = 1.0
    angle_prior: float = 0.01
    pose_prior: float = 0.0


@dataclass(frozen=True)
class HandObjectFit:
    """A fitted hand on an object (object frame). Arrays read-only.

    z (27,), T_object_wrist (4,4), angles (21,), keypoints (21,3) m; diagnostics: max_penetration (m, the
    deepest capsule into the object, 0 when clear), contact_gap (K,) m (sd − r of the contact samples),
    n_contacts (contact samples within TOUCH_TOLERANCE of the surface), self_collision (L_self, m),
    self_collision_depth (m, the deepest finger-finger overlap), within_limits, cost, converged, reason.
    """

    z: np.ndarray
    T_object_wrist: np.ndarray
    angles: np.ndarray
    keypoints: np.ndarray
    max_penetration: float
    contact_gap: np.ndarray
    n_contacts: int
    self_collision: float
    self_collision_depth: float
    within_limits: bool
    cost: float
    converged: bool
    reason: str
    nfev: int = 0
    contact_samples: tuple[int, ...] = field(default=())


class HandObjectProblem:
    """The residual of the module docstring for one hand (fixed shape) on one signed-distance field."""

    def __init__(self, sdf, model: HumanHandModel | None = None, *, bone_lengths=None, palm_angles=None,
                 scale: float = 1.0, weights: FitWeights = FitWeights(), use_self_collision: bool = True,
                 exact_sdf=None, clearance: float = 0.0005):
        # exact_sdf (points -> sd): used for the reported diagnostics (the grid interpolates within its spacing)
        self.exact = sdf if exact_sdf is None else exact_sdf
        self.model = HumanHandModel() if model is None else model
        self.sdf = sdf
        self.L = np.asarray(self.model.template_bone_lengths * scale if bone_lengths is None else bone_lengths,
                            float)
        self.pa = np.asarray(self.model.template_palm_angles if palm_angles is None else palm_angles, float)
        self.scale = float(scale)
        self.w = weights
        self.use_self = bool(use_self_collision)
        self.S, self.radii, self.sample_names = hand_samples(self.model, self.L, self.pa, scale)
        self.clearance = float(clearance)
        K, D = default_pair_weights(), default_thresholds(scale)
        iu, ju = np.triu_indices(21, 1)
        keep = K[iu, ju] > 0
        self.pi, self.pj, self.pd = iu[keep], ju[keep], D[iu, ju][keep]
        self.lo, self.hi = self.model.angle_limits[:, 0], self.model.angle_limits[:, 1]
        self._ev = frame_kinematics(self.model)
        self._shape = np.concatenate([self.L, self.pa])
        self._R0 = None

    # -------------------------------------------------------------------------------------- kinematics
    def keypoints(self, z, R0) -> tuple[np.ndarray, np.ndarray]:
        """(keypoints (21,3), Jacobian (21,3,27)) in the object frame."""
        R0 = np.asarray(R0, float)
        if self._R0 is None or not np.array_equal(self._R0, R0):
            self._ev.set_inputs(self._shape, R0)
            self._R0 = R0.copy()
        p, J = self._ev(np.asarray(z, float))
        return p.reshape(21, 3), J.reshape(21, 3, N_Z)

    def pose(self, z, R0) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = np.asarray(R0) @ exp_so3(np.asarray(z)[:3])
        T[:3, 3] = np.asarray(z)[3:6]
        return T

    # -------------------------------------------------------------------------------------- residual
    def residual(self, z, R0, contacts, targets, theta_ref, z_ref):
        kp, Jk = self.keypoints(z, R0)
        P = self.S @ kp  # (N,3) samples
        JP = (self.S @ Jk.reshape(21, -1)).reshape(-1, 3, N_Z)
        sd, g = self.sdf.value_and_gradient(P)
        w = self.w
        rows, jacs = [], []
        if len(contacts):
            c = np.asarray(contacts, int)
            rows.append(w.contact * (sd[c] - self.radii[c] - self.clearance))
            jacs.append(w.contact * np.einsum("nc,ncz->nz", g[c], JP[c]))
        if targets is not None:
            ti, tp = targets
            rows.append(w.target * (P[ti] - tp).ravel())
            jacs.append(w.target * JP[ti].reshape(-1, N_Z))
        pen = self.radii + self.clearance - sd
        act = pen > 0
        rows.append(w.penetration * np.where(act, pen, 0.0))
        jacs.append(-w.penetration * act[:, None] * np.einsum("nc,ncz->nz", g, JP))
        if self.use_self:
            d = kp[self.pi] - kp[self.pj]
            dist = np.linalg.norm(d, axis=1)
            a = self.pd - dist > 0
            u = d / np.maximum(dist, 1e-12)[:, None]
            rows.append(w.self_collision * np.where(a, self.pd - dist, 0.0))
            jacs.append(-w.self_collision * a[:, None] * np.einsum("pc,pcz->pz", u, Jk[self.pi] - Jk[self.pj]))
        th = np.asarray(z)[6:]
        below, above = th < self.lo, th > self.hi
        rows.append(w.limits * (np.where(below, self.lo - th, 0.0) + np.where(above, th - self.hi, 0.0)))
        Jl = np.zeros((N_ANGLES, N_Z))
        Jl[np.arange(N_ANGLES), 6 + np.arange(N_ANGLES)] = w.limits * (above.astype(float) - below)
        jacs.append(Jl)
        if theta_ref is not None and w.angle_prior > 0:
            rows.append(w.angle_prior * (th - theta_ref))
            Ja = np.zeros((N_ANGLES, N_Z))
            Ja[np.arange(N_ANGLES), 6 + np.arange(N_ANGLES)] = w.angle_prior
            jacs.append(Ja)
        if z_ref is not None and w.pose_prior > 0:
            rows.append(w.pose_prior * (np.asarray(z)[:6] - z_ref[:6]))
            Jx = np.zeros((6, N_Z))
            Jx[np.arange(6), np.arange(6)] = w.pose_prior
            jacs.append(Jx)
        return np.concatenate(rows), np.vstack(jacs)

    # -------------------------------------------------------------------------------------- solve
    def solve(self, z0, R0, contacts=(), targets=None, theta_ref=None, z_ref=None,
              max_nfev: int = 200) -> HandObjectFit:
        """Least squares from z0; ``contacts`` sample indices to touch, ``targets`` (indices, points (k,3))."""
        z0 = np.asarray(z0, float).copy()
        if z0.shape != (N_Z,) or not np.all(np.isfinite(z0)):
            raise TransferError(f"the start z0 must be {N_Z} finite numbers (omega, t, 21 angles), got {z0.shape}")
        if targets is not None:
            targets = (np.asarray(targets[0], int), np.asarray(targets[1], float).reshape(-1, 3))
        cache: dict = {}

        def ev(z):
            key = z.tobytes()
            if cache.get("k") != key:
                cache["k"], cache["v"] = key, self.residual(z, R0, contacts, targets, theta_ref, z_ref)
            return cache["v"]

        sol = scipy.optimize.least_squares(lambda z: ev(z)[0], z0, jac=lambda z: ev(z)[1], method="lm",
                                           x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=max_nfev)
        return self.evaluate(sol.x, R0, contacts, cost=float(sol.cost), converged=bool(sol.status > 0),
                             reason=str(sol.message), nfev=int(sol.nfev))

    def evaluate(self, z, R0, contacts=(), cost: float = float("nan"), converged: bool = True,
                 reason: str = "evaluated, not solved", nfev: int = 0) -> HandObjectFit:
        """Diagnostics of a configuration z (no solve)."""
        z = np.asarray(z, float)
        kp, _ = self.keypoints(z, R0)
        P = self.S @ kp
        sd = np.asarray(self.exact(P), float)
        gap = sd - self.radii
        c = np.asarray(contacts, int)
        sc = self_collision_loss(kp, scale=self.scale)
        inside = bool(np.all(self.model.within_limits(z[6:], tol=1e-3)))
        return HandObjectFit(
            z=read_only(z), T_object_wrist=read_only(self.pose(z, R0)), angles=read_only(z[6:]), keypoints=read_only(kp),
            max_penetration=float(max(0.0, -gap.min())), contact_gap=read_only(gap[c]),
            n_contacts=int(np.sum(np.abs(gap[c]) < TOUCH_TOLERANCE)), self_collision=float(sc.value),
            self_collision_depth=float(sc.max_penetration), within_limits=inside, cost=cost,
            converged=converged, reason=reason, nfev=nfev, contact_samples=tuple(int(i) for i in c))

    def sample_points(self, keypoints) -> np.ndarray:
        """(N,3) hand samples for keypoints (21,3)."""
        return self.S @ np.asarray(keypoints, float)

    def sample_index(self, name: str) -> int:
        try:
            return self.sample_names.index(name)
        except ValueError:
            raise TransferError(f"unknown hand sample {name!r}; samples: {', '.join(self.sample_names)}") from None
