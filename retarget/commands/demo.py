"""Run the main job on built-in defaults: every built-in hand, a synthetic human grasp motion mapped onto each.

Needs no files: the human motion comes from the project's parametric hand model (an open hand closing into a
power grasp over 60 frames); each right built-in hand maps it with rules A, B and C (free wrist, compiled LM),
and the table reports convergence, keypoint error and time per frame. Results go to --out (default out/demo) as
one .npz per hand and rule plus summary.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from retarget.commands._args import number


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print machine-readable output")
    p.add_argument("--out", default="out/demo", help="folder for the results (default out/demo)")
    p.add_argument("--frames", type=number(2, 10**5, integer=True), default=60,
                   help="length of the synthetic grasp motion")


def synthetic_grasp(frames: int):
    """(T,21,3) keypoints of the human model closing from an open hand into a power grasp (metres)."""
    import numpy as np

    from hands.human import HandParams, HumanHandModel
    from hands.human.angles import K2J_ANGLE_NAMES

    model = HumanHandModel()
    lo, hi = model.angle_limits[:, 0], model.angle_limits[:, 1]
    open_pose = np.clip(np.zeros(len(K2J_ANGLE_NAMES)), lo, hi)
    closed = open_pose.copy()
    for i, name in enumerate(K2J_ANGLE_NAMES):
        if "flexion" in name:
            closed[i] = lo[i] + 0.6 * (hi[i] - lo[i]) if not name.startswith("thumb") else lo[i] + 0.5 * (hi[i] - lo[i])
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, frames))
    angles = open_pose + s[:, None] * (closed - open_pose)
    return np.asarray(model.keypoints(HandParams(angles)))


def run(args: argparse.Namespace) -> int:
    from hands.fileio import write_json
    from hands.robot import load_hand
    from hands.robot.builtin import BUILTIN_NAMES
    from retarget.commands import hands as hands_cmd
    from retarget.mapping import Retargeter

    if not args.json:
        hands_cmd.run(argparse.Namespace(json=False, vendor_dir=[], side="both"))
        print()
    keypoints = synthetic_grasp(args.frames)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in BUILTIN_NAMES:
        hand = load_hand(name)
        for rule in "ABC":
            seq = Retargeter(hand, rule, wrist="free").map_sequence(keypoints)
            seq.save_npz(out / f"{name}_rule{rule}.npz")
            s = seq.summary()
            rows.append({k: s[k] for k in ("hand", "rule", "frames", "converged_fraction", "mean_keypoint_error_mm",
                                           "max_keypoint_error_mm", "ms_per_frame", "scale")})
    write_json(out / "summary.json", rows, indent=1)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"synthetic power grasp, {args.frames} frames, free wrist -> {out}/")
    print(f"{'hand':<11} {'rule':<4} {'converged':>9} {'mean err mm':>11} {'max err mm':>10} {'ms/frame':>8} {'scale':>6}")
    for r in rows:
        print(f"{r['hand']:<11} {r['rule']:<4} {r['converged_fraction']:>9.2f} {r['mean_keypoint_error_mm']:>11.2f} "
              f"{r['max_keypoint_error_mm']:>10.2f} {r['ms_per_frame']:>8.3f} {r['scale']:>6.2f}")
    return 0
