"""Calibration of M and b from paired data by ridge least squares that keeps the block structure.

Pairs (θ_H,t, q_t) come from the user or from self-calibration: the rule-C keypoint mapping run on human
frames gives q_t, K2J on the same frames gives θ_H,t. Each row i of M (an independent robot joint) is fitted on
its own structural inputs S_i (the prior's pattern, or the whole human finger with ``structure="block"``):

    min_{m_i, b_i}  (1/T) Σ_t (q_t,i − m_iᵀ θ_t,S_i − b_i)²  +  λ ‖m_i − m_i⁰‖²

m_i⁰ the prior's (default) coefficients. The intercept b_i is not penalised: with centred data
(θ̄, q̄ the means) the solution is (XᵀX/T + λ I) m_i = Xᵀ y/T + λ m_i⁰, b_i = q̄_i − θ̄ᵀ m_i.
λ (rad²) weighs a coefficient's departure from the prior against the mean squared residual: with the default
λ = 1e-2 a change of 0.1 in a coefficient costs as much as a 0.57° RMS residual. Blocked 5-fold cross-validation
on the MediaPipe sequence is flat (within 0.1°) from λ = 1e-4 to 1e-2 for every built-in hand; 1e-2 is the
strongest weight in that flat region (the sweep is in bench/RESULTS.md).

Singular data (an input angle with standard deviation below 1e-3 rad over the training frames, or inputs of a
row whose correlation matrix is singular): by default a :class:`SingularCalibrationError` naming the angles;
with ``on_singular="regularise"`` a :class:`CalibrationWarning` and those directions stay at the prior (the ridge
term alone decides them).
"""
from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hands.arrays import freeze_arrays
from hands.errors import UnknownNameError
from hands.human.k2j import k2j

from .errors import CalibrationError, CalibrationWarning, MappingShapeError, SingularCalibrationError
from .evaluate import AngleError, angle_prediction_error, keypoint_errors
from .linear import LinearMap, check_angles
from .matrix import ANGLE_NAMES, JointMapping, angle_finger, load_mapping

STRUCTURES = ("pattern", "block")
ON_SINGULAR = ("raise", "regularise")
DEFAULT_LAMBDA = 1e-2  # rad²
MIN_ANGLE_STD = 1e-3  # rad: an input varying less than this over the frames cannot be fitted
MIN_CORRELATION_EIG = 1e-6  # smallest eigenvalue of a row's input correlation matrix
DEFAULT_HOLDOUT_EVERY = 5


# ---------------------------------------------------------------------------------------------- pairs
@dataclass(frozen=True)
class CalibrationPairs:
    """Paired human angles and robot joints, with where each frame came from; arrays read-only.

    ``usable`` marks the frames a fit may use: finite keypoints, and (self-calibration) a keypoint mapping
    whose solver met its termination test. A large keypoint error alone does not disqualify a frame: it is
    the morphology's mismatch, and the rule-C q is still what the keypoint mapping delivers.
    """

    joint_names: tuple[str, ...]  # the hand's independent joints
    theta: np.ndarray  # (T, 21) rad (NaN on unusable frames)
    q_independent: np.ndarray  # (T, m) rad
    usable: np.ndarray  # (T,) bool
    sequence: np.ndarray  # (T,) int: index into sources
    frame: np.ndarray  # (T,) int: frame within its sequence
    sources: tuple[str, ...] = ()
    keypoints: np.ndarray | None = None  # (T, 21, 3) m, self-calibration only
    scale: np.ndarray | None = None  # (T,) the keypoint mapping's scale of the frame's sequence
    rule_keypoint_error: np.ndarray | None = None  # (T, K) m, the keypoint mapping's error
    rule: str = ""
    seconds: float = 0.0  # time spent making the pairs (keypoint mapping + K2J)

    def __post_init__(self) -> None:
        freeze_arrays(self, ("theta", "q_independent", "usable", "sequence", "frame", "keypoints", "scale",
                             "rule_keypoint_error"))

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    @classmethod
    def from_arrays(cls, hand, theta, q, source: str = "pairs") -> "CalibrationPairs":
        """User pairs: θ (T, 21) rad and q (T, m) independent joints or (T, n) all joints (then reduced)."""
        th = check_angles(theta)
        q = np.asarray(q, float)
        T = th.shape[0]
        if q.ndim == 1:
            q = q[None]
        if q.shape[0] != T:
            raise CalibrationError(f"{T} human angle frames but {q.shape[0]} robot joint frames: pairs must match")
        if q.shape[1] == hand.n_independent:
            q_ind = q
        elif q.shape[1] == hand.n_joints:
            # read the independent joints directly: a violated relation then shows at the coupled joint itself
            q_ind = q[:, list(hand.coupling.independent_index)]
            worst = np.abs(q - hand.coupling.expand(q_ind)).max(axis=0)
            if worst.max() > 1e-6:
                j = int(np.argmax(worst))
                raise CalibrationError(
                    f"the robot joint vectors violate the coupling of {hand.name!r} by up to {worst[j]:.3g} rad at "
                    f"joint {hand.joint_names[j]!r}: give the independent joints "
                    f"({', '.join(hand.independent_names)}) or joint vectors that satisfy the coupling"
                )
        else:
            raise MappingShapeError(
                f"robot joints must be (T, {hand.n_independent}) independent joints "
                f"({', '.join(hand.independent_names)}) or (T, {hand.n_joints}) all joints, got {q.shape}"
            )
        if not np.all(np.isfinite(q_ind)):
            raise MappingShapeError("robot joint angles contain NaN or inf")
        return cls(tuple(hand.independent_names), th, q_ind, np.ones(T, bool), np.zeros(T, int), np.arange(T),
                   (source,))


def self_calibration_pairs(hand, sequences, *, names: Sequence[str] | None = None, rule="C", scale="auto",
                           retargeter=None) -> CalibrationPairs:
    """Pairs from human keypoint sequences (each (T, 21, 3) m, any frame): rule-C keypoint mapping + K2J.

    Each sequence gets its own scale (``scale``: a number, "auto" or "optimise", as the keypoint mapping).
    """
    from ..mapping import Retargeter  # deferred: trimesh, coal, scipy
    from ..mapping.result import SOLVER_CONVERGED, STATUS_NAMES  # deferred: trimesh, coal, scipy

    tic = time.perf_counter()
    rt = retargeter or Retargeter(hand, rule, wrist="fixed", scale=scale)
    seqs = [np.asarray(s, float) for s in sequences]
    names = tuple(names) if names is not None else tuple(f"sequence{i}" for i in range(len(seqs)))
    if len(names) != len(seqs):
        raise CalibrationError(f"{len(seqs)} sequences but {len(names)} names")
    if not seqs:
        raise CalibrationError("self-calibration needs at least one keypoint sequence")
    accepted = set(SOLVER_CONVERGED) | {STATUS_NAMES.index(s) for s in ("error_above_tolerance",
                                                                         "keypoint_above_limit")}
    parts = []
    for i, k in enumerate(seqs):
        k = rt.check_keypoints(k)
        res = rt.map_sequence(k)
        finite = np.isfinite(k).all(axis=(1, 2))
        th = np.full((len(k), len(ANGLE_NAMES)), np.nan)
        if finite.any():
            th[finite] = k2j(k[finite]).angles
        usable = finite & np.isin(res.status, list(accepted)) & np.isfinite(res.q_independent).all(axis=1)
        parts.append((th, np.asarray(res.q_independent), usable, np.full(len(k), i), np.arange(len(k)), k,
                      np.full(len(k), res.scale), np.asarray(res.keypoint_error)))
    cat = [np.concatenate([p[j] for p in parts]) for j in range(8)]
    return CalibrationPairs(tuple(hand.independent_names), cat[0], cat[1], cat[2], cat[3].astype(int),
                            cat[4].astype(int), names, cat[5], cat[6], cat[7], rt.rule.name,
                            time.perf_counter() - tic)


def holdout_mask(n: int, every: int = DEFAULT_HOLDOUT_EVERY) -> np.ndarray:
    """Held-out frames: every ``every``-th frame (t % every == every − 1); 0 holds out nothing."""
    if every < 0 or every == 1:
        raise CalibrationError(f"holdout_every must be 0 (no held-out frames) or >= 2, got {every}")
    t = np.arange(n)
    return (t % every == every - 1) if every else np.zeros(n, bool)


# ---------------------------------------------------------------------------------------------- the fit
def structure_pattern(prior: JointMapping, structure: str) -> np.ndarray:
    """(m, 21) bool: the entries a fit may use. "pattern": the prior's; "block": every angle of each human
    finger a row already reads (dense fingerwise blocks)."""
    if structure not in STRUCTURES:
        raise UnknownNameError("structure", structure, STRUCTURES)
    P = np.array(prior.pattern, bool)
    if structure == "block":
        fingers = np.array([angle_finger(a) for a in ANGLE_NAMES])
        for i in range(P.shape[0]):
            for f in set(fingers[P[i]]):
                P[i, fingers == f] = True
    return P


def _singular_inputs(X: np.ndarray, P: np.ndarray, joint_names) -> tuple[list[str], list[str]]:
    """(messages, angle names) for constant inputs and collinear input sets of the rows."""
    std = X.std(axis=0)
    used = P.any(axis=0)
    const = [k for k in np.flatnonzero(used) if std[k] < MIN_ANGLE_STD]
    msgs, names = [], []
    for k in const:
        rows = [joint_names[i] for i in np.flatnonzero(P[:, k])]
        msgs.append(f"{ANGLE_NAMES[k]} is constant over the frames (std {np.rad2deg(std[k]):.3g}°; read by "
                    f"{', '.join(rows)})")
        names.append(ANGLE_NAMES[k])
    Xs = (X - X.mean(axis=0)) / np.where(std > 0, std, 1.0)
    seen = set()
    for i in range(P.shape[0]):
        cols = [k for k in np.flatnonzero(P[i]) if k not in const]
        if len(cols) < 2:
            continue
        C = Xs[:, cols].T @ Xs[:, cols] / len(X)
        w, V = np.linalg.eigh(C)
        if w[0] < MIN_CORRELATION_EIG:
            involved = tuple(ANGLE_NAMES[cols[j]] for j in np.flatnonzero(np.abs(V[:, 0]) > 0.1))
            if involved not in seen:
                seen.add(involved)
                msgs.append(f"{', '.join(involved)} are collinear over the frames (read together by "
                            f"{joint_names[i]}; smallest correlation eigenvalue {w[0]:.2g})")
                names.extend(a for a in involved if a not in names)
    return msgs, names


def fit_mapping(hand, theta, q_independent, *, prior: JointMapping | str | None = None, structure: str = "pattern",
                lam: float = DEFAULT_LAMBDA, on_singular: str = "raise", calibration: dict | None = None
                ) -> JointMapping:
    """The ridge fit of the module docstring on (θ (T, 21), q_independent (T, m)); returns a JointMapping."""
    if on_singular not in ON_SINGULAR:
        raise UnknownNameError("on_singular mode", on_singular, ON_SINGULAR)
    if not (np.isfinite(lam) and lam >= 0):
        raise CalibrationError(f"the ridge weight λ must be >= 0, got {lam}")
    prior = load_mapping(prior, hand)
    X = check_angles(theta)
    Y = np.asarray(q_independent, float)
    m = hand.n_independent
    if Y.shape != (X.shape[0], m):
        raise MappingShapeError(f"q_independent must be ({X.shape[0]}, {m}) to pair with θ, got {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise MappingShapeError("q_independent contains NaN or inf")
    P = structure_pattern(prior, structure)
    T = X.shape[0]
    need = int(P.sum(axis=1).max()) + 1
    if T < need:
        raise CalibrationError(f"{T} calibration frames cannot fit rows with {need - 1} inputs and a bias; give at "
                               f"least {need} frames")
    msgs, names = _singular_inputs(X, P, hand.independent_names)
    if msgs:
        if on_singular == "raise" or lam == 0:
            why = ("λ = 0 cannot regularise it; " if on_singular == "regularise" else "")
            raise SingularCalibrationError(
                "singular calibration data: " + "; ".join(msgs) + f". {why}Vary these angles in the data, or "
                "use on_singular='regularise' (λ > 0) to keep them at the prior", tuple(names))
        warnings.warn("calibration: " + "; ".join(msgs) + "; these directions stay at the prior (regularised by "
                      f"λ = {lam:g})", CalibrationWarning, stacklevel=2)
    x_mean, y_mean = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - x_mean, Y - y_mean
    M = np.zeros((m, len(ANGLE_NAMES)))
    for i in range(m):
        cols = np.flatnonzero(P[i])
        if cols.size:
            Xi = Xc[:, cols]
            G = Xi.T @ Xi / T + lam * np.eye(cols.size)
            rhs = Xi.T @ Yc[:, i] / T + lam * prior.M[i, cols]
            M[i, cols] = np.linalg.solve(G, rhs)
    b = y_mean - M @ x_mean
    return JointMapping(prior.hand, tuple(hand.independent_names), M, b, P, notes=(
        f"Calibrated by ridge least squares (λ = {lam:g}, structure {structure!r}) towards "
        f"{prior.source.name if prior.source else 'the prior'}."), calibration=calibration or {})


# ---------------------------------------------------------------------------------------------- calibrate
@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated mapping and how well it predicts: train and held-out angle errors (and the prior's)."""

    mapping: JointMapping
    prior: JointMapping
    train_error: AngleError
    holdout_error: AngleError | None
    prior_holdout_error: AngleError | None
    n_train: int
    n_holdout: int
    n_unusable: int
    lam: float
    structure: str
    holdout_every: int
    train_clip_fraction: float
    holdout_clip_fraction: float | None
    holdout_keypoint_error_mm: float | None = None  # linear map, mean over held-out frames and keypoints
    rule_holdout_keypoint_error_mm: float | None = None  # keypoint mapping on the same frames
    info: dict = field(default_factory=dict)

    def summary(self) -> dict:
        out = {
            "hand": self.mapping.hand, "structure": self.structure, "lambda": self.lam,
            "frames_train": self.n_train, "frames_holdout": self.n_holdout, "frames_unusable": self.n_unusable,
            "holdout_every": self.holdout_every,
            "train_angle_error_deg": self.train_error.overall_deg,
            "holdout_angle_error_deg": None if self.holdout_error is None else self.holdout_error.overall_deg,
            "prior_holdout_angle_error_deg": (None if self.prior_holdout_error is None
                                              else self.prior_holdout_error.overall_deg),
            "train_clip_fraction": self.train_clip_fraction, "holdout_clip_fraction": self.holdout_clip_fraction,
            "holdout_keypoint_error_mm": self.holdout_keypoint_error_mm,
            "rule_holdout_keypoint_error_mm": self.rule_holdout_keypoint_error_mm,
        }
        if self.holdout_error is not None:
            out["holdout_per_joint_deg"] = self.holdout_error.as_dict()["per_joint_deg"]
        out.update(self.info)
        return out


def linear_keypoint_errors(retargeter, lmap: LinearMap, pairs: CalibrationPairs, mask: np.ndarray) -> np.ndarray:
    """(k, K) m: keypoint errors of the linear map on the masked frames of self-calibration pairs."""
    if pairs.keypoints is None or pairs.scale is None:
        raise CalibrationError("keypoint errors need self-calibration pairs (keypoints and scales)")
    idx = np.flatnonzero(mask)
    out = np.full((idx.size, len(retargeter.problem.correspondences)), np.nan)
    q = lmap.map_angles(pairs.theta[idx]).q_independent
    for s in np.unique(pairs.scale[idx]):
        sel = pairs.scale[idx] == s
        out[sel] = keypoint_errors(retargeter, q[sel], pairs.keypoints[idx[sel]], float(s))
    return out


def calibrate(hand, pairs: CalibrationPairs, *, prior=None, structure: str = "pattern", lam: float = DEFAULT_LAMBDA,
              holdout_every: int = DEFAULT_HOLDOUT_EVERY, on_singular: str = "raise", retargeter=None
              ) -> CalibrationResult:
    """Fit M on the usable frames not held out; measure the angle prediction error (clipped map) on both.

    With ``retargeter`` (the fixed-wrist keypoint mapping that made self-calibration pairs) the held-out keypoint
    error of the linear map is measured too, with the keypoint mapping's own definition.
    """
    prior_map = load_mapping(prior, hand)
    usable = np.asarray(pairs.usable, bool)
    # held-out frames are chosen per sequence, so every sequence contributes to both sides
    hold = np.zeros(len(pairs), bool)
    for s in np.unique(pairs.sequence):
        sel = np.flatnonzero(pairs.sequence == s)
        hold[sel] = holdout_mask(sel.size, holdout_every)
    train, test = usable & ~hold, usable & hold
    if not train.any():
        raise CalibrationError(f"no usable calibration frame ({int((~usable).sum())} of {len(pairs)} unusable: "
                               "non-finite keypoints or keypoint mapping failed)")
    mapping = fit_mapping(hand, pairs.theta[train], pairs.q_independent[train], prior=prior_map,
                          structure=structure, lam=lam, on_singular=on_singular)
    lmap, lprior = LinearMap(hand, mapping), LinearMap(hand, prior_map)
    names = tuple(hand.independent_names)
    tr = lmap.map_angles(pairs.theta[train])
    train_err = angle_prediction_error(tr.q_independent, pairs.q_independent[train], names)
    hold_err = prior_err = None
    hold_clip = kp_lin = kp_rule = None
    if test.any():
        te = lmap.map_angles(pairs.theta[test])
        hold_err = angle_prediction_error(te.q_independent, pairs.q_independent[test], names)
        prior_err = angle_prediction_error(lprior.map_angles(pairs.theta[test]).q_independent,
                                           pairs.q_independent[test], names)
        hold_clip = te.clip_fraction
        if retargeter is not None and pairs.keypoints is not None:
            kp_lin = float(np.nanmean(linear_keypoint_errors(retargeter, lmap, pairs, test)) * 1e3)
            kp_rule = float(np.nanmean(pairs.rule_keypoint_error[test]) * 1e3)
    meta = {
        "method": "ridge least squares towards the prior, intercept unpenalised",
        "lambda": float(lam), "structure": structure,
        "prior": str(prior_map.source.name) if prior_map.source else "given",
        "rule": pairs.rule or "user pairs", "sources": list(pairs.sources),
        "frames_train": int(train.sum()), "frames_holdout": int(test.sum()), "frames_unusable": int((~usable).sum()),
        "holdout_every": int(holdout_every), "train_angle_error_deg": train_err.overall_deg,
    }
    if hold_err is not None:
        meta["holdout_angle_error_deg"] = hold_err.overall_deg
        meta["prior_holdout_angle_error_deg"] = prior_err.overall_deg
        meta["holdout_per_joint_deg"] = hold_err.as_dict()["per_joint_deg"]
    mapping = mapping.replace(calibration=meta)
    return CalibrationResult(mapping, prior_map, train_err, hold_err, prior_err, int(train.sum()), int(test.sum()),
                             int((~usable).sum()), float(lam), structure, int(holdout_every), tr.clip_fraction,
                             hold_clip, kp_lin, kp_rule)
