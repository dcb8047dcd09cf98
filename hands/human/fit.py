"""Fitting the parametric hand to measured keypoints: bone lengths from a sequence, angles per frame.

Unknowns: per frame the global pose T_world_wrist = [R0 Exp(omega) | t] (R0 the rotation of the frame's
keypoint wrist frame, so omega starts at 0) and the angles theta (21); shared by the sequence the 20
bone lengths and the 7 palm-ray angles (the subject's hand). Objective of a frame (metres):

    sum_k w_k |p_model_k(x, shape) - p_measured_k|^2 + |lambda theta|^2 + |mu viol(theta)|^2,

w_k = 1 for a present keypoint, 0 for a missing one. lambda (``angle_prior``, 1e-4 m/rad = 0.1 mm per
radian) holds unobservable directions still (a finger's abduction at 90 deg flexion) and moves
observable angles by ~(lambda / bone length)^2 < 1e-5 rad. viol(theta) = max(lo - theta, 0) +
max(theta - hi, 0) against the anatomical limits, weighted by mu (``limit_weight``, m/rad); it is 0 by
default, so the fit is plain least squares and the angles' plausibility is measured, not forced.
Angles stay in the parametrisation's principal domain (:data:`hands.human.angles.ANGLE_DOMAIN`).

Solver: scipy.optimize.least_squares throughout, Jacobians analytic (CasADi differentiates the same
forward kinematics the model evaluates). The shape comes from variable projection over a subset of
frames: an outer 'lm' over the 27 shape unknowns, whose residual is every subset frame solved for its
own pose and angles and whose Jacobian is the shape Jacobian projected off the frame's, J_s - J_f J_f^+
J_s (exact at the inner optimum). Then every frame is solved on its own with the shape fixed ('lm', or
'trf' bounded to the domain when 'lm' leaves it), which gives each frame its own convergence flag; each
frame starts from its K2J angles and again from the previous frame's solution, keeping the better.
Initial guess: the keypoints' wrist frames, median bone lengths and palm directions, K2J angles.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize
from tqdm.auto import tqdm

from hands.errors import InputError

from ..arrays import read_only
from ._ops import CA
from .angles import ANGLE_DOMAIN, K2J_ANGLE_NAMES, N_ANGLES
from .frames import to_wrist_frame, wrist_frame
from .k2j import k2j
from .model import BONES, N_BONES, PALM_ANGLE_NAMES, HandParams, HumanHandModel, hand_keypoints_base

N_PALM = len(PALM_ANGLE_NAMES)
N_FRAME = 6 + N_ANGLES  # omega (3), t (3), angles
N_SHAPE = N_BONES + N_PALM
# Bounds of a frame's unknowns: the pose is free, the angles stay in their principal domain.
_LO = np.concatenate([np.full(6, -np.inf), ANGLE_DOMAIN[:, 0]])
_HI = np.concatenate([np.full(6, np.inf), ANGLE_DOMAIN[:, 1]])


@dataclass(frozen=True)
class HandFitResult:
    """The fitted hand: shape (shared), per-frame pose and angles, and honest residuals.

    bone_lengths (20,) m, global_scale, bone_scale (20,) (lengths = template x global x bone_scale),
    palm_angles (7,) rad; per frame: angles (T, 21) rad, T_world_wrist (T, 4, 4), keypoints (T, 21, 3)
    fitted, errors (T, 21) m (distance fitted-measured, NaN where missing), residual (T,) m (mean error
    over the frame's present keypoints), converged (T,) (the frame's own polish converged),
    within_limits (T,) (all 21 angles inside the model's limits, angle_limits (21, 2)). Solver
    diagnostics: shape_converged, status, message, nfev (of the outer shape solve), cost_initial /
    cost_final (the objective, m^2, over the shape frames before and over all frames after).
    """

    bone_lengths: np.ndarray
    global_scale: float
    bone_scale: np.ndarray
    palm_angles: np.ndarray
    angles: np.ndarray
    T_world_wrist: np.ndarray
    keypoints: np.ndarray
    errors: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    within_limits: np.ndarray
    shape_converged: bool
    status: int
    message: str
    nfev: int
    cost_initial: float
    cost_final: float
    angle_limits: np.ndarray
    angle_names: tuple[str, ...] = K2J_ANGLE_NAMES

    @property
    def params(self) -> HandParams:
        """All frames as one batched HandParams for :meth:`HumanHandModel.keypoints`."""
        return HandParams(self.angles, self.T_world_wrist, self.global_scale, self.bone_scale, self.palm_angles)

    @property
    def all_converged(self) -> bool:
        return bool(self.shape_converged and np.all(self.converged))

    def fraction_within_limits(self, tolerance: float = 0.0) -> float:
        """Fraction of frames whose 21 angles are all inside the limits widened by ``tolerance`` rad."""
        lo, hi = self.angle_limits[:, 0] - tolerance, self.angle_limits[:, 1] + tolerance
        return float(np.mean(np.all((self.angles >= lo) & (self.angles <= hi), axis=1)))

    def residual_stats_mm(self) -> dict[str, float]:
        r = self.residual * 1e3
        return {"mean": float(np.mean(r)), "median": float(np.median(r)), "p95": float(np.percentile(r, 95)),
                "max": float(np.max(r))}

    def summary(self) -> str:
        s = self.residual_stats_mm()
        return (f"{len(self.residual)} frames: residual mean {s['mean']:.2f} mm, p95 {s['p95']:.2f} mm, "
                f"max {s['max']:.2f} mm; converged {int(np.sum(self.converged))}/{len(self.converged)} "
                f"(shape {'yes' if self.shape_converged else 'NO'}: {self.message}); within limits "
                f"{100 * self.fraction_within_limits():.1f}%; global scale {self.global_scale:.3f}")


def _exp_so3(w):
    """Rodrigues' Exp(omega) as a CasADi expression, smooth at omega = 0 (series below 1e-3 rad)."""
    th2 = ca.dot(w, w)
    small = th2 < 1e-6
    ths = ca.sqrt(ca.fmax(th2, 1e-6))
    A = ca.if_else(small, 1 - th2 / 6 + th2 ** 2 / 120, ca.sin(ths) / ths)
    B = ca.if_else(small, 0.5 - th2 / 24 + th2 ** 2 / 720, (1 - ca.cos(ths)) / ths ** 2)
    K = ca.skew(w)
    return ca.SX.eye(3) + A * K + B * (K @ K)


def _exp_so3_np(w: np.ndarray) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    with np.errstate(invalid="ignore", divide="ignore"):
        A = np.where(th < 1e-8, 1.0, np.sin(th) / th)
        B = np.where(th < 1e-8, 0.5, (1 - np.cos(th)) / th ** 2)
    return np.eye(3) + A * K + B * (K @ K)


class _Problem:
    """CasADi functions of one frame (keypoints and Jacobians) and the frame's least-squares problem."""

    def __init__(self, model: HumanHandModel, lam: float, limit_weight: float):
        w, t, a = ca.SX.sym("w", 3), ca.SX.sym("t", 3), ca.SX.sym("a", N_ANGLES)
        L, pa, R0 = ca.SX.sym("L", N_BONES), ca.SX.sym("pa", N_PALM), ca.SX.sym("R0", 3, 3)
        pts = hand_keypoints_base(CA, [a[i] for i in range(N_ANGLES)], [L[i] for i in range(N_BONES)],
                                  [pa[i] for i in range(N_PALM)])
        R = R0 @ _exp_so3(w)
        world = ca.vertcat(*[R @ p + t for p in pts])
        xf, xs = ca.vertcat(w, t, a), ca.vertcat(L, pa)
        self.frame = ca.Function("frame", [xf, xs, R0], [world, ca.jacobian(world, xf)])
        self.full = ca.Function("frame_full", [xf, xs, R0],
                                [world, ca.jacobian(world, xf), ca.jacobian(world, xs)])
        self._maps: dict[int, ca.Function] = {}
        self.fast = _FastFrame(self.frame)
        self.lam, self.mu = float(lam), float(limit_weight)
        self.lo, self.hi = model.angle_limits[:, 0], model.angle_limits[:, 1]

    def eval_all(self, XF: np.ndarray, xs: np.ndarray, R0: np.ndarray):
        """XF (T, 27), xs (27,), R0 (T, 3, 3) -> pred (T, 63), Jf (T, 63, 27), Js (T, 63, 27)."""
        T = XF.shape[0]
        if T not in self._maps:
            self._maps[T] = self.full.map(T, "serial")
        R0c = np.asarray(R0).transpose(1, 0, 2).reshape(3, 3 * T)  # horizontally stacked, one per frame
        pred, jf, js = self._maps[T](XF.T, np.repeat(xs[:, None], T, axis=1), R0c)
        pred = np.asarray(pred).T
        jf = np.asarray(jf).reshape(63, T, N_FRAME).transpose(1, 0, 2)
        js = np.asarray(js).reshape(63, T, N_SHAPE).transpose(1, 0, 2)
        return pred, jf, js

    def angle_rows(self, theta: np.ndarray):
        """Residual rows on the angles (prior, then limit violation) and their d/d(frame unknowns)."""
        below, above = theta < self.lo, theta > self.hi
        viol = np.where(below, self.lo - theta, 0.0) + np.where(above, theta - self.hi, 0.0)
        r = np.concatenate([self.lam * theta, self.mu * viol], axis=-1)
        dviol = np.where(below, -1.0, 0.0) + np.where(above, 1.0, 0.0)
        J = np.zeros(theta.shape[:-1] + (2 * N_ANGLES, N_FRAME))
        i = np.arange(N_ANGLES)
        J[..., i, 6 + i] = self.lam
        J[..., N_ANGLES + i, 6 + i] = self.mu * dviol
        return r, J

    def solve_frame(self, z0, xs, R0, w, target):
        """One frame, shape fixed: the scipy result ('lm'; 'trf' bounded to the domain if 'lm' leaves it)."""
        ev = self.fast
        ev.set_inputs(xs, R0)

        def f(z):
            p, _ = ev(z)
            return np.concatenate([w * (p - target), self.angle_rows(z[6:])[0]])

        def j(z):
            _, jf = ev(z)
            return np.vstack([w[:, None] * jf, self.angle_rows(z[6:])[1]])

        z0 = np.clip(z0, _LO + 1e-9, _HI - 1e-9)
        sol = scipy.optimize.least_squares(f, z0, jac=j, method="lm", xtol=1e-10, ftol=1e-10, gtol=1e-10,
                                           max_nfev=100 * N_FRAME)
        if np.all((sol.x >= _LO) & (sol.x <= _HI)):
            return sol
        return scipy.optimize.least_squares(f, z0, jac=j, method="trf", bounds=(_LO, _HI), xtol=1e-10,
                                            ftol=1e-10, gtol=1e-10, max_nfev=100 * N_FRAME)


class _FastFrame:
    """Evaluates the one-frame CasADi function through its buffer (no per-call conversions).

    The Jacobian output is sparse; it is scattered into a dense (63, 27) array.
    """

    def __init__(self, f: ca.Function):
        self.buf, self.run = f.buffer()
        self.z = np.zeros(N_FRAME)
        self.xs = np.zeros(N_SHAPE)
        self.R0 = np.zeros(9)
        self.p = np.zeros(63)
        sp = f.sparsity_out(1)
        self.jnz = np.zeros(sp.nnz())
        self.rows, self.cols = (np.asarray(v, dtype=int) for v in sp.get_triplet())
        for k, a in enumerate((self.z, self.xs, self.R0)):
            self.buf.set_arg(k, memoryview(a))
        self.buf.set_res(0, memoryview(self.p))
        self.buf.set_res(1, memoryview(self.jnz))
        self._last = None

    def set_inputs(self, xs, R0):
        self.xs[:] = xs
        self.R0[:] = np.asarray(R0).ravel(order="F")  # CasADi matrices are column-major
        self._last = None

    def __call__(self, z):
        z = np.asarray(z, dtype=float)
        if self._last is None or not np.array_equal(self._last, z):
            self.z[:] = z
            self.run()
            self._last = z.copy()
        J = np.zeros((63, N_FRAME))
        J[self.rows, self.cols] = self.jnz
        return self.p.copy(), J


def frame_kinematics(model: HumanHandModel | None = None) -> _FastFrame:
    """The fitter's fast one-frame evaluator, for other fitters (transfer's hand-on-object fit):
    ``ev.set_inputs(shape (27,) = lengths + palm angles, R0 (3,3))``, then ``ev(z) -> (keypoints (63,), dp/dz
    (63, 27))`` for z = (omega, t, angles) and T_world_wrist = [R0 Exp(omega) | t]."""
    return _FastFrame(_Problem(HumanHandModel() if model is None else model, 0.0, 0.0).frame)


def _validate(keypoints_seq):
    pos = np.asarray(getattr(keypoints_seq, "positions", keypoints_seq), dtype=float)
    valid = getattr(keypoints_seq, "valid", None)
    if pos.ndim == 2:
        pos = pos[None]
    if pos.ndim != 3 or pos.shape[1:] != (21, 3):
        raise InputError(f"keypoints_seq must have shape (T, 21, 3) or (21, 3), got {pos.shape}")
    valid = np.all(np.isfinite(pos), axis=-1) if valid is None else np.asarray(valid, bool).reshape(pos.shape[:2])
    base = [0, 5, 17]
    if not np.all(valid[:, base]):
        bad = np.flatnonzero(~np.all(valid[:, base], axis=1))
        raise InputError(f"the wrist, index_mcp and pinky_mcp must be present in every frame to fit (they "
                         f"define the wrist frame); missing in {bad.size} frame(s), first {bad[:5].tolist()}")
    return pos, valid


def _initial_shape(local: np.ndarray, valid: np.ndarray, model: HumanHandModel):
    """Median bone lengths and palm-ray angles of the sequence, in the canonical wrist frame."""
    L = np.empty(N_BONES)
    for b, (_, i, j) in enumerate(BONES):
        ok = valid[:, i] & valid[:, j]
        L[b] = np.median(np.linalg.norm(local[ok, j] - local[ok, i], axis=-1)) if ok.any() \
            else model.template_bone_lengths[b]

    def az_el(k, default_az, default_el):
        ok = valid[:, k]
        if not ok.any():
            return default_az, default_el
        p = np.median(local[ok, k], axis=0)
        return np.arctan2(p[1], p[2]), np.arcsin(np.clip(p[0] / np.linalg.norm(p), -1, 1))

    tp = model.template_palm_angles
    ai, _ = az_el(5, tp[0], 0.0)
    am, em = az_el(9, tp[1], tp[2])
    ar, er = az_el(13, tp[3], tp[4])
    at, et = az_el(1, tp[5], tp[6])
    palm = np.array([ai, am, em, ar, er, at, et])
    # The pinky azimuth is derived: asin(L_index sin az_index / L_pinky) must stay defined.
    L[16] = max(L[16], 1.001 * abs(L[4] * np.sin(ai)))
    return L, palm


def fit_hand_model(keypoints_seq, model: HumanHandModel | None = None, *, bone_lengths=None,
                   palm_angles=None, shape_frames: int | None = 64, angle_prior: float = 1e-4,
                   limit_weight: float = 0.0, max_nfev: int = 60, progress: bool = True) -> HandFitResult:
    """Fit :class:`HumanHandModel` to (T, 21, 3) keypoints (metres) or a HumanKeypoints.

    The subject's shape (bone lengths, palm angles) is estimated from ``shape_frames`` frames spread
    evenly over the sequence (all frames when None or when T is smaller), by variable projection: an
    outer least_squares over the 27 shape unknowns whose residual is that of every frame solved for its
    own pose and angles (Jacobian: the shape Jacobian projected off the frame's, exact at the inner
    optimum). Then every frame is solved with the shape fixed. ``bone_lengths`` (20,) and/or
    ``palm_angles`` (7,) fix those parts of the shape. Missing keypoints (NaN, or ``valid`` False in a
    HumanKeypoints) are left out; the wrist, index MCP and pinky MCP must be present in every frame.
    ``limit_weight`` (m/rad; 0.2 keeps MediaPipe's frames within 0.5 deg of the limits for +0.07 mm of
    mean residual) softly pulls angles back inside the anatomical limits.
    """
    model = HumanHandModel() if model is None else model
    pos, valid = _validate(keypoints_seq)
    T = pos.shape[0]
    pos0 = np.where(valid[..., None], pos, 0.0)
    if np.abs(pos0).max() > 100:
        raise InputError("keypoints must be in metres (coordinates beyond 100 m found)")
    filled_in = np.where(valid[..., None], pos, pos[:, :1])
    T0 = np.array(wrist_frame(filled_in))
    local, _ = to_wrist_frame(filled_in)
    L0, pa0 = _initial_shape(local, valid, model)
    free = np.ones(N_SHAPE, dtype=bool)
    if bone_lengths is not None:
        L0 = np.asarray(bone_lengths, float).reshape(N_BONES)
        free[:N_BONES] = False
    if palm_angles is not None:
        pa0 = np.asarray(palm_angles, float).reshape(N_PALM)
        free[N_BONES:] = False
    # K2J needs every keypoint; missing ones start from the template's flat hand.
    filled = np.where(valid[..., None], local, model.keypoints_base(np.zeros(N_ANGLES), L0, pa0)[None])
    th0 = np.array(k2j(filled).angles)
    XF0 = np.concatenate([np.zeros((T, 3)), T0[:, :3, 3], th0], axis=1)
    xs0 = np.concatenate([L0, pa0])
    R0 = T0[:, :3, :3]
    W = np.repeat(valid.astype(float), 3, axis=1)  # (T, 63)
    target = pos0.reshape(T, 63)
    if not (angle_prior >= 0 and limit_weight >= 0):
        raise InputError(f"angle_prior and limit_weight must be >= 0, got {angle_prior}, {limit_weight}")
    prob = _Problem(model, angle_prior, limit_weight)

    # -- the shape, by variable projection over a spread subset of frames -----------------------------
    n_sub = T if shape_frames is None else max(1, min(T, int(shape_frames)))
    idx = np.unique(np.linspace(0, T - 1, n_sub).round().astype(int))
    Z = XF0[idx].copy()
    state: dict = {}

    def full_shape(s_free):
        xs = xs0.copy()
        xs[free] = s_free
        return xs

    def inner(s_free):
        key = np.asarray(s_free).tobytes()
        if state.get("key") != key:
            xs = full_shape(s_free)
            res = []
            for k, i in enumerate(idx):
                sol = prob.solve_frame(Z[k], xs, R0[i], W[i], target[i])
                Z[k] = sol.x
                res.append(sol.fun)
            state.update(key=key, res=np.concatenate(res), Z=Z.copy(), xs=xs)
        return state

    def outer_fun(s_free):
        return inner(s_free)["res"]

    def outer_jac(s_free):
        st = inner(s_free)
        _, jf, js = prob.eval_all(st["Z"], st["xs"], R0[idx])
        n = len(idx)
        Jf = np.concatenate([W[idx, :, None] * jf, prob.angle_rows(st["Z"][:, 6:])[1]], axis=1)
        Js = np.concatenate([W[idx, :, None] * js[..., free], np.zeros((n, 2 * N_ANGLES, int(free.sum())))], axis=1)
        JtJ = np.einsum("nki,nkj->nij", Jf, Jf)
        JtJs = np.einsum("nki,nkj->nij", Jf, Js)
        return (Js - Jf @ np.linalg.solve(JtJ, JtJs)).reshape(-1, int(free.sum()))

    cost0 = 0.5 * float(np.sum(outer_fun(xs0[free]) ** 2)) if free.any() else float("nan")
    if free.any():
        sol = scipy.optimize.least_squares(outer_fun, xs0[free], jac=outer_jac, method="lm", x_scale="jac",
                                           ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
        xs = full_shape(sol.x)
        shape_ok, status, message, nfev = bool(sol.status > 0), int(sol.status), str(sol.message), int(sol.nfev)
    else:
        xs, shape_ok, status, message, nfev = xs0, True, 0, "shape given, not fitted", 0

    # -- every frame, shape fixed ------------------------------------------------------------------
    XF = XF0.copy()
    XF[idx] = state["Z"] if "Z" in state else XF0[idx]
    converged = np.zeros(T, dtype=bool)
    for i in tqdm(range(T), desc="fit hand frames", disable=not progress, leave=False):
        s_i = prob.solve_frame(XF[i], xs, R0[i], W[i], target[i])
        if i > 0:
            # A sequence moves little between frames: the previous frame's angles are a second start.
            z = XF0[i].copy()
            z[6:] = XF[i - 1, 6:]
            s_b = prob.solve_frame(z, xs, R0[i], W[i], target[i])
            if s_b.cost < s_i.cost:
                s_i = s_b
        XF[i], converged[i] = s_i.x, s_i.status > 0

    # -- results -----------------------------------------------------------------------------------
    pred, _, _ = prob.eval_all(XF, xs, R0)
    fitted = pred.reshape(T, 21, 3)
    errors = np.where(valid, np.linalg.norm(fitted - pos0, axis=-1), np.nan)
    residual = np.nanmean(errors, axis=1)
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, :3, :3] = R0 @ _exp_so3_np(XF[:, :3])
    Tw[:, :3, 3] = XF[:, 3:6]
    angles = XF[:, 6:]
    L, pa = xs[:N_BONES], xs[N_BONES:]
    g = model.global_scale_of(L)
    r_full = np.concatenate([(W * (pred - target)).ravel(), prob.angle_rows(angles)[0].ravel()])
    return HandFitResult(
        bone_lengths=read_only(L), global_scale=g, bone_scale=read_only(L / (g * model.template_bone_lengths)),
        palm_angles=read_only(pa), angles=read_only(angles), T_world_wrist=read_only(Tw), keypoints=read_only(fitted),
        errors=read_only(errors), residual=read_only(residual), converged=read_only(converged, None),
        within_limits=read_only(np.all(model.within_limits(angles), axis=1), None),
        shape_converged=shape_ok, status=status, message=message, nfev=nfev,
        cost_initial=cost0, cost_final=0.5 * float(np.sum(r_full ** 2)), angle_limits=read_only(model.angle_limits))
