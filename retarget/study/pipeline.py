"""One grasp through the pipeline: map (rule, object-aware) -> [refine] -> validate, as one flat row.

The row is what studies tabulate and datasets store: the hand pose (root link ``T_world_wrist`` as R wxyz + T),
joint angles, actuator commands, the mapping's status, and every check's numbers. A grasp that fails at any step
is still a row: ``status`` "failed" and ``reason`` naming the step and the error; nothing is raised for it.

Refinement is a pluggable step: ``GraspPipeline(..., refine=f)`` with ``f(hand, q, T_world_wrist, grasp, obj)``
returning ``(q, T_world_wrist, info_dict)`` (:class:`retarget.refinement.step.RefineStep` is the project's: the
settled pose and the closed-loop MuJoCo verdict, which then replaces the validation's open-loop MuJoCo run);
without one the mapped grasp is validated as mapped (``refined`` False in the row).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from hands.keypoints import FINGERS

from ..errors import RetargetError
from .grasps import GraspInput
from .metrics import hull_object, max_hull_penetration

Refiner = Callable[..., tuple]


@dataclass(frozen=True)
class PipelineOptions:
    """How each grasp is mapped and checked.

    ``object_term``: the mapping keeps the hand out of the object (penetration penalty and contact-corrected
    targets); False maps the keypoints alone, as the paper's rule comparison does. ``mujoco``: run the MuJoCo
    checks (disturbance, lift, gravity). ``hull_voxel``: voxel of the paper's metric, the maximum penetration
    into the object's convex hull (m). ``voxel``: the validation's penetration-volume voxel (m; coarser than
    the validation's 1 mm default, for batches).
    """

    wrist: str = "free"
    scale: float | str = "auto"
    object_term: bool = True
    validate: bool = True
    hull: bool = True  # the paper's hull penetration (False with validate False: the mapping alone)
    mujoco: bool = True
    mu: float = 0.5
    contact_threshold: float = 0.005
    voxel: float = 0.004  # 4 mm: the volume coarser, far cheaper; depths come from surface samples too
    hull_voxel: float = 0.004
    render_dir: str | None = None  # with mujoco: before/grasped/after PNGs per grasp, "<hand>_<rule>_<grasp>_*"
    # refine each mapped grasp onto its object (retarget.refinement.step.RefineStep, closed-loop MuJoCo with
    # ``mujoco``): the row then holds the settled annotation and the refinement's numbers (refine_* columns)
    refine: bool = False

    def __post_init__(self) -> None:
        if self.wrist not in ("fixed", "free"):
            raise RetargetError(f"wrist must be 'fixed' or 'free', got {self.wrist!r}")
        for name in ("mu", "contact_threshold", "voxel", "hull_voxel"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise RetargetError(f"{name} must be > 0, got {v}")


def check_setup(hands, rules) -> list:
    """The loaded hands; raises one clear error for an unknown hand or a rule a hand does not have, before any
    grasp runs (a typo must not become a dataset of failed rows)."""
    from hands.robot import load_hand  # deferred: pinocchio, scipy

    from ..mapping.retargeter import mapping_spec  # deferred: trimesh, casadi, pinocchio
    from ..mapping.rules import resolve_rule  # deferred: trimesh, casadi, pinocchio

    loaded = [load_hand(h) if isinstance(h, str) else h for h in hands]
    for hand in loaded:
        spec = mapping_spec(hand)
        for rule in rules:
            resolve_rule(rule, spec.keypoint_frames, [f for f in FINGERS if f in spec.fingers],
                         user_rules=spec.user_rules, hand_name=hand.name)
    return loaded


def wxyz_from_matrix(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation  # deferred: scipy

    x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    q = np.array([w, x, y, z])
    return (q if q[0] >= 0 else -q).tolist()  # one sign per rotation: w >= 0


def pose_from_row(row: dict) -> np.ndarray:
    """T_world_wrist (4,4) from a row's wrist_quat_wxyz and wrist_pos."""
    from scipy.spatial.transform import Rotation  # deferred: scipy

    w, x, y, z = row["wrist_quat_wxyz"]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = row["wrist_pos"]
    return T


def _nan_row(n: int) -> list[float]:
    return [float("nan")] * n


class GraspPipeline:
    """map -> [refine] -> validate for one hand. Retargeters (compiled, per rule and object) and objects are
    built on first use and kept, so a worker pays each set-up once."""

    def __init__(self, hand, options: PipelineOptions = PipelineOptions(), refine: Refiner | None = None):
        self.hand = hand
        self.options = options
        if refine is None and options.refine:
            from ..refinement import RefineOptions  # deferred: mujoco, trimesh, casadi
            from ..refinement.step import RefineStep  # deferred: mujoco, trimesh, casadi

            refine = RefineStep(RefineOptions(progress=False, mujoco=options.mujoco))
        self.refine = refine
        self._retargeters: dict = {}
        self._objects: dict = {}

    # ------------------------------------------------------------------ cached set-up
    def object(self, grasp: GraspInput):
        """(ToolObject, its convex hull as an object, ConvexParts) of a grasp's mesh, loaded once."""
        key = (grasp.object_path, grasp.object_units)
        if key not in self._objects:
            from transfer.objects import load_object  # deferred: trimesh, casadi, scipy

            from ..mapping import ConvexParts  # deferred: trimesh, casadi, pinocchio

            obj = load_object(grasp.object_path, units=grasp.object_units)
            self._objects[key] = (obj, hull_object(obj), ConvexParts.from_meshes([obj.mesh]))
        return self._objects[key]

    def retargeter(self, rule: str, grasp: GraspInput):
        parts = None
        if grasp.object_path and self.options.object_term:
            parts = self.object(grasp)[2]
        key = (rule, grasp.object_path if parts is not None else None)
        if key not in self._retargeters:
            from ..mapping import Retargeter  # deferred: trimesh, casadi, pinocchio

            self._retargeters[key] = Retargeter(self.hand, rule, wrist=self.options.wrist,
                                                scale=self.options.scale, object_parts=parts)
        return self._retargeters[key]

    # ------------------------------------------------------------------ one grasp
    def run(self, grasp: GraspInput, rule: str) -> dict:
        """The row of one grasp with one rule (never raises for the grasp's own failure)."""
        hand = self.hand
        row = {"grasp": grasp.id, "hand": hand.name, "rule": rule, "object": grasp.object_name,
               "category": grasp.category, "intent": grasp.intent, "status": "ok", "reason": "",
               "converged": False, "map_reason": "", "keypoint_error_mm": float("nan"),
               "capture_error_mm": float("nan"), "scale": float("nan"), "refined": False,
               "wrist_quat_wxyz": _nan_row(4), "wrist_pos": _nan_row(3), "q": _nan_row(hand.n_joints),
               "actuators": [], "hull_penetration_mm": float("nan"), "force_closure": None,
               "fc_margin": float("nan"), "n_contacts": 0, "max_penetration_mm": float("nan"),
               "penetration_volume_cm3": float("nan"), "self_collision": None, "mujoco_passed": None,
               "mujoco_gravity_displacement_mm": float("nan"), "mujoco_lift_passed": None,
               "mujoco_disturbance_passed": None, "passed": False, "seconds": 0.0}
        t0 = time.perf_counter()
        step = "map"
        try:
            rt = self.retargeter(rule, grasp)
            seq = rt.map_sequence(grasp.keypoints[None], grasp.T_world_object)
            q, W = np.array(seq.q[0]), np.array(seq.T_world_wrist[0])
            row.update(converged=bool(seq.converged[0]), map_reason=seq.reasons[0],
                       keypoint_error_mm=float(np.mean(seq.keypoint_error[0]) * 1e3), scale=float(seq.scale))
            if seq.capture_error is not None:
                row["capture_error_mm"] = float(np.mean(seq.capture_error[0]) * 1e3)
            if seq.actuators is not None:
                row["actuators"] = [float(v) for v in seq.actuators[0]]
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(W))):
                raise RetargetError(f"the mapping gave no finite pose ({seq.reasons[0]})")
            mujoco_done = False
            if self.refine is not None:
                step = "refine"
                obj = self.object(grasp)[0] if grasp.object_path else None
                q, W, info = self.refine(hand, q, W, grasp, obj)
                info = dict(info)
                row.update(refined=True, **{f"refine_{k}": v for k, v in info.items()})
                if info.get("mujoco_ran"):  # the refinement's closed-loop execution is the MuJoCo verdict
                    mujoco_done = True
                    row.update({k: info[k] for k in ("mujoco_passed", "mujoco_lift_passed",
                                                     "mujoco_disturbance_passed", "mujoco_gravity_displacement_mm")})
            row.update(q=[float(v) for v in q], wrist_pos=[float(v) for v in W[:3, 3]],
                       wrist_quat_wxyz=wxyz_from_matrix(W[:3, :3]))
            if grasp.object_path:
                step = "validate"
                self._check(row, grasp, q, W, mujoco=self.options.mujoco and not mujoco_done)
                if mujoco_done:
                    row["passed"] = bool(row["passed"] and row["mujoco_passed"])
            if row["refined"] and row.get("refine_mujoco_ran"):
                # a refined grasp is judged by what the refinement made of it: held, or the reason it is not
                # (a mapping that missed its tolerance but was refined into a holding grasp is a good annotation;
                # map_reason keeps the mapping's verdict)
                if not row["refine_held"]:
                    row.update(status="failed", reason=f"refine: {row['refine_status']}: {row['refine_reason']}")
            elif not row["converged"]:
                row.update(status="failed", reason=f"map: did not converge ({row['map_reason']})")
        except Exception as exc:  # a failed grasp is a row with its reason, never a lost batch
            row.update(status="failed", reason=f"{step}: {type(exc).__name__}: {exc}")
        row["seconds"] = time.perf_counter() - t0
        return row

    def _check(self, row: dict, grasp: GraspInput, q: np.ndarray, W: np.ndarray, mujoco: bool = True) -> None:
        o = self.options
        obj, hull, _ = self.object(grasp)
        if o.hull:
            row["hull_penetration_mm"] = max_hull_penetration(self.hand, q, W, hull, grasp.T_world_object,
                                                              o.hull_voxel) * 1e3
        if not o.validate:
            return
        from ..validation.report import (  # deferred: trimesh, pinocchio, scipy
            MujocoOptions,
            ValidationOptions,
            validate_grasp,
        )

        mj = MujocoOptions() if mujoco else False
        if mujoco and o.render_dir:
            prefix = f"{self.hand.name}_{row['rule']}_{grasp.id}".replace("/", "_")
            mj = MujocoOptions(render_dir=o.render_dir, render_prefix=prefix)
            row["render_prefix"] = str(Path(o.render_dir) / prefix)
        checks = ValidationOptions(mu=o.mu, contact_threshold=o.contact_threshold, voxel=o.voxel)
        rep = validate_grasp(self.hand, q, W, obj, grasp.T_world_object, options=checks, mujoco=mj,
                             gravity_dir=grasp.gravity_dir)
        d = rep.to_dict()
        row.update(force_closure=d["force_closure"], fc_margin=float("nan") if d["fc_margin"] is None
                   else float(d["fc_margin"]), n_contacts=int(d["n_contacts"]),
                   max_penetration_mm=float(d["max_penetration_mm"]),
                   penetration_volume_cm3=float(d["penetration_volume_cm3"]),
                   self_collision=d["self_collision"], passed=d["passed"])
        mj = d.get("mujoco") if mujoco else None
        if mj:
            row.update(mujoco_passed=bool(mj["passed"]), mujoco_lift_passed=bool(mj["lift_passed"]),
                       mujoco_disturbance_passed=bool(mj["disturbance_passed"]),
                       mujoco_gravity_displacement_mm=float(mj["gravity_displacement_m"]) * 1e3)
