"""Self-collision rate of the keypoint mapping with and without its finger–finger term, on real data.

Self-collision rate = fraction of frames where some pair of robot links intersects deeper than 1 mm
(retarget.validation.SelfCollisionChecker, Coal on the hand's collision geometry; adjacent pairs, pairs touching
at rest and same-chain joint-stop pairs are excluded, see its module docstring). The "old rule" column is the
checker before the joint-stop exclusion and the depth tolerance (both set to 0), on the same frames.
MediaPipe sequence (every 3rd frame), rule C, free wrist, built-in hands. "pairs" = sphere pairs / link pairs
the term penalises (retarget.mapping.self_collision.self_collision_pairs); "compile s" = gcc time of the
problem with the term ("cached" when the library was already built).

    .venv/bin/python bench/bench_self_collision_mapping.py [--hands ...]
"""
from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def rate_and_top(checker, q_frames) -> tuple[float, float, str]:
    """Collision rate over the finite frames, the 95th-percentile max depth (mm) of colliding frames, and the
    pair colliding in most frames."""
    res = [checker.check(q) for q in q_frames if np.isfinite(q).all()]
    hits = [r for r in res if r.in_collision]
    pairs = Counter(p for r in hits for p in r.pairs)
    top = "-" if not pairs else "{}–{} {:.0%}".format(*pairs.most_common(1)[0][0], pairs.most_common(1)[0][1] / len(res))
    depth = float(np.nanpercentile([r.max_depth_m for r in hits], 95) * 1e3) if hits else 0.0
    return len(hits) / len(res), depth, top


def main() -> None:
    from hands.robot import load_hand
    from hands.robot.builtin import BUILTIN_NAMES
    from retarget.mapping import ContactOptions, Retargeter
    from retarget.validation.self_collision import SelfCollisionChecker

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(BUILTIN_NAMES))
    args = ap.parse_args()
    k = np.load(SHARED / "human" / "mediapipe_right_621.npz")["keypoints"][::3]
    print(f"{len(k)} frames")
    print(f"{'hand':>10} | {'old rule':>8} | {'rate':>5} {'p95 mm':>6} {'err mm':>6} {'ms':>6} {'top pair':<28} | "
          f"{'with term':>9} {'p95 mm':>6} {'err mm':>6} {'ms':>6} {'top pair':<28} | term | excluded joint stops")
    for name in args.hands:
        hand = load_hand(name)
        checker = SelfCollisionChecker(hand)
        old = SelfCollisionChecker(hand, depth_tolerance_m=0.0, stop_depth_max_m=0.0)
        cells = []
        for term in (False, True):
            t0 = time.perf_counter()
            rt = Retargeter(hand, "C", wrist="free", contact=ContactOptions(self_collision=term))
            build = time.perf_counter() - t0
            seq = rt.map_sequence(k)
            if term:
                lib = rt._compiled.library
                comp = "numpy" if lib is None else (f"{lib.compile_seconds:.0f}" if lib.compiled_now else "cached")
                n_link = sum(g.size for g in rt.problem.groups if g.name == "self_collision")
                extra = f"{len(rt.problem.self_pairs)}/{n_link} pairs, build {build:.0f} s, compile {comp}"
            s = seq.summary()
            if not term:
                cells.append(f"{rate_and_top(old, seq.q)[0]:8.3f}")
            rate, depth, top = rate_and_top(checker, seq.q)
            cells.append(f"{rate:5.3f} {depth:6.1f} {s['mean_keypoint_error_mm']:6.2f} {s['ms_per_frame']:6.2f} "
                         f"{top:<28}")
        stops = ", ".join(f"{a}–{b} ({st.joint} {st.limit})" for st in checker.excluded_joint_stops
                          for a, b in [st.links])
        print(f"{name:>10} | " + " | ".join(cells) + f" | {extra} | {stops or '-'}", flush=True)


if __name__ == "__main__":
    main()
