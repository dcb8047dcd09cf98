"""Markdown tables for bench/RESULTS.md from the JSON that bench_mapping.py / bench_mapping_study.py write.

    .venv/bin/python bench/mapping_tables.py bench/out/mapping_vs_peer.json bench/out/mapping_study.json
"""
import json
import sys


def peer(rows):
    out = ["| hand | data | frames | ours ms/frame | peer ms/frame | speed-up | ours mean err mm | peer mean err mm | ours converged |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['hand']} | {r['data']} | {r['frames']} | {r['ours_ms_per_frame']:.3f} | {r['peer_ms_per_frame']:.3f} | "
                   f"{r['speedup']:.1f}× | {r['ours_mean_error_mm']:.2f} | {r['peer_mean_error_mm']:.2f} | "
                   f"{r['ours_converged_fraction']:.3f} |")
    return "\n".join(out)


def study(rows):
    """Two tables: without an object (MediaPipe; DexMV ignoring the bottle) and with the bottle."""
    a = ["| hand | rule | MediaPipe conv | err mm | ms/frame | DexMV 40–79, no object: conv | err mm | hull pen. mm |",
         "|---|---|---|---|---|---|---|---|"]
    b = ["| hand | rule | scale | conv | err mm | capture err mm | target shift mm | hull pen. mean / max mm | ms/frame "
         "| scale 1: conv | err mm | hull pen. mean / max mm |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a.append(f"| {r['hand']} | {r['rule']} | {r['mediapipe_converged']:.3f} | {r['mediapipe_error_mm']:.2f} | "
                 f"{r['mediapipe_ms_per_frame']:.3f} | {r['dexmv_converged']:.3f} | {r['dexmv_error_mm']:.2f} | "
                 f"{r['dexmv_penetration_mm']:.2f} |")
        b.append(f"| {r['hand']} | {r['rule']} | {r.get('scale_auto', float('nan')):.2f} | {r['object_converged']:.3f} | "
                 f"{r['object_error_mm']:.2f} | {r['object_capture_error_mm']:.1f} | {r['object_target_shift_mm']:.1f} | "
                 f"{r['object_penetration_mm']:.2f} / {r['object_max_penetration_mm']:.2f} | "
                 f"{r['object_ms_per_frame']:.2f} | {r['object_scale1_converged']:.3f} | "
                 f"{r['object_scale1_error_mm']:.2f} | {r['object_scale1_penetration_mm']:.2f} / "
                 f"{r['object_scale1_max_penetration_mm']:.2f} |")
    return "\n".join(a) + "\n\n" + "\n".join(b)


if __name__ == "__main__":
    for path in sys.argv[1:]:
        rows = json.load(open(path))
        print(peer(rows) if "speedup" in rows[0] else study(rows))
        print()
