"""Draw one mapped frame of a `retarget map --out` result: the robot at its mapped joints and wrist pose, the
targets it aimed at (red), its own keypoints (blue), the scaled human hand (green), optionally the object.

OUT.npz is what `retarget map --out` wrote; --hand must be the hand it was mapped with (its side is read from
the file unless --side is given). --frame picks the frame (default 0); --out the PNG (default OUT_frameN.png).
Needs no simulation: the collision geometry is drawn with matplotlib.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from retarget.commands._args import read_pose_arg
from retarget.errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", help="an .npz written by `retarget map --out`")
    p.add_argument("--hand", required=True, help="the hand it was mapped with (name, description .toml, URDF)")
    p.add_argument("--side", choices=["right", "left"], help="hand side (default: the one stored in the result)")
    p.add_argument("--frame", type=int, default=0, help="frame index (default 0; negative counts from the end)")
    p.add_argument("--object", help="object mesh to draw")
    p.add_argument("--object-pose", help="object pose file: (4,4), (3,4) or one per frame")
    p.add_argument("--out", help="PNG path (default: RESULT_frameN.png beside the result)")


def run(args: argparse.Namespace) -> int:
    import numpy as np  # deferred: numpy

    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy
    from retarget.mapping.render import render_frame  # deferred: numpy, trimesh, casadi
    from retarget.mapping.result import resolve_npz_aliases  # deferred: numpy, trimesh, casadi

    path = Path(args.result)
    if not path.is_file():
        raise RetargetError(f"result file not found: {path} (write one with `retarget map ... --out {path}`)")
    with np.load(path, allow_pickle=False) as z:
        data = resolve_npz_aliases({k: z[k] for k in z.files})
    need = ("q", "T_world_wrist", "joint_names", "keypoint_names")
    missing = [k for k in need if k not in data]
    if missing:
        raise RetargetError(f"{path} is not a `retarget map --out` result: it lacks {', '.join(missing)} "
                            f"(it holds {', '.join(data)})")
    stored = str(data["side"]) if "side" in data else None
    if args.side and stored and args.side != stored:
        raise RetargetError(f"{path} was mapped onto a {stored} hand; --side {args.side} would draw its mirror "
                            f"image: leave --side out (or pass --side {stored})")
    side = args.side or stored
    hand = load_hand(args.hand, side=side)
    names = tuple(str(n) for n in data["joint_names"])
    if names != hand.joint_names:
        raise RetargetError(f"{path} was mapped onto joints {', '.join(names[:4])}... ; hand {hand.name!r} "
                            f"({hand.side}) has {', '.join(hand.joint_names[:4])}...: pass the --hand (and --side) "
                            "it was mapped with")
    T = len(data["q"])
    t = args.frame if args.frame >= 0 else T + args.frame
    if not 0 <= t < T:
        raise RetargetError(f"--frame {args.frame} is out of range: {path} has {T} frames (0..{T - 1})")
    kp_names = [str(n) for n in data["keypoint_names"]]
    q, W = data["q"][t], data["T_world_wrist"][t]
    robot = hand.keypoints(q, kp_names, T_world_wrist=W) if np.isfinite(q).all() else None
    targets = data["targets"][t] if "targets" in data else None
    mesh, T_obj = None, None
    if args.object:
        from transfer.objects import load_object  # deferred: numpy, trimesh, casadi

        mesh = load_object(args.object).mesh
        if args.object_pose:
            poses = read_pose_arg(args.object_pose)
            T_obj = poses[0] if len(poses) == 1 else poses[t]
    status = ""
    if "reasons" in data:
        status = str(data["reasons"][t])
    err = data["keypoint_error"][t] * 1e3 if "keypoint_error" in data else None
    title = f"{hand.name} ({hand.side}) frame {t}: " + (f"mean {np.mean(err):.1f} mm, max {np.max(err):.1f} mm; "
                                                       if err is not None else "") + status
    out = Path(args.out) if args.out else path.with_name(f"{path.stem}_frame{t}.png")
    human = data["human_keypoints"][t] if "human_keypoints" in data else None
    render_frame(hand, q, W, out, targets=targets, robot_keypoints=robot, human_keypoints=human,
                 object_mesh=mesh, T_world_object=T_obj, title=title)
    print(out)
    return 0
