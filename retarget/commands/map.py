"""Map human keypoints onto a robot hand (keypoint optimisation with rule A, B or C).

KEYPOINTS is a (21,3) or (T,21,3) array in metres (.npy, .npz with key `keypoints` or --key, .json). With
--object the robot is kept out of the object's convex hull (penalty) and the captured targets are corrected
first (hand shifted out of the object, fingertips lifted onto its surface; --no-contact-targets leaves them as
captured); --object-pose gives its pose, one (4,4) / (3,4) or one per frame. --json prints one summary object; --out writes q (T,n), wrist_pose (T,4,4),
keypoint_error (T,K), converged (T,), rule and hand to an .npz.
"""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("keypoints", help="keypoints file: (21,3) or (T,21,3), metres")
    p.add_argument("--hand", required=True, help="built-in hand name, or a hand description .toml / URDF path")
    p.add_argument("--side", default="right", choices=["right", "left"], help="side of a built-in hand")
    p.add_argument("--rule", default="C", help="A, B, C or a rule named in the hand description (default C)")
    p.add_argument("--method", default="optimise", choices=["optimise", "linear"],
                   help="keypoint optimisation (default) or the linear joint-space map q = M·θ")
    p.add_argument("--mapping", help="with --method linear: a calibrated mapping .toml (default: the hand's)")
    p.add_argument("--wrist", default="fixed", choices=["fixed", "free"])
    p.add_argument("--scale", default="auto", help="human-to-robot scale: a number, 'auto' or 'optimise'")
    p.add_argument("--thumb-pip", default="thumb_mcp", choices=["thumb_cmc", "thumb_mcp", "thumb_ip"],
                   help="human thumb keypoint that plays the PIP role in rules B and C")
    p.add_argument("--kernel", default="norm", choices=["norm", "squared", "huber"])
    p.add_argument("--solver", default="lm", choices=["lm", "ipopt"])
    p.add_argument("--smoothness", type=float, default=0.0, help="temporal smoothness weight (sequences)")
    p.add_argument("--self-collision", action="store_true", help="penalise finger-finger collisions")
    p.add_argument("--object", help="object mesh (its convex hull is kept out of the hand)")
    p.add_argument("--no-contact-targets", action="store_true",
                   help="with --object: aim at the captured targets even where they are inside the object")
    p.add_argument("--object-pose", help="object pose file [.npy/.npz[:KEY]/.txt/.csv]: (4,4), (3,4) or per frame")
    p.add_argument("--key", default="keypoints", help="array name inside an .npz keypoints file")
    p.add_argument("--order", default="mediapipe", help="keypoint order of the file (mediapipe, openpose, mano)")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm"], help="length unit of the keypoints file")
    p.add_argument("--input-side", default="right", choices=["right", "left"], help="side of the human hand")
    p.add_argument("--frames", help="frame range START:STOP of the sequence to map")
    p.add_argument("--out", help="write the result .npz here")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--refine", action="store_true", help="then `retarget refine` the mapped poses (needs --object)")
    from retarget.commands.refine import add_refine_options

    add_refine_options(p)


def _slice(spec: str | None):
    if not spec:
        return slice(None)
    a, _, b = spec.partition(":")
    return slice(int(a) if a else None, int(b) if b else None)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from hands.human import load_keypoints
    from hands.robot import load_hand
    from retarget.errors import RetargetError
    from retarget.commands._args import read_pose_arg

    kp = load_keypoints(args.keypoints, order=args.order, key=args.key, side=args.input_side, units=args.units)
    keypoints = np.asarray(kp.positions)[_slice(args.frames)]
    hand = load_hand(args.hand, side=args.side)
    T_world_object, parts = None, None
    if args.object:
        from retarget.mapping.problem import ConvexParts
        from transfer.objects import load_object

        obj = load_object(args.object)
        parts = ConvexParts.from_meshes([obj.mesh])
        if not args.object_pose:
            raise RetargetError("--object needs --object-pose (the object's pose in the keypoints' frame)")
    if args.object_pose:
        T_world_object = read_pose_arg(args.object_pose)
        if len(T_world_object) == 1:
            T_world_object = T_world_object[0]
        else:
            T_world_object = T_world_object[_slice(args.frames)]
            if len(T_world_object) != len(keypoints):
                raise RetargetError(
                    f"--object-pose has {len(T_world_object)} poses for {len(keypoints)} keypoint frames; "
                    "give one pose or one per frame (use --frames to select matching ranges)"
                )
    try:
        scale = float(args.scale)
    except ValueError:
        scale = args.scale
    if args.method == "linear":
        from retarget.joint_mapping import map_linear_cli

        seq = map_linear_cli(hand, keypoints, args)
    else:
        from retarget.mapping import Retargeter, SolverOptions

        rt = Retargeter(hand, args.rule, wrist=args.wrist, scale=scale, thumb_pip=args.thumb_pip,
                        kernel=args.kernel, object_parts=parts, self_collision=args.self_collision,
                        solver=args.solver, solver_options=SolverOptions(smoothness=args.smoothness),
                        contact_targets=not args.no_contact_targets)
        seq = rt.map_sequence(keypoints, T_world_object)
    if args.refine:  # the refine command's output and summary replace the mapping's
        from retarget.commands import refine

        if not args.object:
            raise RetargetError("--refine needs --object and --object-pose")
        res = refine.refine_from_args(hand, seq, args.object, T_world_object, args, keypoints=keypoints)
        if args.out:
            res.save_npz(args.out)
        refine.print_summary(res, args.json)
        return 0
    if args.out:
        seq.save_npz(args.out)
    summary = seq.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:>28}: {v}")
    if summary["converged_fraction"] < 1.0:
        print(f"retarget map: {len(summary['failed_frames'])}+ frame(s) did not converge (see failed_frames)",
              file=sys.stderr)
    return 0
