"""Validate many frames of a grasp sequence: a process pool (one hand and object per worker) and a progress bar.

Workers are started with the "spawn" method (Pinocchio, Coal, libigl and MuJoCo hold native state that is not
safe to fork), load the hand and the object once, and return each frame's :meth:`GraspReport.to_dict`.
"""
from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hands.fileio import read_npz
from hands.robot import load_hand
from transfer.objects import load_object

from ..mapping.result import resolve_npz_aliases
from .errors import ValidationInputError
from .report import validate_grasp


@dataclass(frozen=True)
class HandSpec:
    """How to load a hand in a worker: a registered name or a URDF/MJCF/TOML path for ``load_hand``."""

    name_or_path: str
    model: str | None = None
    vendor_dir: str | None = None

    def load(self):
        return load_hand(self.name_or_path, model=self.model, vendor_dir=self.vendor_dir)


@dataclass(frozen=True)
class ObjectSpec:
    path: str
    units: str = "m"

    def load(self):
        return load_object(self.path, units=self.units)


@dataclass(frozen=True)
class FrameTask:
    frame: int
    q: np.ndarray
    T_world_wrist: np.ndarray
    T_world_object: np.ndarray | None
    options: dict = field(default_factory=dict)


_WORKER: dict = {}


def mp_current_is_child() -> bool:
    import multiprocessing as mp  # deferred: multiprocessing

    return mp.parent_process() is not None


def _init_worker(hand_spec: HandSpec, object_spec: ObjectSpec) -> None:
    if mp_current_is_child():  # Ctrl-C is the parent's to handle: workers stop with the pool, no tracebacks
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    _WORKER["hand"] = hand_spec.load()
    _WORKER["object"] = object_spec.load()


def _validate_one(task: FrameTask) -> dict:
    try:
        rep = validate_grasp(_WORKER["hand"], task.q, task.T_world_wrist, _WORKER["object"], task.T_world_object,
                             frame=task.frame, **task.options)
        return rep.to_dict()
    except Exception as exc:  # one bad frame must not lose the others: its error is its result
        return {"frame": task.frame, "error": f"{type(exc).__name__}: {exc}"}


def validate_frames(
    hand_spec: HandSpec,
    object_spec: ObjectSpec,
    q: np.ndarray,
    T_world_wrist: np.ndarray,
    T_world_object: np.ndarray | None = None,
    frames=None,
    *,
    workers: int = 1,
    progress: bool = True,
    **options,
) -> list[dict]:
    """Reports (dicts, frame order) of ``frames`` (default all) of q (T,n) and T_world_wrist (T,4,4).

    ``T_world_object``: None (object frame = world), one (4,4) pose, or (≥T, 4, 4) per frame. ``options`` go to
    :func:`validate_grasp` (``options=`` ValidationOptions, ``mujoco=``, ``gravity_dir=``). ``workers`` > 1 uses a process pool.
    """
    from tqdm import tqdm  # deferred: tqdm

    q = np.asarray(q, dtype=float)
    T_world_wrist = np.asarray(T_world_wrist, dtype=float)
    if q.ndim != 2 or T_world_wrist.shape != (len(q), 4, 4):
        raise ValidationInputError(
            f"q must be (T, n) and T_world_wrist (T, 4, 4) with the same T, got {q.shape} and {T_world_wrist.shape}"
        )
    frames = list(range(len(q))) if frames is None else [int(f) for f in frames]
    bad = [f for f in frames if not 0 <= f < len(q)]
    if bad:
        raise ValidationInputError(f"frames {bad[:10]} out of range: valid frames 0..{len(q) - 1}")
    if T_world_object is not None:
        T_world_object = np.asarray(T_world_object, dtype=float)
        if T_world_object.shape == (4, 4):
            T_world_object = T_world_object[None]
        if len(T_world_object) not in (1,) and len(T_world_object) < len(q):
            raise ValidationInputError(
                f"{len(T_world_object)} object poses for {len(q)} grasp frames: give one pose or one per frame"
            )
    if workers < 1:
        raise ValidationInputError(f"workers must be >= 1, got {workers}")

    def pose(f):
        if T_world_object is None:
            return None
        return T_world_object[0] if len(T_world_object) == 1 else T_world_object[f]

    tasks = [FrameTask(f, q[f], T_world_wrist[f], pose(f), dict(options)) for f in frames]
    results: dict[int, dict] = {}
    bar = tqdm(total=len(tasks), desc="validate", unit="grasp", disable=not progress)
    if workers == 1:
        _init_worker(hand_spec, object_spec)
        for t in tasks:
            results[t.frame] = _validate_one(t)
            bar.update()
    else:
        import multiprocessing as mp  # deferred: multiprocessing

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                 initargs=(hand_spec, object_spec)) as pool:
            futs = {pool.submit(_validate_one, t): t.frame for t in tasks}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                bar.update()
    bar.close()
    return [results[f] for f in frames]


def summarize(reports: list[dict]) -> dict:
    """Rates over a batch: force closure, self-collision, pass; mean max penetration; errors."""
    ok = [r for r in reports if "error" not in r]
    if not ok:
        return {"frames": len(reports), "errors": len(reports)}
    return {
        "frames": len(reports),
        "errors": len(reports) - len(ok),
        "force_closure_rate": float(np.mean([r["force_closure"] for r in ok])),
        "self_collision_rate": float(np.mean([r["self_collision"] for r in ok])),
        "passed_rate": float(np.mean([r["passed"] for r in ok])),
        "mean_max_penetration_mm": float(np.mean([r["max_penetration_mm"] for r in ok])),
        "mean_penetration_volume_cm3": float(np.mean([r["penetration_volume_cm3"] for r in ok])),
    }


def load_grasp_file(path) -> dict:
    """The arrays of a ``retarget map --out`` file: q (T,n), T_world_wrist (T,4,4) (``wrist_pose`` in 0.1 files)
    and the optional fields.

    ``finite`` (T,) is added: False for frames whose q or T_world_wrist hold NaN/inf (failed mappings), which are
    refused per frame by the caller, not for the whole file."""
    path = Path(path)
    out = resolve_npz_aliases(read_npz(path, error=ValidationInputError, what="grasp file"))
    missing = [k for k in ("q", "T_world_wrist") if k not in out]
    if missing:
        raise ValidationInputError(
            f"{path}: missing {', '.join(missing)} (a `retarget map --out` file has q (T,n), T_world_wrist "
            f"(T,4,4), keypoint_error, converged, rule, hand); it has: {', '.join(out) or 'nothing'}"
        )
    if out["q"].dtype.kind not in "fiu" or out["T_world_wrist"].dtype.kind not in "fiu":
        raise ValidationInputError(f"{path}: q and T_world_wrist must be numeric, got {out['q'].dtype} and "
                                   f"{out['T_world_wrist'].dtype}")
    q = np.asarray(out["q"], dtype=float)
    W = np.asarray(out["T_world_wrist"], dtype=float)
    if q.ndim == 1:
        q = q[None]
    if W.shape == (4, 4):
        W = W[None]
    if q.ndim != 2 or W.shape != (len(q), 4, 4) or len(q) == 0:
        raise ValidationInputError(f"{path}: q must be (T, n) and T_world_wrist (T, 4, 4) with T >= 1, got {q.shape} "
                                   f"and {W.shape}")
    out["q"], out["T_world_wrist"] = q, W
    out["finite"] = np.isfinite(q).all(axis=1) & np.isfinite(W).all(axis=(1, 2))
    return out
