"""Validate grasps: contacts, force closure, penetration, self-collision and the MuJoCo checks.

GRASP.npz is what `retarget map --out` writes: q (T,n) full joints in the hand's joint order, wrist_pose (T,4,4)
the pose of the hand model's root link in the keypoints' (world) frame. --object-pose gives the object's pose in
that frame (.npy/.npz[:KEY]/.txt: one (4,4)/(3,4) pose, or one per frame); without it the object frame is the
world. --json prints force_closure, fc_margin, max_penetration_mm, penetration_volume_cm3, self_collision and the
MuJoCo results (skip them with --no-mujoco). --gravity-dir GX GY GZ gives gravity's direction in that frame when
its z is not up (a camera frame); it is recorded as gravity_dir. --all-frames validates every frame with a
process pool.
"""
from __future__ import annotations

import argparse
import json
import sys

from retarget.commands._args import read_pose_arg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("grasp", help="grasp file from `retarget map --out` (.npz with q, wrist_pose)")
    p.add_argument("--hand", required=True, help="registered hand name, or a hand description .toml / URDF / MJCF")
    p.add_argument("--model", help="for a registered name: 'builtin' (default when there is one) or 'vendor'")
    p.add_argument("--vendor-dir", help="folder of the vendor model files (with --model vendor)")
    p.add_argument("--object", required=True, help="object mesh (.obj/.stl/.ply); open scans are fine")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm"], help="length unit of the object mesh")
    p.add_argument("--object-pose", help="object pose file [.npy/.npz[:KEY]/.txt]: (4,4), (3,4) or one per frame")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--frame", type=int, help="frame of the grasp file to validate (needed when it has several)")
    g.add_argument("--all-frames", action="store_true", help="validate every frame (progress bar, process pool)")
    p.add_argument("--workers", type=int, default=1, help="processes for --all-frames (default 1)")
    p.add_argument("--mu", type=float, default=0.5, help="friction coefficient of the force-closure check")
    p.add_argument("--cone-edges", type=int, default=6, help="friction cone edges k (default 6)")
    p.add_argument("--contact-threshold", type=float, default=0.005, help="contact distance threshold, m")
    p.add_argument("--voxel", type=float, default=0.001, help="penetration-volume voxel size, m")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks")
    p.add_argument("--gravity-dir", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                   help="direction of gravity in the grasp's world (keypoint) frame, e.g. a camera frame's down; "
                        "normalised (default 0 0 -1: z up)")
    p.add_argument("--mujoco-object", help="collision mesh for MuJoCo (default: the object, or its VHACD sibling)")
    p.add_argument("--render-dir", help="write MuJoCo renders (before/grasped/after PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON (one object; a list with --all-frames)")
    p.add_argument("--out", help="also write the JSON result to this file")




def _summary(d: dict) -> str:
    fm = "n/a" if d["fc_margin"] is None else f"{d['fc_margin']:.4f}"
    lines = [
        f"frame {d['frame']}: {'PASSED' if d['passed'] else 'FAILED'}  ({d['hand']} on {d['object']})",
        f"  contacts          {d['n_contacts']} links within {d['contact_threshold_m'] * 1000:g} mm: "
        f"{', '.join(d['contact_links']) or '-'}",
        f"  force closure     {d['force_closure']} (margin {fm}, {d['fc_verdict']}, mu {d['mu']})",
        f"  penetration       max {d['max_penetration_mm']:.2f} mm, volume {d['penetration_volume_cm3']:.3f} cm3 "
        f"({d['penetration_voxel_mm']:g} mm voxels)",
        f"  self-collision    {d['self_collision']} {d['self_collision_pairs'] or ''}",
    ]
    mj = d.get("mujoco")
    if mj:
        lines.append(
            f"  mujoco            passed {mj['passed']}: disturbance {mj['disturbance_passed']} "
            f"(worst {mj['disturbance_worst_displacement_m'] * 1000:.1f} mm, "
            f"{mj['disturbance_worst_rotation_deg']:.1f} deg), lift {mj['lift_passed']}, "
            f"gravity displacement {mj['gravity_displacement_m'] * 1000:.1f} mm "
            f"(gravity along {', '.join(f'{v:.3f}' for v in d['gravity_dir'])})"
        )
    else:
        lines.append(f"  mujoco            skipped: {d.get('mujoco_skipped', '')}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from transfer.errors import TransferError

    from ..errors import RetargetError

    try:
        return _run(args)
    except TransferError as exc:  # the CLI reports every package's errors the same way
        raise RetargetError(str(exc)) from None


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..validation.batch import HandSpec, ObjectSpec, load_grasp_file, summarize, validate_frames
    from ..validation.errors import ValidationInputError

    grasp = load_grasp_file(args.grasp)
    q, W = grasp["q"], grasp["wrist_pose"]
    T = len(q)
    if args.all_frames:
        frames = list(range(T))
    elif args.frame is not None:
        if not 0 <= args.frame < T:
            raise ValidationInputError(f"--frame {args.frame} out of range: {args.grasp} has frames 0..{T - 1}")
        frames = [args.frame]
    elif T == 1:
        frames = [0]
    else:
        raise ValidationInputError(f"{args.grasp} holds {T} grasps: pass --frame I (0..{T - 1}) or --all-frames")

    hand_spec = HandSpec(args.hand, args.model, args.vendor_dir)
    hand = hand_spec.load()
    if q.shape[1] != hand.n_joints:
        raise ValidationInputError(
            f"{args.grasp}: q has {q.shape[1]} joints per frame but hand {hand.name} has {hand.n_joints} "
            f"({', '.join(hand.joint_names)}); was it mapped onto another hand ({grasp.get('hand', '?')})?"
        )
    poses = read_pose_arg(args.object_pose)
    if poses is not None and len(poses) not in (1,) and len(poses) < T:
        raise ValidationInputError(f"{len(poses)} object poses for {T} grasp frames: give one pose or one per frame")
    options = dict(mu=args.mu, k=args.cone_edges, contact_threshold=args.contact_threshold, voxel=args.voxel,
                   mujoco=not args.no_mujoco, gravity_dir=args.gravity_dir)
    if not args.no_mujoco:
        kw = {}
        if args.render_dir:
            kw["render_dir"] = args.render_dir
        options.update(mujoco_object=args.mujoco_object, mujoco_kwargs=kw)
    reports = validate_frames(
        hand_spec, ObjectSpec(args.object, args.units), q, W, poses, frames, workers=args.workers,
        progress=args.all_frames and sys.stderr.isatty(), **options,
    )
    errors = [r for r in reports if "error" in r]
    if len(frames) == 1 and errors:
        raise ValidationInputError(errors[0]["error"])
    out = reports[0] if len(frames) == 1 and not args.all_frames else {"summary": summarize(reports),
                                                                         "frames": reports}
    text = json.dumps(out, indent=2, default=lambda o: np.asarray(o).tolist())
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    if args.json:
        print(text)
    else:
        for r in reports:
            print(_summary(r) if "error" not in r else f"frame {r['frame']}: ERROR {r['error']}")
        if len(reports) > 1:
            print("summary:", json.dumps(summarize(reports)))
    return 0
