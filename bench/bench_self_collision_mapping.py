"""Self-collision rate of the keypoint mapping with and without its finger–finger term, on real data.

Self-collision rate = fraction of frames where some pair of non-adjacent robot links intersects
(retarget.validation.SelfCollisionChecker: Coal on the hand's collision geometry; parent–child pairs and pairs
already touching at rest are excluded). MediaPipe sequence (every 3rd frame), rule C, free wrist, built-in hands.

    .venv/bin/python bench/bench_self_collision_mapping.py [--hands ...]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def main() -> None:
    from hands.robot import load_hand
    from hands.robot.builtin import BUILTIN_NAMES
    from retarget.mapping import Retargeter
    from retarget.validation.self_collision import SelfCollisionChecker

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(BUILTIN_NAMES))
    args = ap.parse_args()
    k = np.load(SHARED / "human" / "mediapipe_right_621.npz")["keypoints"][::3]
    print(f"{'hand':>10} | {'rate without':>12} {'err mm':>7} {'ms':>6} | {'rate with term':>14} {'err mm':>7} {'ms':>6}")
    for name in args.hands:
        hand = load_hand(name)
        checker = SelfCollisionChecker(hand)
        row = []
        for term in (False, True):
            seq = Retargeter(hand, "C", wrist="free", self_collision=term).map_sequence(k)
            hits = [checker.check(q).in_collision for q in seq.q if np.isfinite(q).all()]
            row += [float(np.mean(hits)), seq.summary()["mean_keypoint_error_mm"], seq.summary()["ms_per_frame"]]
        print(f"{name:>10} | {row[0]:12.3f} {row[1]:7.2f} {row[2]:6.3f} | {row[3]:14.3f} {row[4]:7.2f} {row[5]:6.3f}",
              flush=True)


if __name__ == "__main__":
    main()
