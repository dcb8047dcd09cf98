"""Validate grasps: contacts, force closure, penetration, self-collision and the MuJoCo checks.

GRASP.npz is what `retarget map --out` writes: q (T,n) full joints in the hand's joint order, T_world_wrist (T,4,4)
the pose of the hand model's root link in the keypoints' (world) frame. --object-pose gives the object's pose in
that frame (.npy/.npz[:KEY]/.txt: one (4,4)/(3,4) pose, or one per frame); without it the object frame is the
world. --json prints force_closure, fc_margin, max_penetration_mm, penetration_volume_cm3, self_collision and the
MuJoCo results (skip them with --no-mujoco). --gravity-dir GX GY GZ gives gravity's direction in that frame when
its z is not up (a camera frame); it is recorded as gravity_dir. --all-frames validates every frame with a
process pool.

The grasp file's hand name and joint_names are checked against --hand: a grasp of another hand is refused; the
same joints in another order are mapped by name. Frames whose q or T_world_wrist hold NaN (failed mappings) are
refused one by one: --frame on a good frame works, --all-frames reports them as errors. --out writes the JSON
to exactly that path (.json), atomically, and is checked before the work starts.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from hands.fileio import write_text
from retarget.commands._args import number, out_path, pose_file, read_pose_arg
from transfer.errors import TransferError

from ..errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("grasp", help="grasp file from `retarget map --out` (.npz with q, T_world_wrist)")
    p.add_argument("--hand", required=True, help="registered hand name, or a hand description .toml / URDF / MJCF")
    p.add_argument("--model", help="for a registered name: 'builtin' (default when there is one) or 'vendor'")
    p.add_argument("--vendor-dir", help="folder of the vendor model files (with --model vendor)")
    p.add_argument("--object", required=True, help="object mesh (.obj/.stl/.ply); open scans are fine")
    p.add_argument("--units", "--object-units", dest="units", default="m", choices=["m", "cm", "mm"],
                   help="length unit of the object mesh")
    p.add_argument("--object-pose", help="object pose file [.npy/.npz[:KEY]/.txt]: (4,4), (3,4) or one per frame")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--frame", type=number(0, None, integer=True), help="frame of the grasp file to validate (needed when it has several)")
    g.add_argument("--all-frames", action="store_true", help="validate every frame (progress bar, process pool)")
    p.add_argument("--workers", type=number(1, 256, integer=True), default=1,
                   help="processes for --all-frames (default 1)")
    p.add_argument("--mu", type=number(0.0, 5.0, lo_open=True), default=0.5,
                   help="friction coefficient of the force-closure check, (0, 5]")
    p.add_argument("--cone-edges", type=number(3, 64, integer=True), default=6,
                   help="friction cone edges k, 3..64 (default 6)")
    p.add_argument("--contact-threshold", type=number(0.0, 0.1, lo_open=True), default=0.005,
                   help="contact distance threshold, m, (0, 0.1]")
    p.add_argument("--voxel", type=number(1e-4, 0.01), default=0.001,
                   help="penetration-volume voxel size, m, 0.0001..0.01")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks")
    p.add_argument("--gravity-dir", type=number(), nargs=3, metavar=("GX", "GY", "GZ"),
                   help="direction of gravity in the grasp's world (keypoint) frame, e.g. a camera frame's down; "
                        "normalised (default 0 0 -1: z up)")
    p.add_argument("--mujoco-object", help="collision mesh for MuJoCo (default: the object, or its VHACD sibling)")
    p.add_argument("--render-dir", help="write MuJoCo renders (before/grasped/after PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON (one object; a list with --all-frames)")
    p.add_argument("--out", help="also write the JSON result to this .json file (exactly this path)")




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
    try:
        return _run(args)
    except TransferError as exc:  # the CLI reports every package's errors the same way
        raise RetargetError(str(exc)) from None


def match_joints(grasp: dict, hand, path) -> tuple:
    """The grasp's q (T, n) in ``hand.joint_names`` order, after checking the file's hand name and joint names.

    A file of another hand is refused naming both; the same joints in another order are reordered by name (the
    second return value says so). Old files without names are checked by the joint count alone."""
    from ..validation.errors import ValidationInputError  # deferred: trimesh, pinocchio, scipy

    q = grasp["q"]
    names = [str(n) for n in np.asarray(grasp.get("joint_names", [])).reshape(-1)]
    file_hand = str(grasp["hand"]) if "hand" in grasp else None
    if names:
        if sorted(names) != sorted(hand.joint_names) or len(names) != q.shape[1]:
            extra = sorted(set(names) - set(hand.joint_names))
            lacking = sorted(set(hand.joint_names) - set(names))
            raise ValidationInputError(
                f"{path} is a grasp of hand {file_hand or '?'} with {len(names)} joints, not of --hand {hand.name}: "
                f"joints not in {hand.name}: {', '.join(extra[:6]) or '-'}; {hand.name} joints missing: "
                f"{', '.join(lacking[:6]) or '-'}; pass --hand {file_hand or 'NAME'} (the hand it was mapped onto)")
        if names != list(hand.joint_names):
            index = [names.index(j) for j in hand.joint_names]
            return q[:, index], True
        return q, False
    if file_hand is not None and file_hand != hand.name:
        raise ValidationInputError(f"{path} is a grasp of hand {file_hand}, not of --hand {hand.name}; pass --hand "
                                   f"{file_hand}")
    if q.shape[1] != hand.n_joints:
        raise ValidationInputError(
            f"{path}: q has {q.shape[1]} joints per frame but hand {hand.name} has {hand.n_joints} "
            f"({', '.join(hand.joint_names)}); was it mapped onto another hand ({file_hand or '?'})?"
        )
    return q, False


def _run(args: argparse.Namespace) -> int:
    from ..validation.batch import (  # deferred: trimesh, casadi, pinocchio
        HandSpec,
        ObjectSpec,
        load_grasp_file,
        summarize,
        validate_frames,
    )
    from ..validation.errors import ValidationInputError  # deferred: trimesh, pinocchio, scipy

    out_file = out_path(args.out, (".json",), inputs=[args.grasp, args.object, pose_file(args.object_pose),
                                                    args.mujoco_object])
    grasp = load_grasp_file(args.grasp)
    W, finite = grasp["T_world_wrist"], grasp["finite"]
    T = len(W)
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
    if len(frames) == 1 and not finite[frames[0]]:
        good = np.flatnonzero(finite)
        raise ValidationInputError(
            f"{args.grasp}: frame {frames[0]} has NaN/inf in q or T_world_wrist (its mapping failed); "
            + (f"frames with a grasp: {_ranges(good)}" if good.size else "no frame of the file has a grasp"))

    hand_spec = HandSpec(args.hand, args.model, args.vendor_dir)
    hand = hand_spec.load()
    q, reordered = match_joints(grasp, hand, args.grasp)
    if reordered:
        print(f"retarget validate: {args.grasp} lists the joints in another order; mapped by name", file=sys.stderr)
    poses = read_pose_arg(args.object_pose)
    if poses is not None and len(poses) not in (1,) and len(poses) < T:
        raise ValidationInputError(f"{len(poses)} object poses for {T} grasp frames: give one pose or one per frame")
    from retarget.validation.report import MujocoOptions, ValidationOptions  # deferred: trimesh, pinocchio, scipy

    options = dict(options=ValidationOptions(mu=args.mu, k=args.cone_edges, contact_threshold=args.contact_threshold,
                                             voxel=args.voxel),
                   mujoco=False if args.no_mujoco else MujocoOptions(render_dir=args.render_dir or None,
                                                                     collision=args.mujoco_object),
                   gravity_dir=args.gravity_dir)
    good = [t for t in frames if finite[t]]
    reports = validate_frames(
        hand_spec, ObjectSpec(args.object, args.units), q, W, poses, good, workers=args.workers,
        progress=args.all_frames and sys.stderr.isatty(), **options,
    ) if good else []
    if args.no_mujoco:  # the library's reason names its keyword; here the flag is what the user chose
        for r in reports:
            if "mujoco_skipped" in r:
                r["mujoco_skipped"] = "--no-mujoco"
    by_frame = {r["frame"]: r for r in reports}
    reports = [by_frame.get(t) or {"frame": t, "error": "q or T_world_wrist is NaN/inf (the mapping of this frame "
                                                        "failed)"} for t in frames]
    errors = [r for r in reports if "error" in r]
    if len(frames) == 1 and errors:
        raise ValidationInputError(errors[0]["error"])
    out = reports[0] if len(frames) == 1 and not args.all_frames else {"summary": summarize(reports),
                                                                         "frames": reports}
    text = json.dumps(out, indent=2, default=lambda o: np.asarray(o).tolist())
    if out_file:
        write_text(out_file, text + "\n")
    if args.json:
        print(text)
    else:
        for r in reports:
            print(_summary(r) if "error" not in r else f"frame {r['frame']}: ERROR {r['error']}")
        if len(reports) > 1:
            print("summary:", json.dumps(summarize(reports)))
    return 0


def _ranges(idx) -> str:
    """Frame indices as compact ranges: 0-4, 7, 9-12."""
    parts, idx = [], [int(i) for i in idx]
    start = prev = idx[0]
    for i in idx[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(parts[:20]) + (" ..." if len(parts) > 20 else "")
