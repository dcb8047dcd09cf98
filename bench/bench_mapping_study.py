"""The mapping study on real data: every built-in hand × rules A, B, C × the two captured sequences.

- MediaPipe sequence (621 frames, free motion, no object): convergence rate, keypoint error, time per frame.
- DexMV mustard sequence, frames 40–79 where the hand holds the bottle, with the bottle as object: the same
  plus the mapping penetration depth (mean over frames of the maximum penetration of the robot collision
  geometry into the bottle's convex hull, mm, measured exactly by retarget.validation.penetration, not by the
  mapping's own sphere model), without and with the penetration term.

Convergence: the solver's termination test within its iteration limit AND mean keypoint error ≤ 20 mm
(ProblemOptions.error_tolerance). Free wrist, scale "auto", compiled LM.

    .venv/bin/python bench/bench_mapping_study.py [--hands ...] [--rules A B C] [--out bench/out/mapping_study.json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def main() -> None:
    from hands.robot import load_hand
    from hands.robot.builtin import BUILTIN_NAMES
    from retarget.mapping import ConvexParts, Retargeter
    from retarget.mapping.retargeter import human_hand_length
    from retarget.study.metrics import hull_object
    from retarget.study.metrics import sequence_hull_penetration as hull_penetration
    from transfer.objects import load_object, nearest_rotation

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(BUILTIN_NAMES))
    ap.add_argument("--rules", nargs="*", default=["A", "B", "C"])
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "mapping_study.json"))
    args = ap.parse_args()
    mp = np.load(SHARED / "human" / "mediapipe_right_621.npz")["keypoints"]
    z = np.load(SHARED / "human" / "dexmv_relocate_mustard.npz")
    dk = z["keypoints_cam"][40:80]
    T_wo = np.tile(np.eye(4), (40, 1, 1))
    T_wo[:, :3, :] = z["mustard_pose_cam"][40:80]
    T_wo[:, :3, :3] = [nearest_rotation(R, "DexMV bottle pose") for R in T_wo[:, :3, :3]]
    bottle = load_object(SHARED / "human" / "dexmv_mustard_bottle_centered.obj")
    hull = hull_object(bottle)
    parts = ConvexParts.from_meshes([bottle.mesh])
    rows = []
    hdr = (f"{'hand':>10} {'rule':>4} | {'MP conv':>7} {'MP mm':>6} {'MP ms':>6} | {'DexMV conv':>10} {'err mm':>6} "
           f"{'pen mm':>6} | {'+object conv':>12} {'err mm':>6} {'capt mm':>7} {'shift':>6} {'pen mm':>6} {'ms':>6}")
    print(hdr)
    for name in args.hands:
        hand = load_hand(name)
        for rule in args.rules:
            row = {"hand": name, "rule": rule}
            s = Retargeter(hand, rule, wrist="free").map_sequence(mp).summary()
            row.update(mediapipe_converged=s["converged_fraction"], mediapipe_error_mm=s["mean_keypoint_error_mm"],
                       mediapipe_ms_per_frame=s["ms_per_frame"])
            seq = Retargeter(hand, rule, wrist="free").map_sequence(dk)
            pen = hull_penetration(hand, seq, hull, T_wo)
            row.update(dexmv_converged=float(np.mean(seq.converged)),
                       dexmv_error_mm=float(np.nanmean(seq.keypoint_error) * 1e3),
                       dexmv_penetration_mm=float(np.nanmean(pen) * 1e3),
                       dexmv_frames_deeper_than_1mm=float(np.mean(pen > 1e-3)))
            tic = time.perf_counter()
            rt = Retargeter(hand, rule, wrist="free", object_parts=parts)
            build_s = time.perf_counter() - tic
            # scale = robot / human hand length (what scale="auto" gives), then 1 (the capture's own size)
            s_len = rt.robot_length / human_hand_length(dk)
            seq = rt.map_sequence(dk, T_wo, scale=s_len)
            pen = hull_penetration(hand, seq, hull, T_wo)
            row.update(object_converged=float(np.mean(seq.converged)),
                       object_error_mm=float(np.nanmean(seq.keypoint_error) * 1e3),
                       object_capture_error_mm=float(np.nanmean(seq.capture_error) * 1e3),
                       object_target_shift_mm=float(np.nanmean(seq.target_shift) * 1e3),
                       object_max_penetration_mm=float(np.nanmax(pen) * 1e3),
                       object_penetration_mm=float(np.nanmean(pen) * 1e3),
                       object_ms_per_frame=float(np.median(seq.seconds) * 1e3), object_build_s=build_s)
            seq1 = rt.map_sequence(dk, T_wo, scale=1.0)
            pen1 = hull_penetration(hand, seq1, hull, T_wo)
            row.update(object_scale1_converged=float(np.mean(seq1.converged)),
                       object_scale1_error_mm=float(np.nanmean(seq1.keypoint_error) * 1e3),
                       object_scale1_capture_error_mm=float(np.nanmean(seq1.capture_error) * 1e3),
                       object_scale1_penetration_mm=float(np.nanmean(pen1) * 1e3),
                       object_scale1_max_penetration_mm=float(np.nanmax(pen1) * 1e3), scale_auto=float(seq.scale))
            rows.append(row)
            print(f"{name:>10} {rule:>4} | {row['mediapipe_converged']:7.3f} {row['mediapipe_error_mm']:6.2f} "
                  f"{row['mediapipe_ms_per_frame']:6.3f} | {row['dexmv_converged']:10.3f} {row['dexmv_error_mm']:6.2f} "
                  f"{row['dexmv_penetration_mm']:6.2f} | {row['object_converged']:12.3f} {row['object_error_mm']:6.2f} "
                  f"{row['object_capture_error_mm']:7.2f} {row['object_target_shift_mm']:6.2f} "
                  f"{row['object_penetration_mm']:6.2f} {row['object_ms_per_frame']:6.2f} | scale 1: "
                  f"{row['object_scale1_converged']:5.3f} {row['object_scale1_error_mm']:6.2f} "
                  f"{row['object_scale1_penetration_mm']:5.2f}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
