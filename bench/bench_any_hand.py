"""Any hand, either side (issue 13) on the MediaPipe sequence (621 frames, right hand, rule C).

1. Every built-in hand, right and left (right input; the left hand also from the mirrored left input), fixed
   and free wrist: converged fraction by the new criterion (mean ≤ 20 mm AND no keypoint > 40 mm) and by the old
   one (mean only), mean keypoint error, median ms per frame.
2. The two three-finger test hands (tests/data/hands): automatic wrist (free, by the morphology check) and fixed;
   frames with a joint against its [flexion] direction (with the keys: any negative angle; for the claw without
   them: a flexion joint bent backwards by more than 0.05 rad).

    .venv/bin/python bench/bench_any_hand.py [--hands shadow ...] [--repeats 3] [--json OUT.json]

ms/frame: median per-frame wall time of the compiled LM, set-up excluded; the lowest of --repeats runs.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
TEST_HANDS = ROOT / "tests" / "data" / "hands"


def _run(hand, k, wrist, repeats, input_side="right"):
    from hands.human import as_keypoints
    from retarget.mapping import Retargeter

    rt = Retargeter(hand, "C", wrist=wrist)
    x = k if input_side == "right" else as_keypoints(k * np.array([-1.0, 1.0, 1.0]), side="left")
    best = None
    for _ in range(repeats):
        seq = rt.map_sequence(x)
        ms = float(np.median(seq.seconds) * 1e3)
        best = ms if best is None else min(best, ms)
    flex = np.array([hand.description.flexion.get(j, 0) for j in hand.joint_names])
    s = seq.summary()
    return {
        "wrist": rt.problem_options.wrist, "converged": s["converged_fraction"],
        "converged_mean_only": s["converged_fraction_mean_only"], "mean_mm": s["mean_keypoint_error_mm"],
        "ms_per_frame": best, "against_flexion": float(np.mean(np.any(seq.q * flex < -1e-9, axis=1))),
        "rule": [c.keypoint for c in rt.correspondences],
    }


def main(argv=None) -> int:
    from hands.robot import load_hand
    from hands.robot.builtin import BUILTIN_NAMES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hands", nargs="*", default=list(BUILTIN_NAMES))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    k = np.load(SHARED / "human" / "mediapipe_right_621.npz")["keypoints"]
    rows = []
    for name in a.hands:
        for wrist in ("fixed", "free"):
            for side, inp in (("right", "right"), ("left", "right"), ("left", "left")):
                r = _run(load_hand(name, side=side), k, wrist, a.repeats, inp)
                rows.append({"hand": name, "side": side, "input": inp, **r})
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    for name in ("tri_centre", "claw3"):
        hand = load_hand(TEST_HANDS / f"{name}.toml")
        for wrist in ("auto", "fixed"):
            rows.append({"hand": name, "side": "right", "input": "right", **_run(hand, k, wrist, a.repeats)})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as d:  # the claw without its [flexion] keys
        text = (TEST_HANDS / "claw3.toml").read_text()
        text = text[: text.index("\n[flexion]")].replace('urdf = "claw3_right.urdf"',
                                                        f'urdf = "{TEST_HANDS / "claw3_right.urdf"}"')
        (Path(d) / "c.toml").write_text(text)
        hand = load_hand(Path(d) / "c.toml")
        r = _run(hand, k, "auto", 1)
        flexing = [i for i, j in enumerate(hand.joint_names) if not j.endswith("_j0")]
        from retarget.mapping import Retargeter

        seq = Retargeter(hand, "C", wrist="auto").map_sequence(k)
        # bent backwards by more than 0.05 rad (3°), so that solver noise about 0 does not count
        r["against_flexion"] = float(np.mean(np.any(seq.q[:, flexing] < -0.05, axis=1)))
        rows.append({"hand": "claw3 without [flexion]", "side": "right", "input": "right", **r})
    print("| hand | side | input | wrist | converged | mean-only | mean mm | ms/frame | against flexion |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['hand']} | {r['side']} | {r['input']} | {r['wrist']} | {r['converged']:.3f} | "
              f"{r['converged_mean_only']:.3f} | {r['mean_mm']:.2f} | {r['ms_per_frame']:.3f} | "
              f"{r['against_flexion']:.3f} |")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
