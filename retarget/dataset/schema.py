"""The annotation table's schema (Parquet, pyarrow): one row per (hand, rule, human grasp).

| column | type | meaning |
|---|---|---|
| annotation_id | string | "<hand>/<rule>/<grasp>", unique in a dataset |
| grasp, hand, rule | string | the human grasp id ("<manifest name>/<frame>"), the robot hand, the mapping rule |
| object, category, intent | string | the object's mesh name, its category and the grasp's intent (from the manifest) |
| split | string | "train" or "test": by object, 8.5 : 1.5 (:func:`retarget.dataset.split.split_objects`) |
| status, reason | string | "ok" or "failed"; for a failure, the step ("map", "refine", "validate") and why; a refined row (MuJoCo on) is "ok" when the refinement held it, whatever the mapping's tolerance said (``converged``, ``map_reason``) |
| wrist_quat_wxyz, wrist_pos | list<double> (4), (3) | the hand's root link in the grasp's world (keypoint) frame: R as a unit quaternion w x y z (w >= 0), T in m |
| object_wrist_quat_wxyz, object_wrist_pos | list<double> (4), (3) | the same pose in the object's frame (T_object_wrist; null without an object) |
| joint_names | list<string> | the hand's joints, the order of ``q`` |
| q | list<double> | joint angles (rad; m for prismatic), every movable joint |
| actuators | list<double> | actuator commands C·q of the hand description (empty when it defines none) |
| converged, map_reason | bool, string | the mapping's convergence and its solver status |
| keypoint_error_mm, capture_error_mm, scale | double | mean keypoint error (against the corrected and the captured targets), human→robot scale |
| refined | bool | whether a refinement step ran (``--refine``): ``q`` and the wrist pose are then the settled annotation (MuJoCo's hand after release and hold, expressed against the object's pose before settling) |
| refine_status, refine_strategy, refine_held, refine_attempts | string, string, bool, int | the refinement's status (retarget.refinement.refine.STATUSES), what held ("refined" or the re-seat), whether every MuJoCo check passed, poses tried (null without refinement) |
| refine_tip_displacement_mm, refine_settled_fc_margin, refine_settled_max_penetration_mm | double | mean fingertip displacement from the mapped pose; the settled state's QP force-closure margin and deepest penetration |
| hull_penetration_mm | double | maximum penetration into the object's convex hull (the paper's mapping metric) |
| force_closure, fc_margin, n_contacts | bool, double, int | force closure of the contacts (mu 0.5), its QP margin, contact links |
| max_penetration_mm, penetration_volume_cm3, self_collision | double, double, bool | the validation's penetration into the mesh and self-collision |
| mujoco_passed, mujoco_lift_passed, mujoco_disturbance_passed | bool | MuJoCo checks (null when not run) |
| mujoco_gravity_displacement_mm | double | object displacement under gravity in MuJoCo |
| passed | bool | every check passed (retarget.validation.report) |
| seconds | double | wall time of this annotation |

NaN marks a number a failed step did not produce; null a check that did not run.
"""
from __future__ import annotations

import numpy as np

from ..study.pipeline import pose_from_row, wxyz_from_matrix

SCHEMA_VERSION = 2  # 2: the refine_* columns


def arrow_schema():
    import pyarrow as pa  # deferred: pyarrow

    f64, s, b, lst = pa.float64(), pa.string(), pa.bool_(), pa.list_(pa.float64())
    fields = [
        ("annotation_id", s), ("grasp", s), ("hand", s), ("rule", s), ("object", s), ("category", s),
        ("intent", s), ("split", s), ("status", s), ("reason", s),
        ("wrist_quat_wxyz", lst), ("wrist_pos", lst), ("object_wrist_quat_wxyz", lst), ("object_wrist_pos", lst),
        ("joint_names", pa.list_(s)), ("q", lst), ("actuators", lst),
        ("converged", b), ("map_reason", s), ("keypoint_error_mm", f64), ("capture_error_mm", f64),
        ("scale", f64), ("refined", b), ("hull_penetration_mm", f64), ("force_closure", b), ("fc_margin", f64),
        ("n_contacts", pa.int32()), ("max_penetration_mm", f64), ("penetration_volume_cm3", f64),
        ("self_collision", b), ("mujoco_passed", b), ("mujoco_lift_passed", b), ("mujoco_disturbance_passed", b),
        ("mujoco_gravity_displacement_mm", f64), ("passed", b), ("seconds", f64),
        ("refine_status", s), ("refine_strategy", s), ("refine_held", b), ("refine_attempts", pa.int32()),
        ("refine_tip_displacement_mm", f64), ("refine_settled_fc_margin", f64),
        ("refine_settled_max_penetration_mm", f64),
    ]
    return pa.schema(fields, metadata={"retarget_schema_version": str(SCHEMA_VERSION)})


def annotation_row(row: dict, grasp, joint_names, split: str) -> dict:
    """A pipeline row (:meth:`GraspPipeline.run`) as a schema row: ids, split, the pose in the object frame."""
    out = {k: row.get(k) for k in arrow_schema().names}
    out.update(annotation_id=f"{row['hand']}/{row['rule']}/{row['grasp']}", split=split,
               joint_names=list(joint_names), object_wrist_quat_wxyz=None, object_wrist_pos=None)
    if grasp.T_world_object is not None and np.all(np.isfinite(row["wrist_quat_wxyz"])):
        T_ow = np.linalg.inv(grasp.T_world_object) @ pose_from_row(row)
        out.update(object_wrist_quat_wxyz=wxyz_from_matrix(T_ow[:3, :3]), object_wrist_pos=T_ow[:3, 3].tolist())
    return out
