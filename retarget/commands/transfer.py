"""Transfer a human grasp from a base tool to a target tool of the same class (align, morph, carry contacts, refine).

KEYPOINTS is a captured human hand (any file `retarget map` reads: (21,3) or (T,21,3), metres; --frame picks one),
with --base-pose the base tool's pose in the keypoints' frame (one pose, or one per frame), exactly as `retarget map`
takes them. Or --library LIB.json --tool NAME picks a stored base grasp by --intent (KEYPOINTS then unused: pass -).
--json prints alignment_residual_mm, penetration_volume_cm3, max_penetration_mm, self_collision,
contact_agreement, seconds and, with --hand, the robot grasp mapped onto the transferred keypoints and validated on
the target tool, then refined into a holding grasp (retarget.refinement) under the refinement stage's keys
(hold_fraction, mean_fc_margin, ... at the top level and in `robot`). --out writes an .npz: keypoints (21,3) in the
target tool's frame, the contact map (contact_points, contact_O_c, contact_O_p, contact_O_d, contact_normals),
sequence_keypoints, T_target_base, and with --hand the robot q, T_world_wrist and hand.
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from hands.fileio import save_npz
from retarget.commands._args import read_pose_arg
from retarget.errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("keypoints", help="captured keypoints file ((21,3) or (T,21,3), metres), or - with --library")
    p.add_argument("--base", required=True, help="base tool mesh (the tool the grasp was made on)")
    p.add_argument("--base-pose", help="base tool pose file [.npy/.npz[:KEY]/.txt/.csv] in the keypoints' frame")
    p.add_argument("--frame", type=int, help="frame of a keypoint sequence (and of its per-frame poses)")
    p.add_argument("--target", required=True, help="target tool mesh")
    p.add_argument("--intent", default="use", help="grasp intent: use, hand_over or a user-defined label")
    p.add_argument("--library", help="grasp library .json (transfer.library) instead of KEYPOINTS")
    p.add_argument("--tool", help="with --library: the base tool's name in the library (default: the mesh's name)")
    p.add_argument("--variant", default="transfer+self", choices=["copy", "transfer", "transfer+self"])
    p.add_argument("--steps", type=int, default=4, help="shape interpolation steps (default 4)")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm"], help="length unit of the two meshes")
    p.add_argument("--key", default="keypoints", help="array name inside an .npz keypoints file")
    p.add_argument("--order", default="mediapipe", help="keypoint order of the file (mediapipe, openpose, mano)")
    p.add_argument("--hand", help="map the transferred grasp to this robot hand and validate it on the target")
    p.add_argument("--mujoco", action="store_true", help="with --hand: also run the MuJoCo grasp checks")
    p.add_argument("--out", help="output .npz")
    p.add_argument("--json", action="store_true", help="print one JSON summary")


def _base_hand(args):
    import numpy as np  # deferred: numpy

    from hands.human import load_keypoints  # deferred: numpy, casadi, scipy
    from transfer.library import load_library, select  # deferred: numpy, trimesh, casadi

    if args.library:
        grasps = load_library(args.library)
        tool = args.tool or _mesh_name(args.base)
        return select(grasps, tool, args.intent).base_hand()
    if args.keypoints == "-":
        raise RetargetError("KEYPOINTS is '-' but no --library was given")
    if not args.base_pose:
        raise RetargetError("--base-pose is required with captured keypoints (the base tool's pose in their frame)")
    kp = np.asarray(load_keypoints(args.keypoints, order=args.order, key=args.key).positions)
    if len(kp) > 1 and args.frame is None:
        raise RetargetError(f"{args.keypoints} holds {len(kp)} frames: pass --frame (0..{len(kp) - 1})")
    f = 0 if args.frame is None else args.frame
    if not -len(kp) <= f < len(kp):
        raise RetargetError(f"--frame {f} out of range: valid frames 0..{len(kp) - 1}")
    poses = read_pose_arg(args.base_pose)
    T = poses[0] if len(poses) == 1 else poses[f] if f < len(poses) else None
    if T is None:
        raise RetargetError(f"--base-pose has {len(poses)} poses; frame {f} has none")
    from transfer.transport import BaseHand  # deferred: numpy, trimesh, casadi

    return BaseHand.from_keypoints(kp[f], T)


def _mesh_name(path) -> str:
    p = Path(path)
    return p.parent.name if p.stem in ("textured", "collision_vhacd", "nontextured") else p.stem


def robot_grasp(hand_name: str, keypoints, target, *, mujoco: bool = False) -> tuple[dict, dict]:
    """Map transferred human keypoints (target frame) onto a robot hand (rule C, free wrist, the target as
    object), validate the mapped pose on the target, then refine it into a holding grasp (retarget.refinement:
    contact intent from the transferred keypoints, closing onto the target, MuJoCo execution; gravity −z of the
    target's frame, YCB's up). Returns (JSON summary, arrays for the .npz)."""
    import numpy as np  # deferred: numpy

    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy
    from retarget.mapping import Retargeter  # deferred: numpy, trimesh, casadi
    from retarget.mapping.problem import ConvexParts  # deferred: numpy, trimesh, casadi
    from retarget.refinement import refine_grasps  # deferred: numpy, mujoco, trimesh
    from retarget.validation.report import validate_grasp  # deferred: numpy, trimesh, pinocchio

    hand = load_hand(hand_name)
    rt = Retargeter(hand, "C", wrist="free", object_parts=ConvexParts.from_meshes([target.mesh]))
    res = rt.map(np.asarray(keypoints)[None], np.eye(4)[None])
    rep = validate_grasp(hand, res.q, res.T_world_wrist, target, np.eye(4), mujoco=mujoco).to_dict()
    out = {"hand": hand.name, "mapping_converged": bool(res.converged), "mapping_reason": res.reason,
           "mapped": {k: rep[k] for k in ("passed", "force_closure", "fc_margin", "max_penetration_mm",
                                          "penetration_volume_cm3", "self_collision")}}
    if rep.get("mujoco"):
        out["mapped"]["mujoco_passed"] = rep["mujoco"]["passed"]
    refined = refine_grasps(hand, (np.asarray(res.q)[None], np.asarray(res.T_world_wrist)[None]), target,
                            np.eye(4), keypoints=np.asarray(keypoints)[None])
    out.update(refined.summary())
    g = refined.grasps[0]
    arrays = {"q": g.q, "T_world_wrist": g.T_world_wrist, "q_mapped": res.q, "T_world_wrist_mapped": res.T_world_wrist,
              "hand": np.array(hand.name)}
    return out, arrays


def run(args: argparse.Namespace) -> int:
    import numpy as np  # deferred: numpy

    from transfer.alignment import AlignmentWarning  # deferred: numpy, trimesh, casadi
    from transfer.objects import load_object  # deferred: numpy, trimesh, casadi
    from transfer.transport import TransferOptions, transfer_grasp  # deferred: numpy, trimesh, casadi

    base = load_object(args.base, units=args.units)
    target = load_object(args.target, units=args.units)
    for obj in (base, target):
        if not obj.watertight:
            print(f"retarget transfer: warning: {obj.source} is not watertight (holes): its inside comes from "
                  f"winding numbers, reliable away from the holes", file=sys.stderr)
    bh = _base_hand(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AlignmentWarning)
        res = transfer_grasp(base, target, bh, TransferOptions(variant=args.variant, steps=args.steps),
                             intent=args.intent)
    for w in caught:
        print(f"retarget transfer: warning: {w.message}", file=sys.stderr)
    summary = res.summary_dict()
    arrays = {"keypoints": res.keypoints, "copy_keypoints": res.copy_keypoints,
              "sequence_keypoints": res.sequence_keypoints, "T_target_base": res.alignment.T_target_base,
              "T_object_wrist": res.T_object_wrist, "angles": res.angles, "contact_targets": res.contact_targets,
              "intent": np.array(args.intent), **res.contact_map.to_arrays()}
    if args.hand:
        robot, robot_arrays = robot_grasp(args.hand, res.keypoints, target, mujoco=args.mujoco)
        summary["robot"] = robot
        summary.update({k: robot[k] for k in ("hold_fraction", "mean_fc_margin") if k in robot})
        arrays.update(robot_arrays)
    if args.out:
        from retarget.mapping.result import with_npz_aliases  # deferred: numpy, trimesh, casadi

        save_npz(args.out, with_npz_aliases(arrays))
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:>24}: {v}")
    return 0
