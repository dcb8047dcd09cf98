"""Results of the keypoint mapping: frozen dataclasses with diagnostics, arrays read-only."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
)
SOLVER_CONVERGED = (0, 1, 2)
NPZ_CONSTANTS = ("joint_names", "keypoint_names", "rule", "hand", "scale")  # SequenceResult.npz_arrays


def _ro(a) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class MappingResult:
    """One mapped frame.

    ``converged`` is True when the solver met its termination test within its iteration limit AND the mean
    keypoint error is at most the problem's ``error_tolerance``; ``reason`` says which failed.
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
        for name in ("q", "q_independent", "actuators", "T_world_wrist", "keypoint_error"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _ro(v))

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
    wrist_pose: np.ndarray  # (T, 4, 4)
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
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("q", "q_independent", "actuators", "wrist_pose", "keypoint_error", "converged", "status",
                     "iterations", "cost", "seconds", "max_penetration", "self_collision", "target_shift",
                     "capture_error"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _ro(v))

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def reasons(self) -> tuple[str, ...]:
        return tuple(STATUS_NAMES[s] for s in self.status)

    def frame(self, t: int) -> MappingResult:
        return MappingResult(
            q=self.q[t], q_independent=self.q_independent[t],
            actuators=None if self.actuators is None else self.actuators[t],
            T_world_wrist=self.wrist_pose[t], keypoint_error=self.keypoint_error[t],
            keypoint_names=self.keypoint_names, converged=bool(self.converged[t]),
            reason=STATUS_NAMES[int(self.status[t])], iterations=int(self.iterations[t]),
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
            "mean_keypoint_error_mm": float(np.mean(err[ok]) * 1e3) if ok.any() else None,
            "max_keypoint_error_mm": float(np.max(err[ok]) * 1e3) if ok.any() else None,
            "ms_per_frame": float(np.median(self.seconds) * 1e3) if len(self) else None,
            "scale": self.scale,
            "failed_frames": [int(i) for i in np.flatnonzero(~self.converged)][:50],
        }
        if self.max_penetration is not None:
            pen = self.max_penetration[np.isfinite(self.max_penetration)]
            out["mean_max_penetration_mm"] = float(np.mean(np.maximum(pen, 0)) * 1e3) if pen.size else None
        if self.self_collision is not None:
            out["self_collision_rate"] = float(np.mean(self.self_collision))
        if self.target_shift is not None:
            out["mean_target_shift_mm"] = float(np.mean(self.target_shift[ok]) * 1e3) if ok.any() else None
            out["mean_capture_error_mm"] = float(np.mean(self.capture_error[ok]) * 1e3) if ok.any() else None
        out.update(self.info)
        return out

    def npz_arrays(self) -> dict:
        """What :meth:`save_npz` writes; the keys in NPZ_CONSTANTS are per sequence, every other one per frame."""
        arrays = dict(
            q=self.q, q_independent=self.q_independent, wrist_pose=self.wrist_pose,
            keypoint_error=self.keypoint_error, converged=self.converged, status=self.status,
            iterations=self.iterations, seconds=self.seconds, joint_names=np.array(self.joint_names),
            keypoint_names=np.array(self.keypoint_names), rule=np.array(self.rule), hand=np.array(self.hand),
            scale=np.array(self.scale),
        )
        if self.actuators is not None:
            arrays["actuators"] = self.actuators
        if self.max_penetration is not None:
            arrays["max_penetration"] = self.max_penetration
        if self.target_shift is not None:
            arrays["target_shift"] = self.target_shift
            arrays["capture_error"] = self.capture_error
        return arrays

    def save_npz(self, path) -> None:
        """Write :meth:`npz_arrays` to exactly ``path``, atomically (hands.fileio: the old file survives a fault)."""
        from hands.fileio import save_npz

        save_npz(path, self.npz_arrays())
