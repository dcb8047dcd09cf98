"""The refinement as a pipeline step (:class:`retarget.study.pipeline.GraspPipeline`'s ``refine=``).

``RefineStep(options)(hand, q, T_world_wrist, grasp, obj)`` refines one mapped grasp of a
:class:`~retarget.study.grasps.GraspInput` (its keypoints give the capture intent, its pose and gravity the
scene) with :func:`.refine.refine_one` and returns the annotation: the settled configuration and wrist pose when
the grasp was executed in MuJoCo (the refined ones otherwise), and the refinement's numbers. The object's convex
parts and the MuJoCo scene are built once per (hand, object, gravity) and kept: a worker pays each set-up once.
"""
from __future__ import annotations

import numpy as np

from .errors import RefinementInputError
from .refine import RefinedGrasp, RefineOptions, _scene, object_parts, refine_one


class RefineStep:
    """Callable refinement step; ``options`` as :func:`.refine.refine_grasps` takes them (progress off)."""

    def __init__(self, options: RefineOptions | None = None):
        self.options = options or RefineOptions(progress=False)
        self._parts: dict = {}
        self._scenes: dict = {}

    def _setup(self, hand, obj, gravity_dir):
        key = id(obj)  # the object is kept beside its parts, so its id is not reused while cached
        if key not in self._parts:
            self._parts[key] = (obj, object_parts(obj))
        skey = (hand.name, key, tuple(np.round(np.asarray(gravity_dir, float), 9)))
        if self.options.mujoco and skey not in self._scenes:
            self._scenes[skey] = _scene(hand, obj, gravity_dir)
        return self._parts[key][1], self._scenes.get(skey)

    def __call__(self, hand, q, T_world_wrist, grasp, obj) -> tuple[np.ndarray, np.ndarray, dict]:
        if obj is None:
            raise RefinementInputError("refinement needs an object: the grasp has no object mesh")
        parts, scene = self._setup(hand, obj, grasp.gravity_dir)
        T_wo = np.eye(4) if grasp.T_world_object is None else np.asarray(grasp.T_world_object, float)
        g = refine_one(hand, q, T_world_wrist, obj, parts, T_wo, keypoints=grasp.keypoints, options=self.options,
                       scene=scene)
        return (*annotation_pose(g, T_wo), step_info(g))


def annotation_pose(g: RefinedGrasp, T_world_object) -> tuple[np.ndarray, np.ndarray]:
    """The pose a dataset stores: the settled one when MuJoCo ran (the hand relative to the object where it
    settled, put back against the object's given pose: T_world_object · T_settledobject_wrist), else the
    refined one."""
    if g.settled_q is not None and np.all(np.isfinite(g.settled_q)):
        W = np.asarray(g.T_world_wrist_settled, float)
        if g.T_world_object_settled is not None:
            W = np.asarray(T_world_object, float) @ np.linalg.inv(np.asarray(g.T_world_object_settled, float)) @ W
        return np.asarray(g.settled_q), W
    return np.asarray(g.q), np.asarray(g.T_world_wrist)


def step_info(g: RefinedGrasp) -> dict:
    """The numbers of one refined grasp a pipeline row keeps (flat, JSON/Parquet friendly)."""
    ex = g.execution
    info = {
        "status": g.status, "reason": g.reason, "held": bool(g.held), "strategy": g.strategy,
        "attempts": int(g.attempts), "tip_displacement_mm": 1000 * float(g.tip_displacement_m),
        "wrist_turn_deg": float(g.wrist_turn_deg), "settled_fc_margin": float(g.settled_fc_margin),
        "settled_max_penetration_mm": 1000 * float(g.settled_max_penetration_m), "seconds": float(g.seconds),
        "mujoco_ran": ex is not None,
    }
    if ex is not None:
        r = ex.report
        info.update(mujoco_passed=bool(r.passed), mujoco_lift_passed=bool(r.lift.passed),
                    mujoco_disturbance_passed=bool(r.disturbance.passed),
                    mujoco_gravity_displacement_mm=1000 * float(r.gravity.displacement_m))
    return info
