"""Write a self-contained HTML viewer of a grasp: the robot hand, the object, contacts, the human keypoints.

GRASP.npz is what `retarget map --out` writes (q, T_world_wrist); --frame picks one of its frames. The page embeds
the geometry (no network when viewed): drag to rotate, wheel to zoom. --keypoints adds the human hand (the file
and frame the grasp was mapped from; --key for an .npz). --up GX GY GZ draws that direction upwards (e.g. minus
gravity in a camera frame).

Example:
  retarget map ../shared/data/human/dexmv_relocate_mustard.npz --key keypoints_cam --frames 45:46 \\
      --hand shadow --wrist free --object ../shared/data/human/dexmv_mustard_bottle_centered.obj \\
      --object-pose ../shared/data/human/dexmv_relocate_mustard.npz:mustard_pose_cam --out g.npz
  retarget view g.npz --hand shadow --object ../shared/data/human/dexmv_mustard_bottle_centered.obj \\
      --object-pose ../shared/data/human/dexmv_relocate_mustard.npz:mustard_pose_cam --pose-frame 45 --html g.html
"""
from __future__ import annotations

import argparse
import json

from ..errors import RetargetError
from ._args import read_pose_arg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("grasp", help="grasp file from `retarget map --out` (.npz with q, T_world_wrist)")
    p.add_argument("--hand", required=True, help="the hand the grasp was mapped onto")
    p.add_argument("--side", default="right", choices=["right", "left"])
    p.add_argument("--frame", type=int, default=0, help="frame of the grasp file (default 0)")
    p.add_argument("--object", help="object mesh")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm"], help="length unit of the object mesh")
    p.add_argument("--object-pose", help="object pose file[.npz:KEY]: one pose or one per frame")
    p.add_argument("--pose-frame", type=int, help="row of --object-pose / --keypoints to use (default --frame)")
    p.add_argument("--keypoints", help="human keypoints file to draw (metres)")
    p.add_argument("--key", default="keypoints", help="array name inside an .npz keypoints file")
    p.add_argument("--up", type=float, nargs=3, metavar=("GX", "GY", "GZ"), help="world direction drawn up")
    p.add_argument("--html", required=True, help="the page to write")
    p.add_argument("--json", action="store_true", help="print {html, layers} as JSON")


def run(args: argparse.Namespace) -> int:
    import numpy as np  # deferred: numpy

    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy

    from ..validation.batch import load_grasp_file  # deferred: numpy, trimesh, casadi
    from ..viewer import grasp_scene, write_html  # deferred: numpy

    g = load_grasp_file(args.grasp)
    T = len(g["q"])
    if not 0 <= args.frame < T:
        raise RetargetError(f"--frame {args.frame} out of range: {args.grasp} has frames 0..{T - 1}")
    hand = load_hand(args.hand, side=args.side)
    if g["q"].shape[1] != hand.n_joints:
        raise RetargetError(f"{args.grasp}: q has {g['q'].shape[1]} joints but {hand.name} has {hand.n_joints}: "
                            f"was it mapped onto another hand ({g.get('hand', '?')})?")
    row = args.frame if args.pose_frame is None else args.pose_frame
    obj = T_wo = kp = None
    if args.object:
        from transfer.objects import load_object  # deferred: numpy, trimesh, casadi

        obj = load_object(args.object, units=args.units)
        poses = read_pose_arg(args.object_pose)
        if poses is not None:
            if len(poses) != 1 and not 0 <= row < len(poses):
                raise RetargetError(f"pose row {row} out of range: --object-pose has {len(poses)} poses")
            T_wo = poses[0] if len(poses) == 1 else poses[row]
    if args.keypoints:
        from hands.human import load_keypoints  # deferred: numpy, casadi, scipy

        k = np.asarray(load_keypoints(args.keypoints, key=args.key).positions)
        k = k[None] if k.ndim == 2 else k
        if not 0 <= row < len(k):
            raise RetargetError(f"keypoint row {row} out of range: {args.keypoints} has {len(k)} frames")
        kp = k[row]
    scene = grasp_scene(hand, g["q"][args.frame], g["T_world_wrist"][args.frame], obj, T_wo, kp,
                        title=f"{hand.name} grasp, frame {args.frame}")
    path = write_html(scene, args.html, up=args.up)
    if args.json:
        print(json.dumps({"html": str(path), "layers": [l.name for l in scene.layers]}))
    else:
        print(f"wrote {path} ({', '.join(l.name for l in scene.layers)})")
    return 0
