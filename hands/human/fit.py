"""Fitting the parametric hand to measured keypoints: bone lengths from a sequence, angles per frame.

Unknowns: per frame the global pose T_world_wrist = T0 . [Exp(omega) | t - t0] (T0 the frame's
keypoint wrist frame, so omega starts at 0) and the angles theta (21); shared by the sequence the 20
bone lengths and the 7 palm-ray angles (the subject's hand). Objective (metres):

    sum_t sum_k w_tk |p_model_k(x_t, shape) - p_measured_tk|^2  +  sum_t |lambda theta_t|^2,

w_tk = 1 for a present keypoint and 0 for a missing one; lambda (``angle_prior``, default 1e-4 m/rad,
i.e. 0.1 mm per radian) only holds unobservable directions (the abduction of a finger flexed 90 deg)
still and moves observable angles by ~(lambda / bone length)^2, below 1e-5 rad.

Solver: scipy.optimize.least_squares ('trf', sparse Jacobian, LSMR) on the whole sequence, with the
Jacobian *analytic*: CasADi differentiates the same forward kinematics the model evaluates. Then, the
shape fixed, every frame is polished on its own ('lm', dense) so that each frame has its own
convergence flag. Initial guess: wrist frames, median bone lengths and palm directions, and K2J angles.
Angles are not bounded: the fraction of frames inside the anatomical limits is reported, not forced.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize
import scipy.sparse
from tqdm.auto import tqdm

from hands.errors import InputError

from ._ops import CA
from .angles import K2J_ANGLE_NAMES, N_ANGLES
from .frames import to_wrist_frame, wrist_frame
from .k2j import k2j
from .model import BONES, N_BONES, PALM_ANGLE_NAMES, HandParams, HumanHandModel, hand_keypoints_base

N_PALM = len(PALM_ANGLE_NAMES)
N_FRAME = 6 + N_ANGLES  # omega (3), t (3), angles
N_SHAPE = N_BONES + N_PALM


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float) if not isinstance(a, np.ndarray) or a.dtype != bool else a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class HandFitResult:
    """The fitted hand: shape (shared), per-frame pose and angles, and honest residuals.

    bone_lengths (20,) m, global_scale, bone_scale (20,) (lengths = template x global x bone_scale),
    palm_angles (7,) rad; per frame: angles (T, 21) rad, T_world_wrist (T, 4, 4), keypoints (T, 21, 3)
    fitted, errors (T, 21) m (distance fitted-measured, NaN where missing), residual (T,) m (mean error
    over the frame's present keypoints), converged (T,) (the frame's own polish converged),
    within_limits (T,) (all 21 angles inside the model's limits). Solver diagnostics: shape_converged,
    status, message, nfev, cost_initial / cost_final (the objective, m^2).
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
    angle_names: tuple[str, ...] = K2J_ANGLE_NAMES

    @property
    def params(self) -> HandParams:
        """All frames as one batched HandParams for :meth:`HumanHandModel.keypoints`."""
        return HandParams(self.angles, self.T_world_wrist, self.global_scale, self.bone_scale, self.palm_angles)

    @property
    def all_converged(self) -> bool:
        return bool(self.shape_converged and np.all(self.converged))

    def fraction_within_limits(self) -> float:
        return float(np.mean(self.within_limits))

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
    """The CasADi frame function and its Jacobian, mapped over the frames."""

    def __init__(self, model: HumanHandModel, n_frames: int):
        w, t, a = ca.SX.sym("w", 3), ca.SX.sym("t", 3), ca.SX.sym("a", N_ANGLES)
        L, pa, R0 = ca.SX.sym("L", N_BONES), ca.SX.sym("pa", N_PALM), ca.SX.sym("R0", 3, 3)
        pts = hand_keypoints_base(CA, [a[i] for i in range(N_ANGLES)], [L[i] for i in range(N_BONES)],
                                  [pa[i] for i in range(N_PALM)])
        R = R0 @ _exp_so3(w)
        world = ca.vertcat(*[R @ p + t for p in pts])
        xf, xs = ca.vertcat(w, t, a), ca.vertcat(L, pa)
        f = ca.Function("frame", [xf, xs, R0], [world, ca.jacobian(world, xf), ca.jacobian(world, xs)])
        self.f = f
        self.fm = f.map(n_frames, "serial") if n_frames > 1 else f
        self.n = n_frames

    def eval(self, XF: np.ndarray, xs: np.ndarray, R0: np.ndarray):
        """XF (T, 27), xs (27,), R0 (T, 3, 3) -> pred (T, 63), Jf (T, 63, 27), Js (T, 63, 27)."""
        T = XF.shape[0]
        fm = self.fm if T == self.n else self.f.map(T, "serial")
        R0c = np.asarray(R0).transpose(1, 0, 2).reshape(3, 3 * T)  # horizontally stacked, one per frame
        pred, jf, js = fm(XF.T, np.repeat(xs[:, None], T, axis=1), R0c)
        pred = np.asarray(pred).T
        jf = np.asarray(jf).reshape(63, T, N_FRAME).transpose(1, 0, 2)
        js = np.asarray(js).reshape(63, T, N_SHAPE).transpose(1, 0, 2)
        return pred, jf, js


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
                   palm_angles=None, angle_prior: float = 1e-4, max_nfev: int = 200,
                   progress: bool = True) -> HandFitResult:
    """Fit :class:`HumanHandModel` to (T, 21, 3) keypoints (metres) or a HumanKeypoints.

    ``bone_lengths`` (20,) and ``palm_angles`` (7,), when given, fix the subject's shape (only poses
    and angles are fitted). Missing keypoints (NaN, or ``valid`` False in a HumanKeypoints) are left out
    of the objective; the wrist, index MCP and pinky MCP must be present in every frame.
    """
    model = HumanHandModel() if model is None else model
    pos, valid = _validate(keypoints_seq)
    T = pos.shape[0]
    pos0 = np.where(valid[..., None], pos, 0.0)
    if not np.all(np.isfinite(pos0)) or np.abs(pos0).max() > 100:
        raise InputError("keypoints must be finite and in metres (coordinates beyond 100 m found)")
    T0 = np.array(wrist_frame(np.where(valid[..., None], pos, pos[:, :1])))
    local, _ = to_wrist_frame(np.where(valid[..., None], pos, pos[:, :1]))
    fix_shape = bone_lengths is not None and palm_angles is not None
    L0, pa0 = _initial_shape(local, valid, model)
    if bone_lengths is not None:
        L0 = np.asarray(bone_lengths, float).reshape(N_BONES)
    if palm_angles is not None:
        pa0 = np.asarray(palm_angles, float).reshape(N_PALM)
    # K2J needs every keypoint; missing ones start from the template's flat hand.
    filled = np.where(valid[..., None], local, model.keypoints_base(np.zeros(N_ANGLES), L0, pa0)[None])
    th0 = np.array(k2j(filled).angles)
    XF0 = np.concatenate([np.zeros((T, 3)), T0[:, :3, 3], th0], axis=1)
    xs0 = np.concatenate([L0, pa0])
    R0 = T0[:, :3, :3]
    W = np.repeat(valid.astype(float), 3, axis=1)  # (T, 63)
    target = pos0.reshape(T, 63)
    lam = float(angle_prior)
    prob = _Problem(model, T)
    bar = tqdm(total=2, desc="fit hand model", disable=not progress, leave=False)

    # -- the whole sequence ------------------------------------------------------------------------
    n_free_shape = 0 if fix_shape else N_SHAPE
    cache = {}

    def unpack(x):
        XF = x[:T * N_FRAME].reshape(T, N_FRAME)
        xs = x[T * N_FRAME:] if not fix_shape else xs0
        return XF, xs

    def evaluate(x):
        key = x.tobytes()
        if cache.get("key") != key:
            XF, xs = unpack(x)
            cache.update(key=key, out=prob.eval(XF, xs, R0), XF=XF)
        return cache["out"], cache["XF"]

    def fun(x):
        (pred, _, _), XF = evaluate(x)
        r = (W * (pred - target)).ravel()
        return np.concatenate([r, lam * XF[:, 6:].ravel()])

    rows_f = np.arange(T * 63).reshape(T, 63, 1).repeat(N_FRAME, axis=2)
    cols_f = (np.arange(T)[:, None, None] * N_FRAME + np.arange(N_FRAME)[None, None, :]).repeat(63, axis=1)
    rows_s = np.arange(T * 63).reshape(T, 63, 1).repeat(N_SHAPE, axis=2)
    cols_s = np.broadcast_to(T * N_FRAME + np.arange(N_SHAPE), (T, 63, N_SHAPE))
    prior_rows = T * 63 + np.arange(T * N_ANGLES)
    prior_cols = (np.arange(T)[:, None] * N_FRAME + 6 + np.arange(N_ANGLES)[None, :]).ravel()
    n_res, n_var = T * 63 + T * N_ANGLES, T * N_FRAME + n_free_shape

    def jac(x):
        (_, jf, js), _ = evaluate(x)
        parts_r, parts_c, parts_v = [rows_f.ravel(), prior_rows], [cols_f.ravel(), prior_cols], \
            [(W[..., None] * jf).ravel(), np.full(T * N_ANGLES, lam)]
        if not fix_shape:
            parts_r.append(rows_s.ravel())
            parts_c.append(cols_s.ravel())
            parts_v.append((W[..., None] * js).ravel())
        return scipy.sparse.csr_matrix((np.concatenate(parts_v), (np.concatenate(parts_r), np.concatenate(parts_c))),
                                       shape=(n_res, n_var))

    x0 = np.concatenate([XF0.ravel(), [] if fix_shape else xs0])
    sol = scipy.optimize.least_squares(fun, x0, jac=jac, method="trf", tr_solver="lsmr", x_scale="jac",
                                       ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    cost0 = 0.5 * float(np.sum(fun(x0) ** 2))
    XF, xs = unpack(sol.x)
    XF = XF.copy()
    bar.update(1)

    # -- per frame, shape fixed: each frame's own convergence -----------------------------------------
    single = prob.f
    converged = np.zeros(T, dtype=bool)
    for i in tqdm(range(T), desc="polish frames", disable=not progress or T < 50, leave=False):
        Wi, ti, R0i = W[i], target[i], R0[i]

        def f_i(z):
            p, _, _ = single(z, xs, R0i)
            return np.concatenate([Wi * (np.asarray(p).ravel() - ti), lam * z[6:]])

        def j_i(z):
            _, jf, _ = single(z, xs, R0i)
            return np.vstack([Wi[:, None] * np.asarray(jf), lam * np.eye(N_FRAME)[6:]])

        s_i = scipy.optimize.least_squares(f_i, XF[i], jac=j_i, method="lm", xtol=1e-12, ftol=1e-12,
                                           gtol=1e-12, max_nfev=100 * N_FRAME)
        converged[i] = s_i.status > 0 or s_i.optimality < 1e-12
        if s_i.cost <= 0.5 * np.sum(f_i(XF[i]) ** 2):
            XF[i] = s_i.x
    bar.update(1)
    bar.close()

    # -- results -----------------------------------------------------------------------------------
    pred, _, _ = prob.eval(XF, xs, R0)
    fitted = pred.reshape(T, 21, 3)
    errors = np.linalg.norm(fitted - pos0, axis=-1)
    errors = np.where(valid, errors, np.nan)
    residual = np.nanmean(errors, axis=1)
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, :3, :3] = R0 @ _exp_so3_np(XF[:, :3])
    Tw[:, :3, 3] = XF[:, 3:6]
    angles = XF[:, 6:]
    L, pa = xs[:N_BONES], xs[N_BONES:]
    g = float(np.sum(L) / np.sum(model.template_bone_lengths))
    r_full = np.concatenate([(W * (pred - target)).ravel(), lam * angles.ravel()])
    return HandFitResult(
        bone_lengths=_ro(L), global_scale=g, bone_scale=_ro(L / (g * model.template_bone_lengths)),
        palm_angles=_ro(pa), angles=_ro(angles), T_world_wrist=_ro(Tw), keypoints=_ro(fitted),
        errors=_ro(errors), residual=_ro(residual), converged=_ro(converged),
        within_limits=_ro(np.all(model.within_limits(angles), axis=1)),
        shape_converged=bool(sol.status > 0), status=int(sol.status), message=str(sol.message),
        nfev=int(sol.nfev), cost_initial=cost0, cost_final=0.5 * float(np.sum(r_full ** 2)))
