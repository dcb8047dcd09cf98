"""Refine mapped poses into grasps that hold: close the hand onto the object, execute in MuJoCo, check.

MAPPED.npz is what `retarget map --out` writes (q, T_world_wrist, converged). --object-pose gives the object's pose in
the mapping's world frame (one pose or one per frame). --keypoints (the human capture the mapping came from, same
frames) gives the contact intent from where the human touched; without it the --grasp-type default is used.
--frames selects frames (indices or START:STOP ranges). --json prints one object with frames, refined_fraction,
hold_fraction, mean_fc_margin, max_penetration_mm, mean_tip_displacement_mm, ms_per_grasp and per-frame status;
--out writes q, joint_names, T_world_wrist (refined), settled_q/T_world_wrist_settled (after MuJoCo), the contact links,
per-check results, status and reason per frame.
"""
from __future__ import annotations

import argparse
import json

from retarget.commands._args import read_pose_arg
from retarget.errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mapped", help="poses from `retarget map --out` (.npz with q, T_world_wrist)")
    p.add_argument("--hand", required=True, help="built-in hand name, or a hand description .toml")
    p.add_argument("--side", default="right", choices=["right", "left"], help="side of a built-in hand")
    p.add_argument("--object", required=True, help="object mesh (.obj/.stl/.ply), metres")
    p.add_argument("--object-pose", help="object pose file [.npy/.npz[:KEY]/.txt]: (4,4), (3,4) or one per frame")
    p.add_argument("--keypoints", help="the human keypoints file (T,21,3) the mapping came from, same frame and "
                   "frames: contact intent from where the human touched")
    p.add_argument("--key", default="keypoints", help="array name inside the --keypoints .npz")
    add_refine_options(p)
    p.add_argument("--frames", nargs="+", help="frames to refine: indices and START:STOP ranges (default all)")
    p.add_argument("--out", help="write the refined grasps .npz here")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")


# retarget.refinement.intent.GRASP_TYPES's names (tests/test_architecture.py checks): the parser of every command
# is built at start-up, and importing retarget.refinement loads MuJoCo, trimesh and SciPy
GRASP_TYPE_NAMES = ("power", "precision")


def add_refine_options(p: argparse.ArgumentParser) -> None:
    """The options `retarget map --refine` shares with `retarget refine`."""
    p.add_argument("--grasp-type", default="power", choices=GRASP_TYPE_NAMES,
                   help="intent without a capture (default power: all fingertips + palm)")
    p.add_argument("--gravity-dir", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                   help="direction of gravity in the world frame (default 0 0 -1)")
    p.add_argument("--no-mujoco", action="store_true", help="refine only; skip the closed-loop MuJoCo execution")
    p.add_argument("--skip-unconverged", action="store_true",
                   help="do not refine frames the mapping flagged (status mapping_not_converged); default: refine "
                        "them and say so in their reason")
    p.add_argument("--max-reseats", type=int, default=6, metavar="N",
                   help="re-seats (palm placed on the object) tried when the refined pose does not hold (default 6; "
                        "0: none)")


def parse_frames(spec, n: int) -> list[int] | None:
    if not spec:
        return None
    out: list[int] = []
    for item in spec:
        try:
            if ":" in item:
                a, _, b = item.partition(":")
                out.extend(range(int(a) if a else 0, int(b) if b else n))
            else:
                out.append(int(item))
        except ValueError:
            raise RetargetError(f"--frames: {item!r} is neither an index nor a START:STOP range") from None
    return out


def refine_from_args(hand, mapped, obj_path: str, T_world_object, args, frames=None, keypoints=None):
    """Run :func:`retarget.refinement.refine_grasps` with the shared refine options of ``args``."""
    from retarget.refinement import RefineOptions, refine_grasps  # deferred: numpy, mujoco, trimesh

    if args.max_reseats < 0:
        raise RetargetError(f"--max-reseats must be 0 or more, got {args.max_reseats}")
    opts = RefineOptions(grasp_type=args.grasp_type, mujoco=not args.no_mujoco,
                         refine_unconverged=not args.skip_unconverged, max_reseats=args.max_reseats)
    return refine_grasps(hand, mapped, obj_path, T_world_object, keypoints=keypoints, frames=frames,
                         gravity_dir=args.gravity_dir, options=opts)


def print_summary(result, as_json: bool) -> None:
    s = result.summary()
    if as_json:
        print(json.dumps(s))
        return
    for k, v in s.items():
        if k != "per_frame":
            print(f"{k:>26}: {v}")
    for g in s["per_frame"]:
        print(f"  frame {g['frame']}: {g['status']}: {g['reason']}")


def run(args: argparse.Namespace) -> int:
    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy
    from retarget.validation.batch import load_grasp_file  # deferred: numpy, trimesh, casadi

    hand = load_hand(args.hand, side=args.side)
    mapped = load_grasp_file(args.mapped)
    T_wo = None
    if args.object_pose:
        T_wo = read_pose_arg(args.object_pose)
        T_wo = T_wo[0] if len(T_wo) == 1 else T_wo
    keypoints = None
    if args.keypoints:
        import numpy as np  # deferred: numpy

        from hands.human import load_keypoints  # deferred: numpy, casadi, scipy

        keypoints = np.asarray(load_keypoints(args.keypoints, key=args.key).positions)
    result = refine_from_args(hand, mapped, args.object, T_wo, args, parse_frames(args.frames, len(mapped["q"])),
                              keypoints)
    if args.out:
        result.save_npz(args.out)
    print_summary(result, args.json)
    return 0
