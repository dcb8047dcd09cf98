"""Keypoint mapping speed and accuracy against dex-retargeting 0.5.0's position retargeting, in one run.

Same vendor URDF (../shared/data/hands), same frames, same link pairs (the peer's offline config: fingertips +
human keypoints 2, 6, 10, 14, 18 where the hand has them), free wrist, scale 1 (the peer's position retargeting
does not scale), warm-started sequences. The peer runs in its own venv (bench/peer_env.sh); both report the
median per-frame wall time and the mean keypoint error over their own targets (identical targets here).
Each side maps each sequence --repeats times (fresh warm start each time, identical results) and keeps the
lowest of its per-run medians, so that one scheduling hiccup on the shared machine does not decide a ratio.

    .venv/bin/python bench/bench_mapping.py [--hands schunk_svh shadow ...] [--data dexmv mediapipe]
        [--irls-iterations N] [--repeats 3] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
VENDOR = {
    "schunk_svh": ("schunk_svh/schunk_svh_hand_right.urdf", "schunk_svh_hand_right.yml"),
    "shadow": ("shadow/shadow_hand_right.urdf", "shadow_hand_right.yml"),
    "inspire": ("inspire/inspire_hand_right.urdf", "inspire_hand_right.yml"),
    "allegro": ("allegro/allegro_hand_right.urdf", "allegro_hand_right.yml"),
    "leap": ("leap/leap_hand_right.urdf", "leap_hand_right.yml"),
}


def frames(which: str) -> np.ndarray:
    if which == "dexmv":
        return np.load(SHARED / "human" / "dexmv_relocate_mustard.npz")["keypoints_cam"]
    return np.load(SHARED / "human" / "mediapipe_right_621.npz")["keypoints"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(VENDOR))
    ap.add_argument("--data", nargs="*", default=["dexmv", "mediapipe"])
    ap.add_argument("--json", help="also write the rows to this JSON file")
    ap.add_argument("--repeats", type=int, default=3, help="runs per side and sequence; the lowest median counts")
    ap.add_argument("--irls-iterations", type=int, default=None,
                    help="SolverOptions.irls_iterations for our side (default: the SolverOptions default)")
    args = ap.parse_args()
    from hands.keypoints import KEYPOINT_NAMES
    from hands.robot import load_hand
    from retarget.mapping import MappingOptions, Retargeter, SolverOptions
    from retarget.mapping.rules import Correspondence

    peer_py = subprocess.run([str(ROOT / "bench" / "peer_env.sh")], capture_output=True, text=True, check=True)
    peer_py = peer_py.stdout.strip().splitlines()[-1]
    rows = []
    print(f"{'hand':>11} {'data':>9} {'frames':>6} | {'ours ms':>8} {'peer ms':>8} {'speed-up':>8} | "
          f"{'ours mm':>8} {'peer mm':>8} | {'ours conv':>9} {'ours it':>7}")
    for name in args.hands:
        urdf_rel, cfg_name = VENDOR[name]
        urdf = SHARED / "hands" / urdf_rel
        cfg_path = SHARED / "reference" / "dex_retargeting_configs" / "offline" / cfg_name
        cfg = json.loads(subprocess.run(  # the peer's venv has PyYAML; ours need not
            [peer_py, "-c", "import json,sys,yaml; print(json.dumps(yaml.safe_load(open(sys.argv[1]))['retargeting']))",
             str(cfg_path)], capture_output=True, text=True, check=True).stdout)
        hand = load_hand(name, model="vendor", vendor_dir=SHARED / "hands")
        corr = [Correspondence(KEYPOINT_NAMES[i], int(i), link, (0.0, 0.0, 0.0), 1.0)
                for link, i in zip(cfg["target_link_names"], cfg["target_link_human_indices"])]
        opts = SolverOptions() if args.irls_iterations is None else SolverOptions(irls_iterations=args.irls_iterations)
        rt = Retargeter(hand, "peer", wrist="free", scale=1.0, correspondences=corr,
                        options=MappingOptions(solver_options=opts))
        for data in args.data:
            k = frames(data)
            runs = [rt.map_sequence(k) for _ in range(max(args.repeats, 1))]
            ours = runs[0]
            assert all(np.array_equal(r.q, ours.q, equal_nan=True) for r in runs), "repeated runs must agree"
            ours_ms = [float(np.median(r.seconds) * 1e3) for r in runs]
            peer_ms = []
            with tempfile.TemporaryDirectory() as d:
                inp, out = Path(d) / "in.npz", Path(d) / "out.npz"
                np.savez(inp, keypoints=k, config=str(cfg_path), urdf=str(urdf), T_world_root0=ours.T_world_wrist[0])
                for _ in range(max(args.repeats, 1)):
                    subprocess.run([peer_py, str(ROOT / "bench" / "_peer_dex_retargeting.py"), str(inp), str(out)],
                                   check=True, capture_output=True)
                    peer = np.load(out)
                    peer_ms.append(float(np.median(peer["seconds"]) * 1e3))
            row = {
                "hand": name, "data": data, "frames": len(k),
                "ours_ms_per_frame": min(ours_ms),
                "peer_ms_per_frame": min(peer_ms),
                "ours_ms_per_frame_runs": ours_ms,
                "peer_ms_per_frame_runs": peer_ms,
                "ours_mean_error_mm": float(np.nanmean(ours.keypoint_error) * 1e3),
                "peer_mean_error_mm": float(np.mean(peer["keypoint_error"]) * 1e3),
                "ours_converged_fraction": float(np.mean(ours.converged)),
                "ours_median_iterations": float(np.median(ours.iterations)),
                "ours_python_overhead_ms_per_frame": float(ours.info["python_overhead_ms_per_frame"]),
            }
            row["speedup"] = row["peer_ms_per_frame"] / row["ours_ms_per_frame"]
            rows.append(row)
            print(f"{name:>11} {data:>9} {len(k):>6} | {row['ours_ms_per_frame']:8.3f} {row['peer_ms_per_frame']:8.3f} "
                  f"{row['speedup']:7.1f}x | {row['ours_mean_error_mm']:8.2f} {row['peer_mean_error_mm']:8.2f} | "
                  f"{row['ours_converged_fraction']:9.3f} {row['ours_median_iterations']:7.0f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    sys.exit(main())
