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
    out = ["| hand | rule | MediaPipe conv | err mm | ms/frame | DexMV 40–79 conv | err mm | hull pen. mm | + object term: conv | err mm | hull pen. mm | ms/frame |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['hand']} | {r['rule']} | {r['mediapipe_converged']:.3f} | {r['mediapipe_error_mm']:.2f} | "
                   f"{r['mediapipe_ms_per_frame']:.3f} | {r['dexmv_converged']:.3f} | {r['dexmv_error_mm']:.2f} | "
                   f"{r['dexmv_penetration_mm']:.2f} | {r['object_converged']:.3f} | {r['object_error_mm']:.2f} | "
                   f"{r['object_penetration_mm']:.2f} | {r['object_ms_per_frame']:.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    for path in sys.argv[1:]:
        rows = json.load(open(path))
        print(peer(rows) if "speedup" in rows[0] else study(rows))
        print()
