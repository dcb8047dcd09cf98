"""Results of the keypoint mapping: frozen dataclasses with diagnostics, arrays read-only."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hands.arrays import freeze_arrays, read_only
from hands.fileio import save_npz

# Status codes shared by every solver (the C++ LM kernel returns the same integers).
STATUS_NAMES: tuple[str, ...] = (
    "converged_gradient",
    "converged_cost",
    "converged_step",
    "max_iterations",
    "nonfinite_residual",
    "no_descent_step",
    "skipped_nonfinite_input",
    "solver_failed",
    "error_above_tolerance",
    "keypoint_above_limit",
)
SOLVER_CONVERGED = (0, 1, 2)
# .npz keys renamed to the T_a_b convention (new: old). Writers write both and readers accept either for one
# release, so files of 0.1 still load and 0.1 readers still find their keys.
NPZ_KEY_ALIASES = {"T_world_wrist": "wrist_pose", "T_world_wrist_mapped": "wrist_pose_mapped",
                   "T_world_wrist_settled": "settled_wrist_pose", "T_world_object_settled": "settled_object_pose"}


def with_npz_aliases(arrays: dict) -> dict:
    """``arrays`` (new keys) plus each renamed key under its old name too: what a writer saves."""
    return {**arrays, **{old: arrays[new] for new, old in NPZ_KEY_ALIASES.items() if new in arrays}}


def resolve_npz_aliases(arrays) -> dict:
    """The arrays of a file written with either names, under the new names only."""
    out = dict(arrays)
    for new, old in NPZ_KEY_ALIASES.items():
        value = out.pop(old, None)
        if new not in out and value is not None:
            out[new] = value
    return out


# SequenceResult.npz_arrays' per-frame arrays that only some mappings make (an object, contact targets, ...)
NPZ_OPTIONAL = ("converged_mean_only", "targets", "human_keypoints", "actuators", "max_penetration", "target_shift",
                "capture_error")
NPZ_CONSTANTS = ("joint_names", "keypoint_names", "rule", "hand", "scale", "side", "status_names")  # SequenceResult.npz_arrays
# A solved frame counts as converged when its mean keypoint error is at most the problem's error_tolerance
# (20 mm) AND no keypoint of the rule is more than KEYPOINT_LIMIT (40 mm) off: a mean alone lets one keypoint be 70 mm
# off in a "converged" frame.
KEYPOINT_LIMIT = 0.04  # m: twice the mean tolerance


@dataclass(frozen=True)
class Convergence:
    """Per-frame verdicts of one sequence (arrays (T,), read-only): ``converged`` (solver test, mean error and
    per-keypoint limit), ``converged_mean_only`` (the old figure: solver test and mean error), ``status`` (a
    STATUS_NAMES index: the solver's, else ``error_above_tolerance`` or ``keypoint_above_limit``)."""

    converged: np.ndarray
    converged_mean_only: np.ndarray
    status: np.ndarray


def classify_frames(solver_status, keypoint_error, finite, mean_tolerance: float,
                    keypoint_limit: float = KEYPOINT_LIMIT) -> Convergence:
    """The convergence verdict of each frame from the solver status (T,), keypoint errors (T,K) m and finite-input
    mask (T,). A frame the solver did not finish keeps the solver's reason; a finished one above the mean
    tolerance is ``error_above_tolerance``, else one with a keypoint beyond ``keypoint_limit`` is
    ``keypoint_above_limit``."""
    if not (np.isfinite(keypoint_limit) and keypoint_limit > 0):
        raise ValueError(f"keypoint_limit must be > 0 (m), got {keypoint_limit}")
    status = np.asarray(solver_status, np.int32).copy()
    err = np.asarray(keypoint_error, float)
    solver_ok = np.isin(status, SOLVER_CONVERGED)
    with np.errstate(invalid="ignore"):  # NaN rows: False
        within_mean = np.mean(err, axis=1) <= mean_tolerance
        within_each = np.all(err <= keypoint_limit, axis=1)
    finite = np.asarray(finite, bool)
    mean_only = solver_ok & within_mean & finite
    converged = mean_only & within_each
    status[solver_ok & ~within_mean] = STATUS_NAMES.index("error_above_tolerance")
    status[solver_ok & within_mean & ~within_each] = STATUS_NAMES.index("keypoint_above_limit")
    return Convergence(read_only(converged, None), read_only(mean_only, None), read_only(status, None))


def frame_reason(status: int, keypoint_error, keypoint_names, mean_tolerance: float | None,
                 keypoint_limit: float | None) -> str:
    """One frame's reason in words: the status name, with the error that failed for the error verdicts."""
    name = STATUS_NAMES[int(status)]
    err = np.asarray(keypoint_error, float)
    if name == "error_above_tolerance" and mean_tolerance is not None:
        return f"{name}: mean keypoint error {np.mean(err) * 1e3:.1f} mm > {mean_tolerance * 1e3:.0f} mm"
    if name == "keypoint_above_limit" and keypoint_limit is not None:
        worst = int(np.nanargmax(err))
        n = int(np.sum(err > keypoint_limit))
        return (f"{name}: {keypoint_names[worst]} {err[worst] * 1e3:.1f} mm off > {keypoint_limit * 1e3:.0f} mm"
                + (f" ({n} keypoints beyond)" if n > 1 else ""))
    return name


@dataclass(frozen=True)
class MappingResult:
    """One mapped frame.

    ``converged`` is True when the solver met its termination test within its iteration limit AND the mean
    keypoint error is at most the problem's ``error_tolerance`` AND no keypoint is more than the keypoint limit
    off (:data:`KEYPOINT_LIMIT` unless the retargeter was given another); ``reason`` says which failed, with
    the numbers.
    """

    q: np.ndarray  # (n_joints,) all joints, hand.joint_names order
    q_independent: np.ndarray  # (n_independent,)
    actuators: np.ndarray | None  # (n_actuators,) where the description defines actuators
    T_world_wrist: np.ndarray  # (4,4) pose of the hand model's root link
    keypoint_error: np.ndarray  # (K,) m, per correspondence, against the (scaled) human targets
    keypoint_names: tuple[str, ...]
    converged: bool
    reason: str
    iterations: int
    cost: float
    seconds: float
    max_penetration: float | None = None  # m, when an object is given (> 0 = into the object)

    def __post_init__(self) -> None:
        freeze_arrays(self, ("q", "q_independent", "actuators", "T_world_wrist", "keypoint_error"))

    @property
    def mean_keypoint_error(self) -> float:
        return float(np.mean(self.keypoint_error))


@dataclass(frozen=True)
class SequenceResult:
    """A mapped sequence of T frames; failed frames keep their own (unconverged or NaN) values, never a copy."""

    hand: str
    rule: str
    joint_names: tuple[str, ...]
    keypoint_names: tuple[str, ...]
    q: np.ndarray  # (T, n)
    q_independent: np.ndarray  # (T, m)
    actuators: np.ndarray | None  # (T, a)
    T_world_wrist: np.ndarray  # (T, 4, 4)
    keypoint_error: np.ndarray  # (T, K) m
    converged: np.ndarray  # (T,) bool
    status: np.ndarray  # (T,) int, index into STATUS_NAMES
    iterations: np.ndarray  # (T,)
    cost: np.ndarray  # (T,)
    seconds: np.ndarray  # (T,) per-frame wall time of all per-frame work
    scale: float
    max_penetration: np.ndarray | None = None  # (T,) m
    self_collision: np.ndarray | None = None  # (T,) bool
    # With an object and contact targets (retarget.mapping.contact): how far each target was moved out of the
    # object (T, K) m, and the robot keypoints' distance to the uncorrected (captured, scaled) targets (T, K) m.
    # ``keypoint_error`` is against the corrected targets, the ones the mapping aimed at.
    target_shift: np.ndarray | None = None
    capture_error: np.ndarray | None = None
    # (T,) the old verdict (solver test and mean error only), reported beside the new one
    converged_mean_only: np.ndarray | None = None
    targets: np.ndarray | None = None  # (T, K, 3) m: the points each frame aimed at (scaled, side-mirrored)
    human_keypoints: np.ndarray | None = None  # (T, 21, 3) m: all human keypoints, scaled and side-mirrored
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        freeze_arrays(self, ("q", "q_independent", "actuators", "T_world_wrist", "keypoint_error", "converged", "status",
                             "iterations", "cost", "seconds", "max_penetration", "self_collision", "target_shift",
                             "capture_error", "converged_mean_only", "targets", "human_keypoints"))

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def reasons(self) -> tuple[str, ...]:
        """Every frame's status name (STATUS_NAMES), in frame order."""
        return tuple(STATUS_NAMES[s] for s in self.status)

    def frame_reasons(self) -> tuple[str, ...]:
        """Every frame's reason in words (the status, and for the error verdicts the error and limit that failed)."""
        mt, kl = self._tolerances()
        return tuple(frame_reason(s, e, self.keypoint_names, mt, kl) for s, e in zip(self.status, self.keypoint_error))

    def _tolerances(self) -> tuple[float | None, float | None]:
        mt, kl = self.info.get("error_tolerance_mm"), self.info.get("keypoint_limit_mm")
        return (None if mt is None else mt * 1e-3), (None if kl is None else kl * 1e-3)

    def frame(self, t: int) -> MappingResult:
        return MappingResult(
            q=self.q[t], q_independent=self.q_independent[t],
            actuators=None if self.actuators is None else self.actuators[t],
            T_world_wrist=self.T_world_wrist[t], keypoint_error=self.keypoint_error[t],
            keypoint_names=self.keypoint_names, converged=bool(self.converged[t]),
            reason=frame_reason(self.status[t], self.keypoint_error[t], self.keypoint_names, *self._tolerances()),
            iterations=int(self.iterations[t]),
            cost=float(self.cost[t]), seconds=float(self.seconds[t]),
            max_penetration=None if self.max_penetration is None else float(self.max_penetration[t]),
        )

    def summary(self) -> dict:
        """The numbers `retarget map --json` prints."""
        err = self.keypoint_error
        ok = np.isfinite(err).all(axis=1)
        out = {
            "hand": self.hand,
            "rule": self.rule,
            "frames": len(self),
            "converged_fraction": float(np.mean(self.converged)) if len(self) else 0.0,
            "converged_frames": int(np.sum(self.converged)),
            "mean_keypoint_error_mm": float(np.mean(err[ok]) * 1e3) if ok.any() else None,
            "max_keypoint_error_mm": float(np.max(err[ok]) * 1e3) if ok.any() else None,
            "ms_per_frame": float(np.median(self.seconds) * 1e3) if len(self) else None,
            "scale": self.scale,
            # every failed frame (no cut) and how many failed for each reason
            "failed_frames": [int(i) for i in np.flatnonzero(~self.converged)],
            "failure_reasons": {STATUS_NAMES[s]: int(n) for s, n in
                                zip(*np.unique(self.status[~self.converged], return_counts=True))},
        }
        if self.converged_mean_only is not None:
            out["converged_fraction_mean_only"] = float(np.mean(self.converged_mean_only)) if len(self) else 0.0
        if self.max_penetration is not None:
            pen = self.max_penetration[np.isfinite(self.max_penetration)]
            out["mean_max_penetration_mm"] = float(np.mean(np.maximum(pen, 0)) * 1e3) if pen.size else None
        if self.self_collision is not None:
            out["self_collision_rate"] = float(np.mean(self.self_collision))
        if self.target_shift is not None and self.capture_error is not None:  # set together
            out["mean_target_shift_mm"] = float(np.mean(self.target_shift[ok]) * 1e3) if ok.any() else None
            out["mean_capture_error_mm"] = float(np.mean(self.capture_error[ok]) * 1e3) if ok.any() else None
        out.update(self.info)
        return out

    def npz_arrays(self) -> dict:
        """What :meth:`save_npz` writes; the keys in NPZ_CONSTANTS are per sequence, every other one per frame
        (``T_world_wrist`` also as ``wrist_pose``, :data:`NPZ_KEY_ALIASES`)."""
        arrays: dict[str, Any] = dict(
            q=self.q, q_independent=self.q_independent, T_world_wrist=self.T_world_wrist,
            keypoint_error=self.keypoint_error, converged=self.converged, status=self.status,
            iterations=self.iterations, seconds=self.seconds, joint_names=np.array(self.joint_names),
            keypoint_names=np.array(self.keypoint_names), rule=np.array(self.rule), hand=np.array(self.hand),
            scale=np.array(self.scale), status_names=np.array(STATUS_NAMES), reasons=np.array(self.frame_reasons()),
        )
        for name in NPZ_OPTIONAL:
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        side = self.info.get("side")
        if side is not None:
            arrays["side"] = np.array(side)
        return with_npz_aliases(arrays)

    def save_npz(self, path) -> None:
        """Write :meth:`npz_arrays` to exactly ``path``, atomically (hands.fileio: the old file survives a fault)."""
        save_npz(path, self.npz_arrays())
