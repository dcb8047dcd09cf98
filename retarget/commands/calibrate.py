"""Calibrate the joint-space mapping M of a hand (q = M·θ + b) by self-calibration against the keypoint mapping.

Each KEYPOINTS file ((T,21,3) metres, .npy/.npz/.json; `file.npz:KEY` picks an array, else --key) is mapped with
the keypoint mapping (rule C by default, fixed wrist, its own scale per file); K2J gives the human angles of the
same frames; M is fitted by ridge least squares towards the hand's default M, keeping its block structure. Every
--holdout-every-th frame of each file is held out and the angle prediction error (mean |θ_pred − θ_true|, deg) and
keypoint error are reported on them. --out writes the mapping .toml that `retarget map --method linear --mapping`
reads; --json prints one summary object.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from retarget.commands._args import SCALE_RANGE, number, out_path, scale_arg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("keypoints", nargs="+", metavar="KEYPOINTS", help="keypoint files (T,21,3) m; FILE.npz:KEY allowed")
    p.add_argument("--hand", required=True, help="built-in hand name, or a hand description .toml / URDF path")
    p.add_argument("--side", default="right", choices=["right", "left"], help="side of a built-in hand")
    p.add_argument("--out", required=True, help="write the calibrated mapping to this .toml (exactly this path)")
    p.add_argument("--rule", default="C", help="keypoint-mapping rule that makes the targets (default C)")
    p.add_argument("--scale", default="auto", type=scale_arg,
                   help=f"human-to-robot scale: a number in {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}, 'auto' or 'optimise'")
    p.add_argument("--prior", help="mapping .toml to start from and regularise towards (default: the hand's)")
    p.add_argument("--structure", default="pattern", choices=["pattern", "block"],
                   help="fit the prior's entries only (default) or dense fingerwise blocks")
    p.add_argument("--lambda", dest="lam", type=number(0.0, 1e6), default=None,
                   help="ridge weight towards the prior, rad² (default 1e-2)")
    p.add_argument("--holdout-every", type=number(0, 10**6, integer=True), default=5, help="hold out every N-th frame (0: none; default 5)")
    p.add_argument("--on-singular", default="raise", choices=["raise", "regularise"],
                   help="constant or collinear human angles: error (default) or keep them at the prior")
    p.add_argument("--key", default="keypoints", help="array name inside .npz files without :KEY")
    p.add_argument("--order", default="mediapipe", help="keypoint order of the files (mediapipe, mano)")
    p.add_argument("--input-side", default="right", choices=["right", "left"], help="side of the human hand")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")


def _split_key(spec: str, default_key: str) -> tuple[str, str]:
    if not Path(spec).exists() and spec.count(":") == 1:
        path, key = spec.split(":")
        return path, key
    return spec, default_key


def run(args: argparse.Namespace) -> int:
    import numpy as np  # deferred: numpy

    from hands.human import load_keypoints  # deferred: numpy, casadi, scipy
    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy
    from retarget.joint_mapping import (  # deferred: numpy, casadi, pinocchio
        DEFAULT_LAMBDA,
        calibrate,
        self_calibration_pairs,
    )
    from retarget.mapping import Retargeter  # deferred: numpy, trimesh, casadi

    specs = [_split_key(spec, args.key) for spec in args.keypoints]
    out_file = out_path(args.out, (".toml",), inputs=[p for p, _ in specs] + [args.prior])
    hand = load_hand(args.hand, side=args.side)
    seqs, names = [], []
    for path, key in specs:
        kp = load_keypoints(path, order=args.order, key=key, side=args.input_side)
        k = np.asarray(kp.positions)
        seqs.append(k[None] if k.ndim == 2 else k)
        names.append(Path(path).name + (f":{key}" if key != "keypoints" else ""))
    rt = Retargeter(hand, args.rule, wrist="fixed", scale=args.scale)
    pairs = self_calibration_pairs(hand, seqs, names=names, retargeter=rt)
    lam = DEFAULT_LAMBDA if args.lam is None else args.lam
    result = calibrate(hand, pairs, prior=args.prior, structure=args.structure, lam=lam,
                       holdout_every=args.holdout_every, on_singular=args.on_singular, retargeter=rt)
    out = result.mapping.save(out_file)
    summary = {**result.summary(), "out": str(out), "sources": names, "rule": rt.rule.name,
               "pairs_seconds": pairs.seconds}
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            if k != "holdout_per_joint_deg":
                print(f"{k:>32}: {v}")
        for j, e in (summary.get("holdout_per_joint_deg") or {}).items():
            print(f"{'held-out error ' + j:>32}: {e:.2f} deg")
    return 0
